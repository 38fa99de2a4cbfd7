//! The imu-reader process: reads one source, assigns `seq`, stamps host time, paces and
//! publishes `ImuSample`s, and reports its health about once a second.

use crate::clock::SampleClock;
use crate::mavlink::{MavlinkConfig, MavlinkSource};
use crate::mti::{MtiConfig, MtiSource};
use crate::replay::{ReplayConfig, ReplaySource, Speed};
use crate::source::{Next, Pacing, Source, SourceError, SourceKind, SyntheticSource};
use serde::{Deserialize, Serialize};
use shared::clock_sync::ClockSyncConfig;
use shared::ipc::{IpcError, Outbox, Pipeline, Topic};
use shared::realtime::RealtimeConfig;
use shared::time::{monotonic_ns, sleep_until_monotonic_ns};
use shared::units::parse_duration;
use shared::{CommonConfig, FlowMode, Health, ImuSample, ProcessRole, SessionInfo};
use std::time::{Duration, Instant};
use synthetic::{Profile, SyntheticConfig};

/// How long to let subscribers attach before streaming as fast as possible.
const ATTACH_GRACE: Duration = Duration::from_millis(300);

/// `[reader]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Which source. Default `synthetic`.
    pub source: SourceKind,
    /// Before the first sample, wait until this many subscribers listen (so none is lost at
    /// start). Default 0: don't wait.
    pub wait_for_subscribers: usize,
    /// How long to wait for them, s; the service starts anyway afterwards. Default 10; range
    /// 0–86400 (checked by `run`, `launch` and `config check`).
    pub wait_timeout_s: f64,
    /// Health report period, s. Default 1; range 0.01–3600.
    pub health_period_s: f64,
    /// Real-time scheduling (`[reader.realtime]`): SCHED_FIFO priority and CPUs.
    pub realtime: RealtimeConfig,
    /// The synthetic source (`[reader.synthetic]`).
    pub synthetic: SyntheticConfig,
    /// The serial MTi (`[reader.mti]`).
    pub mti: MtiConfig,
    /// The replay source (`[reader.replay]`).
    pub replay: ReplayConfig,
    /// The MAVLink source (`[reader.mavlink]`).
    pub mavlink: MavlinkConfig,
    /// The clock sync of the samples' measurement times (`[reader.clock_sync]`; see
    /// [`crate::clock`] for the constant delay of each source).
    pub clock_sync: ClockSyncConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            source: SourceKind::Synthetic,
            wait_for_subscribers: 0,
            wait_timeout_s: 10.0,
            health_period_s: 1.0,
            realtime: RealtimeConfig::default(),
            synthetic: SyntheticConfig::default(),
            mti: MtiConfig::default(),
            replay: ReplayConfig::default(),
            mavlink: MavlinkConfig::default(),
            clock_sync: ClockSyncConfig::default(),
        }
    }
}

impl Config {
    /// Whether the source's samples come at their own pace (a device, a real-time synthetic
    /// IMU, a replay at a finite speed) rather than as fast as the pipeline takes them.
    pub fn paced(&self) -> bool {
        match &self.source {
            SourceKind::Synthetic => self.synthetic.realtime,
            SourceKind::Mti | SourceKind::Mavlink(_) => true,
            SourceKind::Replay(_) => self.replay.speed != Speed::Max,
        }
    }

    /// The recording a replay source reads, if that is the source.
    pub fn replay_path(&self) -> Option<&std::path::Path> {
        match &self.source {
            SourceKind::Replay(path) => path.as_deref().or(self.replay.path.as_deref()),
            _ => None,
        }
    }
}

