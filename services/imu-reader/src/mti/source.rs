//! [`MtiSource`]: the `mti` [`Source`], robust to what a real cable and device do.
//!
//! Opening configures the device (or, with `configure = false`, only opens the port); the first
//! [`Source::next_sample`] starts measurement, so nothing piles up while the service waits for
//! its subscribers. When the port fails (USB unplugged, device reset), the source keeps running:
//! it retries to open the port with a backoff (50 ms, doubling up to
//! `reconnect_max_backoff_s`), reconfigures and continues. Data the device still sends while
//! the reader brings it back into config mode is kept, so the PacketCounter tells exactly how
//! many samples the outage cost; without such data the loss is estimated from the outage's
//! duration and the rate. Either way it is reported as `lost_before` and in `Health`.

use crate::mti::decode::SampleDecoder;
use crate::mti::session::{self, AppliedOutputs, DeviceSetup, Session, READ_TIMEOUT};
use crate::mti::{MtiConfig, MtiError};
use crate::source::{Next, Pacing, Source, SourceError};
use shared::time::monotonic_ns;
use shared::Health;
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use xbus::Counters;

/// The first reconnection attempt comes this soon after a failure.
pub const FIRST_RETRY: Duration = Duration::from_millis(50);

enum Link {
    /// Port open; `measuring` once GoToMeasurement was acked (or when only listening).
    Up { session: Session, measuring: bool },
    /// Port failed; try again at `next_try`.
    Down {
        next_try: Instant,
        backoff: Duration,
    },
}

/// The serial MTi as a [`Source`].
pub struct MtiSource {
    cfg: MtiConfig,
    link: Link,
    decoder: SampleDecoder,
    queue: VecDeque<(shared::ImuSample, u64)>,
    setup: Option<DeviceSetup>,
    /// Decoder counters of sessions that ended.
    closed: Counters,
    reconnects: u64,
    /// When measurement started the duration clock (the first sample request).
    clock_started: bool,
    /// When to end (`duration_s` after measurement started); none = until stopped.
    end_at: Option<Instant>,
    /// After a reconnect: host time of the last sample before the outage, to estimate the loss
    /// when the device sent nothing that tells.
    outage_from: Option<u64>,
    last_sample_host_ns: u64,
    samples_at_outage: u64,
    /// Estimated loss of an outage, added to the next sample's `lost_before`.
    pending_estimate: u64,
}

impl std::fmt::Debug for MtiSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MtiSource")
            .field("port", &self.cfg.port)
            .field("setup", &self.setup)
            .finish_non_exhaustive()
    }
}

impl MtiSource {
    /// Opens the port and (unless `configure` is off) configures the device. Errors here are
    /// final: a port that is missing at start, a device that does not answer, an output it
    /// cannot give.
    pub fn open(cfg: &MtiConfig) -> Result<Self, MtiError> {
        cfg.validate()?;
        let mut session = Session::open(&cfg.port, cfg.baud)?;
        let mut decoder = SampleDecoder::new(cfg.sample_time_wrap.modulus(None));
        let mut setup = None;
        if cfg.configure {
            // Data that arrives before the device is configured is of no interest.
            let s = session::configure(&mut session, cfg, &mut |_, _| {})?;
            decoder = decoder_for(cfg, &s);
            setup = Some(s);
        }
        Ok(Self {
            cfg: cfg.clone(),
            link: Link::Up {
                session,
                measuring: !cfg.configure,
            },
            decoder,
            queue: VecDeque::new(),
            setup,
            closed: Counters::default(),
            reconnects: 0,
            clock_started: false,
            end_at: None,
            outage_from: None,
            last_sample_host_ns: 0,
            samples_at_outage: 0,
            pending_estimate: 0,
        })
    }

    /// What the device applied (None when only listening).
    pub fn setup(&self) -> Option<&DeviceSetup> {
        self.setup.as_ref()
    }

    /// Reconnections so far.
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    fn counters(&self) -> Counters {
        let mut c = self.closed;
        if let Link::Up { session, .. } = &self.link {
            let s = session.counters();
            c.frames_ok += s.frames_ok;
            c.checksum_failures += s.checksum_failures;
            c.resyncs += s.resyncs;
            c.bytes_skipped += s.bytes_skipped;
        }
        c
    }