/// Command-line overrides of [`Config`] and of the synthetic source's configuration.
#[derive(Debug, Clone, Default, clap::Args)]
#[group(skip)]
pub struct Args {
    /// Where samples come from: `synthetic`, `mti` (an Xsens MTi on --port),
    /// `replay:FILE.mcap` or `mavlink:URL` (a flight controller's IMU, e.g.
    /// mavlink:udpin:0.0.0.0:14550 or mavlink:serial:/dev/ttyAMA0:921600).
    #[arg(long, value_name = "SOURCE", help_heading = "Source")]
    pub source: Option<SourceKind>,
    /// MTi serial port, e.g. /dev/ttyUSB0 [config: reader.mti.port].
    #[arg(long, value_name = "PATH", help_heading = "MTi")]
    pub port: Option<String>,
    /// MTi baud rate [config: reader.mti.baud; default 115200].
    #[arg(long, value_name = "BPS", help_heading = "MTi")]
    pub baud: Option<u32>,
    /// MTi: do not configure the device, only decode what it already sends (MTData2 or MTData).
    #[arg(long, help_heading = "MTi")]
    pub no_configure: bool,
    /// Replay speed: 1 (real time), 4 (four times), max (as fast as the pipeline goes).
    #[arg(long, value_name = "FACTOR|max", help_heading = "Replay")]
    pub speed: Option<Speed>,
    /// Replay from this far into the recording (device time), e.g. 10s.
    #[arg(long, value_name = "TIME", value_parser = parse_duration, help_heading = "Replay")]
    pub start: Option<Duration>,
    /// Replay up to this far into the recording (device time), e.g. 60s.
    #[arg(long, value_name = "TIME", value_parser = parse_duration, help_heading = "Replay")]
    pub end: Option<Duration>,
    /// Replay a recording with damaged chunks: what could be read (each damaged part is still
    /// reported on stderr) [config: reader.replay.allow_damaged]; without it a damaged
    /// recording is refused.
    #[arg(long, help_heading = "Replay")]
    pub allow_damaged: bool,
    /// Synthetic motion and noise profile.
    #[arg(long, value_enum, help_heading = "Synthetic IMU")]
    pub profile: Option<Profile>,
    /// Synthetic noise seed.
    #[arg(long, help_heading = "Synthetic IMU")]
    pub seed: Option<u64>,
    /// Sample rate, Hz: the synthetic rate (overrides the profile's: 100 Hz for the paper's,
    /// 400 for the scenarios; at most 2000), the MTi output rate to configure (default 100), or
    /// the IMU rate to ask a MAVLink autopilot for (default: what it streams).
    #[arg(long, value_name = "HZ", help_heading = "Source")]
    pub rate: Option<f64>,
    /// How long the source runs, s (synthetic default 10, a named scenario its own length;
    /// mti and mavlink default: until SIGINT/SIGTERM, 10 under `attitude run`).
    #[arg(long, value_name = "SECONDS", help_heading = "Source")]
    pub duration: Option<f64>,
    /// Emit synthetic samples as fast as possible instead of in real time.
    #[arg(long, help_heading = "Synthetic IMU")]
    pub as_fast_as_possible: bool,
}

impl Args {
    /// Applies the overrides.
    pub fn apply(&self, cfg: &mut Config) {
        if let Some(s) = &self.source {
            cfg.source = s.clone();
        }
        if let Some(speed) = self.speed {
            cfg.replay.speed = speed;
        }
        if let Some(t) = self.start {
            cfg.replay.start_s = Some(t.as_secs_f64());
        }
        if let Some(t) = self.end {
            cfg.replay.end_s = Some(t.as_secs_f64());
        }
        if self.allow_damaged {
            cfg.replay.allow_damaged = true;
        }
        let synthetic = &mut cfg.synthetic;
        if let Some(p) = self.profile {
            synthetic.profile = p;
            // A named scenario chosen on the command line runs for its whole length unless
            // --duration says otherwise (not the `scenario` profile, whose length is the
            // configuration's).
            if self.duration.is_none() && p.is_scenario() && p != Profile::Scenario {
                if let Some(spec) = synthetic.scenario_spec() {
                    synthetic.duration_s = spec.duration_s;
                }
            }
        }
        if let Some(s) = self.seed {
            synthetic.seed = s;
        }
        if let Some(r) = self.rate {
            synthetic.rate_hz = Some(r);
        }
        if let Some(d) = self.duration {
            synthetic.duration_s = d;
        }
        if self.as_fast_as_possible {
            synthetic.realtime = false;
        }
        let mti = &mut cfg.mti;
        if let Some(p) = &self.port {
            mti.port = p.clone();
        }
        if let Some(b) = self.baud {
            mti.baud = b;
        }
        if self.no_configure {
            mti.configure = false;
        }
        if let Some(r) = self.rate {
            mti.rate_hz = r;
        }
        if let Some(d) = self.duration {
            mti.duration_s = Some(d);
        }
        if let Some(r) = self.rate {
            cfg.mavlink.rate_hz = Some(r);
        }
        if let Some(d) = self.duration {
            cfg.mavlink.duration_s = Some(d);
        }
    }
}