    fn start_clock(&mut self) {
        if !self.clock_started {
            self.clock_started = true;
            self.end_at = self
                .cfg
                .duration_s
                .and_then(|d| Instant::now().checked_add(shared::config::duration_s(d)));
        }
    }

    fn push(&mut self, sample: shared::ImuSample, lost: u64) {
        self.last_sample_host_ns = sample.t_host_ns;
        self.queue.push_back((sample, lost));
    }

    /// The port failed: remember the session's counters and schedule a reconnect.
    fn fail(&mut self, err: &MtiError) {
        if let Link::Up { session, .. } = &self.link {
            let s = session.counters();
            self.closed.frames_ok += s.frames_ok;
            self.closed.checksum_failures += s.checksum_failures;
            self.closed.resyncs += s.resyncs;
            self.closed.bytes_skipped += s.bytes_skipped;
            tracing::warn!(port = self.cfg.port, "MTi link lost ({err}); reconnecting");
            if self.outage_from.is_none() {
                self.outage_from = Some(self.last_sample_host_ns);
                self.samples_at_outage = self.decoder.stats().samples;
            }
            self.link = Link::Down {
                next_try: Instant::now() + FIRST_RETRY,
                backoff: FIRST_RETRY,
            };
        } else if let Link::Down { next_try, backoff } = &mut self.link {
            let max = shared::config::duration_s(self.cfg.reconnect_max_backoff_s);
            *backoff = (*backoff * 2).min(max);
            *next_try = Instant::now() + *backoff;
            tracing::debug!(
                port = self.cfg.port,
                "reconnect failed ({err}); next in {backoff:?}"
            );
        }
    }

    /// One reconnection attempt: open, reconfigure (keeping the samples that still stream),
    /// back to measurement.
    fn reconnect(&mut self) -> Result<(), MtiError> {
        let mut session = Session::open(&self.cfg.port, self.cfg.baud)?;
        let mut early = Vec::new();
        if self.cfg.configure {
            let result = self.reconfigure(&mut session, &mut early);
            if result.is_err() {
                let c = session.counters();
                self.closed.frames_ok += c.frames_ok;
                self.closed.checksum_failures += c.checksum_failures;
                self.closed.resyncs += c.resyncs;
                self.closed.bytes_skipped += c.bytes_skipped;
            }
            result?;
        }
        let heard_from_device = self.decoder.stats().samples > self.samples_at_outage;
        if let Some(from) = self.outage_from.take() {
            if !heard_from_device && from > 0 {
                // Nothing from the device tells how much was missed: estimate by time.
                let rate = self.setup.as_ref().map_or(self.cfg.rate_hz, |s| s.rate_hz);
                let gap_s = monotonic_ns().saturating_sub(from) as f64 * 1e-9;
                self.pending_estimate = ((gap_s * rate).round() as u64).saturating_sub(1);
            }
        }
        for (sample, lost) in early {
            self.push(sample, lost);
        }
        self.reconnects += 1;
        tracing::info!(
            port = self.cfg.port,
            reconnects = self.reconnects,
            "MTi reconnected"
        );
        self.link = Link::Up {
            session,
            measuring: true,
        };
        Ok(())
    }

    /// Configures the device again on a fresh session; samples decoded meanwhile go to `early`.
    fn reconfigure(
        &mut self,
        session: &mut Session,
        early: &mut Vec<(shared::ImuSample, u64)>,
    ) -> Result<(), MtiError> {
        let decoder = &mut self.decoder;
        let setup = session::configure(session, &self.cfg, &mut |frame, t| {
            if let Some(d) = decoder.on_frame(frame.mid, frame.payload, t) {
                early.push((d.sample, d.lost_before));
            }
        })?;
        if let AppliedOutputs::Legacy {
            layout,
            configuration,
        } = setup.outputs
        {
            self.decoder.set_legacy(layout, configuration.sample_period);
        }
        self.decoder.set_rate_hz(setup.rate_hz);
        self.setup = Some(setup);
        // The device did not measure in config mode: nothing is lost across it.
        self.decoder.restart();
        let decoder = &mut self.decoder;
        session::go_to_measurement(session, &self.cfg, &mut |frame, t| {
            if let Some(d) = decoder.on_frame(frame.mid, frame.payload, t) {
                early.push((d.sample, d.lost_before));
            }
        })
    }

    fn pop(&mut self) -> Option<Next> {
        let (sample, lost) = self.queue.pop_front()?;
        Some(Next::Sample {
            sample,
            lost_before: lost + std::mem::take(&mut self.pending_estimate),
        })
    }
}