/// Errors of the imu-reader process.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The source failed.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// An IPC failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The real-time settings could not be applied.
    #[error("reader.realtime: {0}")]
    Realtime(#[from] shared::realtime::RealtimeError),
    /// The clock sync's configuration is out of range.
    #[error("[reader]: {0}")]
    ClockSync(#[from] shared::clock_sync::ClockSyncConfigError),
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Samples published.
    pub published: u64,
    /// Whether a termination signal ended the run before the source did.
    pub interrupted: bool,
}

/// Builds the configured source.
pub fn open_source(cfg: &Config) -> Result<Box<dyn Source>, Error> {
    match &cfg.source {
        SourceKind::Synthetic => Ok(Box::new(SyntheticSource::new(&cfg.synthetic)?)),
        SourceKind::Mti => Ok(Box::new(
            MtiSource::open(&cfg.mti).map_err(SourceError::from)?,
        )),
        SourceKind::Replay(path) => Ok(Box::new(
            ReplaySource::open(&cfg.replay, path.as_deref()).map_err(SourceError::from)?,
        )),
        SourceKind::Mavlink(url) => Ok(Box::new(
            MavlinkSource::open(&cfg.mavlink, url.as_ref()).map_err(SourceError::from)?,
        )),
    }
}

/// The imu-reader's session record (a JSON object of strings): process, version and what the
/// source says about itself.
fn session_json(source: &dyn Source) -> String {
    session_record(source.describe())
}

/// A session record: process and version, then `entries` (a later key replaces an earlier).
fn session_record(entries: impl IntoIterator<Item = (String, String)>) -> String {
    let mut record = serde_json::Map::new();
    record.insert("process".to_owned(), "imu-reader".into());
    record.insert("version".to_owned(), env!("CARGO_PKG_VERSION").into());
    // Which process, started when: a restarted reader is a new session, and its record must
    // differ from the last one's to be recorded as such.
    record.insert("pid".to_owned(), std::process::id().to_string().into());
    record.insert(
        "started_unix_ns".to_owned(),
        shared::time::realtime_ns().to_string().into(),
    );
    // Turns the samples' monotonic times into realtime ones offline (`export`).
    record.insert(
        "realtime_minus_monotonic_ns".to_owned(),
        shared::time::realtime_minus_monotonic_ns()
            .to_string()
            .into(),
    );
    for (k, v) in entries {
        record.insert(k, v.into());
    }
    serde_json::Value::Object(record).to_string()
}

/// Runs until the source ends or SIGINT/SIGTERM arrives.
pub fn run(common: &CommonConfig, cfg: &Config) -> Result<RunReport, Error> {
    cfg.clock_sync.validate()?;
    let mut clock = SampleClock::new(cfg.clock_sync);
    let mut source = open_source(cfg)?;
    let pipeline = Pipeline::open(ProcessRole::ImuReader, common)?;
    let samples_out = pipeline.publisher::<ImuSample>(Topic::Imu)?;
    let health_out = pipeline.publisher::<Health>(Topic::Health)?;
    let session_out = pipeline.publisher::<SessionInfo>(Topic::Session)?;
    if let Some(info) = SessionInfo::new(ProcessRole::ImuReader, &session_json(source.as_ref())) {
        session_out.publish(info)?;
    }
    let mut health = Health::new(ProcessRole::ImuReader);
    // A report now, so that subscribers are connected to this publisher long before the final
    // report: a sample sent just before the process exits is kept for a subscriber only on a
    // connection it already knows.
    health.stamp();
    health_out.publish(health)?;
    if cfg.wait_for_subscribers > 0 {
        samples_out.wait_for_subscribers_or_start(
            &pipeline,
            cfg.wait_for_subscribers,
            shared::config::duration_s(cfg.wait_timeout_s),
        )?;
    }
    session_out.update_connections()?;
    if common.flow == FlowMode::AsFastAsPossible && cfg.wait_for_subscribers > 0 {
        // A publisher can wait only for subscribers that have attached to it, which they do on
        // their next receive (within 100 ms for the fuser and logger). Until then a full queue
        // would drop samples, and as fast as possible fills 4096 in milliseconds.
        if shared::ipc::stop_requested(pipeline.node(), ATTACH_GRACE) {
            return Ok(RunReport {
                published: 0,
                interrupted: true,
            });
        }
    }
    cfg.realtime.apply()?;
    if cfg.realtime.is_set() {
        tracing::info!(realtime = ?cfg.realtime, "imu-reader scheduling");
    }
    tracing::info!(
        prefix = common.prefix,
        "imu-reader publishing on {}",
        samples_out.name()
    );

    let health_period = shared::config::duration_s(cfg.health_period_s.max(0.01));
    let mut next_health = Instant::now() + health_period;
    let pacing = source.pacing();
    let mut clock_origin: Option<(u64, u64)> = None;
    let mut seq = 0u64;
    let mut published = 0u64;
    let mut interrupted = false;
    // Unpaced, samples go out in bursts of BURST with one wake-up each: a wake-up per sample
    // (a notification, the subscribers' wait and wake) cost more than the sample itself.
    let mut burst = Burst::new(pacing == Pacing::AsFastAsPossible);
    loop {
        let next = source.next_sample()?;
        if !matches!(next, Next::Sample { .. }) {
            burst.flush(&samples_out)?;
        }
        let (mut sample, lost_before) = match next {
            Next::Sample {
                sample,
                lost_before,
            } => (sample, lost_before),
            Next::End => break,
            Next::Pending => {
                if shared::ipc::stop_requested(pipeline.node(), Duration::ZERO) {
                    interrupted = true;
                    break;
                }
                if Instant::now() >= next_health {
                    next_health = Instant::now() + health_period;
                    clock.report(&mut health);
                    report(&mut health, source.as_ref(), &samples_out, &health_out)?;
                    session_out.update_connections()?;
                }
                continue;
            }
        };
        health.samples_in += 1;
        if source.take_new_session() {
            start_new_session(source.as_ref(), &session_out)?;
            seq = 0;
        }
        let check_signals = match pacing {
            Pacing::DeviceTime { speed } => {
                let (start_ns, t0) =
                    *clock_origin.get_or_insert((monotonic_ns(), sample.t_device_ns));
                let elapsed_ns = sample.t_device_ns.saturating_sub(t0) as f64 / speed;
                let due_ns = start_ns.saturating_add(elapsed_ns as u64);
                // A plain absolute sleep: the node's wait would also take a lock and read the
                // clock twice per sample. A signal cuts the sleep short and is looked at below;
                // otherwise signals are looked at every 64 samples.
                !sleep_until_monotonic_ns(due_ns) || published.is_multiple_of(64)
            }
            Pacing::AsFastAsPossible => published.is_multiple_of(256),
            Pacing::Live => published.is_multiple_of(64),
        };
        if check_signals && shared::ipc::stop_requested(pipeline.node(), Duration::ZERO) {
            burst.flush(&samples_out)?;
            interrupted = true;
            break;
        }
        if lost_before > 0 {
            health.gaps += 1;
            health.lost_samples += lost_before;
            seq += lost_before;
        }
        sample.seq = seq;
        // A device source stamps the host time it read the sample; others get it here.
        if pacing != Pacing::Live || sample.t_host_ns == 0 {
            sample.t_host_ns = monotonic_ns();
        }
        clock.stamp(&mut sample, source.session());
        burst.publish(sample, &samples_out)?;
        seq += 1;
        published += 1;
        health.samples_out = published;
        if Instant::now() >= next_health {
            burst.flush(&samples_out)?;
            next_health += health_period;
            clock.report(&mut health);
            report(&mut health, source.as_ref(), &samples_out, &health_out)?;
            session_out.update_connections()?;
        }
    }
    session_out.update_connections()?;
    health.final_report = 1;
    clock.report(&mut health);
    report(&mut health, source.as_ref(), &samples_out, &health_out)?;
    tracing::info!(published, interrupted, "imu-reader stopped");
    Ok(RunReport {
        published,
        interrupted,
    })
}

/// Samples of an unpaced source, sent [`Burst::SIZE`] at a time with one wake-up; a paced
/// source's go out one by one, each the moment it is read.
struct Burst {
    held: Vec<ImuSample>,
    enabled: bool,
}

impl Burst {
    /// Far below any subscriber queue (4096): a burst never waits for a consumer it has not
    /// woken.
    const SIZE: usize = 64;

    fn new(enabled: bool) -> Self {
        Self {
            held: Vec::with_capacity(if enabled { Self::SIZE } else { 0 }),
            enabled,
        }
    }

    fn publish(&mut self, sample: ImuSample, out: &Outbox<ImuSample>) -> Result<(), IpcError> {
        if !self.enabled {
            return out.publish(sample).map(drop);
        }
        self.held.push(sample);
        if self.held.len() >= Self::SIZE {
            self.flush(out)?;
        }
        Ok(())
    }

    fn flush(&mut self, out: &Outbox<ImuSample>) -> Result<(), IpcError> {
        out.publish_all(&self.held)?;
        self.held.clear();
        Ok(())
    }
}

/// The source's device started again (an autopilot that rebooted): a new session record, as a
/// restarted reader would publish (`seq` starts from 0 again).
fn start_new_session(source: &dyn Source, session_out: &Outbox<SessionInfo>) -> Result<(), Error> {
    tracing::info!("a new session of the source's device: seq from 0 again");
    if let Some(info) = SessionInfo::new(ProcessRole::ImuReader, &session_json(source)) {
        session_out.publish(info)?;
    }
    Ok(())
}

fn report(
    health: &mut Health,
    source: &dyn Source,
    samples_out: &Outbox<ImuSample>,
    health_out: &Outbox<Health>,
) -> Result<(), Error> {
    health.stamp();
    health.overruns = samples_out.stalled_deliveries();
    source.report_health(health);
    health_out.publish(*health)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_session_record_reads_back_as_the_strings_the_source_described() {
        let entries = [
            ("source".to_owned(), "replay".to_owned()),
            (
                "path".to_owned(),
                "/data/\"quoted\" \\ back\tslash\n.mcap".to_owned(),
            ),
            ("device".to_owned(), "MTi-630 \u{1}\u{7f} é".to_owned()),
        ];
        let back = recording::writer::session_values(&session_record(entries.clone()));
        assert_eq!(back["process"], "imu-reader");
        assert_eq!(back["version"], env!("CARGO_PKG_VERSION"));
        for (k, v) in &entries {
            assert_eq!(&back[k], v, "{k}");
        }
        assert_eq!(back["pid"], std::process::id().to_string());
        assert!(back["started_unix_ns"].parse::<u64>().is_ok());
        assert!(back["realtime_minus_monotonic_ns"].parse::<i64>().is_ok());
        assert_eq!(back.len(), entries.len() + 5);
    }
}