fn decoder_for(cfg: &MtiConfig, setup: &DeviceSetup) -> SampleDecoder {
    let modulus = cfg
        .sample_time_wrap
        .modulus(Some(&setup.identity.product_code));
    let mut d = SampleDecoder::new(modulus);
    d.set_rate_hz(setup.rate_hz);
    if let AppliedOutputs::Legacy {
        layout,
        configuration,
    } = setup.outputs
    {
        d.set_legacy(layout, configuration.sample_period);
    }
    d
}

impl Source for MtiSource {
    fn next_sample(&mut self) -> Result<Next, SourceError> {
        if self.end_at.is_some_and(|end| Instant::now() >= end) {
            return Ok(Next::End);
        }
        if let Some(next) = self.pop() {
            return Ok(next);
        }
        if let Link::Up { session, measuring } = &mut self.link {
            if !*measuring {
                // The first call: the service is ready, start measuring. A device may send its
                // first data right behind the acknowledgement, in the same read: keep it.
                let decoder = &mut self.decoder;
                let queue = &mut self.queue;
                session::go_to_measurement(session, &self.cfg, &mut |frame, t| {
                    if let Some(d) = decoder.on_frame(frame.mid, frame.payload, t) {
                        queue.push_back((d.sample, d.lost_before));
                    }
                })?;
                *measuring = true;
            }
        }
        if matches!(self.link, Link::Up { .. }) {
            self.start_clock();
        }
        let result = match &mut self.link {
            Link::Down { next_try, .. } => {
                let wait = next_try.saturating_duration_since(Instant::now());
                if !wait.is_zero() {
                    std::thread::sleep(wait.min(READ_TIMEOUT));
                    return Ok(Next::Pending);
                }
                self.reconnect()
            }
            Link::Up { session, .. } => {
                let decoder = &mut self.decoder;
                let queue = &mut self.queue;
                session
                    .pump(READ_TIMEOUT, &mut |frame, t| {
                        if let Some(d) = decoder.on_frame(frame.mid, frame.payload, t) {
                            queue.push_back((d.sample, d.lost_before));
                        }
                    })
                    .map(|_| ())
            }
        };
        if let Err(e) = result {
            self.fail(&e);
        }
        if let Some((sample, _)) = self.queue.back() {
            self.last_sample_host_ns = sample.t_host_ns;
        }
        Ok(self.pop().unwrap_or(Next::Pending))
    }

    fn pacing(&self) -> Pacing {
        Pacing::Live
    }

    fn describe(&self) -> Vec<(String, String)> {
        let c = &self.cfg;
        let mut out = vec![
            ("source".to_owned(), "mti".to_owned()),
            ("port".to_owned(), c.port.clone()),
            ("baud".to_owned(), c.baud.to_string()),
            ("configured".to_owned(), c.configure.to_string()),
            ("rate_hz_requested".to_owned(), c.rate_hz.to_string()),
            (
                "duration_s".to_owned(),
                c.duration_s.map_or("until stopped".to_owned(), |d| d.to_string()),
            ),
            ("sample_time_wrap".to_owned(), c.sample_time_wrap.to_string()),
            (
                "mag_unit".to_owned(),
                "a.u. (arbitrary units: the MTi normalises the field to 1 at the site of its magnetic field mapping)".to_owned(),
            ),
            (
                "reference".to_owned(),
                "the device's own orientation quaternion (body -> ENU), where the model has one"
                    .to_owned(),
            ),
        ];
        if let Some(s) = &self.setup {
            out.extend([
                (
                    "device_id".to_owned(),
                    format!("{:08X}", s.identity.device_id),
                ),
                ("product_code".to_owned(), s.identity.product_code.clone()),
                ("firmware".to_owned(), s.identity.firmware_text()),
                ("rate_hz".to_owned(), s.rate_hz.to_string()),
                ("output_configuration".to_owned(), s.outputs.describe()),
            ]);
        }
        out
    }

    fn session(&self) -> u64 {
        self.reconnects
    }

    fn report_health(&self, health: &mut Health) {
        let c = self.counters();
        health.frames = c.frames_ok;
        health.checksum_errors = c.checksum_failures;
        health.resyncs = c.resyncs;
        health.reconnects = self.reconnects;
    }
}
