//! [`MavlinkSource`]: the `mavlink:URL` [`Source`]: a flight controller's IMU over MAVLink.
//!
//! Reads `HIGHRES_IMU` (or `SCALED_IMU`/`RAW_IMU` where that is all the autopilot streams),
//! converts it to body FLU and SI units, takes device time from the message, and counts a gap
//! in the autopilot's sequence numbers as lost samples (`mavlink_wire::inbound`). It sends
//! a `HEARTBEAT` every second (so that the autopilot knows a companion is there and, on UDP,
//! where to send), and with `rate_hz` asks the autopilot for that rate
//! (`MAV_CMD_SET_MESSAGE_INTERVAL`) and reads back the interval it applied
//! (`MAV_CMD_GET_MESSAGE_INTERVAL` → `MESSAGE_INTERVAL`), once the autopilot has been heard and
//! the pipeline is ready to take samples.
//!
//! Only the configured autopilot is listened to (`mavlink_wire::autopilot`): IMU messages of
//! any other sender are counted (`rejected` of the reader on `/diagnostics` and in `status`) and
//! the sender named once in the log; on `udpin` the heartbeats and commands go to the address
//! the autopilot's valid frames come from, never to a datagram's mere sender. An autopilot that
//! reboots starts a new session, as a restarted reader does: `seq` from 0 again, a new session
//! record.

use crate::source::{Next, Pacing, Source, SourceError};
use mavlink_wire::autopilot::Autopilot;
use mavlink_wire::codec::{Decoder, Encoder, Frame};
use mavlink_wire::dialect::{MavCmd, MavMessage, MavResult};
use mavlink_wire::inbound::{self, ImuMessage, ImuStream};
use mavlink_wire::link::{Link, LinkError};
use mavlink_wire::outbound::{heartbeat, HeartbeatType};
use mavlink_wire::peer::{PeerChoice, Prefer};
use mavlink_wire::url::LinkUrl;
use serde::{Deserialize, Serialize};
use shared::time::monotonic_ns;
use shared::{Health, ImuSample};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// A read waits at most this long, so that the service looks at signals often enough.
const READ_SLICE: Duration = Duration::from_millis(50);
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Tries of each rate command before giving up on an answer.
const COMMAND_TRIES: u32 = 3;

/// Which message to ask the autopilot for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RequestMessage {
    /// `HIGHRES_IMU` (#105), SI units (PX4 streams it; the default).
    #[default]
    HighresImu,
    /// `SCALED_IMU` (#26).
    ScaledImu,
    /// `RAW_IMU` (#27).
    RawImu,
}

impl RequestMessage {
    fn message(self) -> ImuMessage {
        match self {
            Self::HighresImu => ImuMessage::Highres,
            Self::ScaledImu => ImuMessage::Scaled,
            Self::RawImu => ImuMessage::Raw,
        }
    }
}

/// `[reader.mavlink]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// The link, when `source = "mavlink"` gives none (`mavlink:URL` does).
    pub url: Option<LinkUrl>,
    /// Ask the autopilot for this IMU rate, Hz (`--rate`); none = take what it streams.
    pub rate_hz: Option<f64>,
    /// The message to ask for. Default `highres-imu`.
    pub request: RequestMessage,
    /// Which IMU (`HIGHRES_IMU.id`, `RAW_IMU.id`; 0 = the first). Default 0.
    pub imu_id: u8,
    /// The vehicle's system id: the autopilot's (whose samples alone are taken) and ours
    /// (heartbeat, commands; a companion shares its vehicle's). Default 1.
    pub system_id: u8,
    /// The autopilot's component id. Default 1 (`MAV_COMP_ID_AUTOPILOT1`).
    pub autopilot_component_id: u8,
    /// Our component id. Default 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`).
    pub component_id: u8,
    /// How long to read, s, from the first sample request (default: until stopped; `attitude
    /// run`: 10 s).
    pub duration_s: Option<f64>,
    /// How long to wait for the autopilot's answer to a command before asking again, s.
    pub response_timeout_s: f64,
    /// MAVLink 2 signing: the key file (the 32-byte secret as 64 hex digits or 32 bytes). With
    /// it our heartbeats and commands go signed and only validly signed frames are heard: an
    /// impostor with the autopilot's ids but not the key is refused and counted. Default: none.
    pub signing_key: Option<std::path::PathBuf>,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            url: None,
            rate_hz: None,
            request: RequestMessage::default(),
            imu_id: 0,
            system_id: 1,
            autopilot_component_id: 1,
            component_id: 191,
            duration_s: None,
            response_timeout_s: 1.0,
            signing_key: None,
        }
    }
}

/// Errors of the mavlink source.
#[derive(Debug, thiserror::Error)]
pub enum MavlinkError {
    /// No URL: neither `mavlink:URL` nor `[reader.mavlink] url`.
    #[error("the mavlink source needs a link: --source mavlink:udpin:0.0.0.0:14550 (or [reader.mavlink] url)")]
    NoUrl,
    /// A rate out of range.
    #[error("reader.mavlink.rate_hz = {0}: expected 1 to 10000 Hz")]
    BadRate(f64),
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The signing key file cannot be used.
    #[error(transparent)]
    Key(#[from] mavlink_wire::signing::KeyError),
}

/// Where the rate request stands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Request {
    /// Nothing to ask, or done.
    Idle,
    /// `SET_MESSAGE_INTERVAL` sent `tries` times, next at `next`.
    Setting { tries: u32, next: Instant },
    /// `GET_MESSAGE_INTERVAL` sent `tries` times, next at `next`.
    Getting { tries: u32, next: Instant },
}

/// A flight controller's IMU as a [`Source`].
pub struct MavlinkSource {
    cfg: MavlinkConfig,
    url: LinkUrl,
    link: Link,
    decoder: Decoder,
    stream: ImuStream,
    encoder: Encoder,
    /// Samples read and not yet given: the sample, the samples lost before it, whether it is
    /// the first of a new boot of the autopilot.
    queue: VecDeque<(ImuSample, u64, bool)>,
    /// Whether the sample given last was the first of a new boot.
    new_session: bool,
    started: bool,
    end_at: Option<Instant>,
    next_heartbeat: Instant,
    /// Who the autopilot is, strangers, reboots.
    autopilot: Autopilot,
    /// A udpin link's peer: the autopilot's address.
    peer: Option<PeerChoice>,
    /// The autopilot's system and component, once heard.
    target: Option<(u8, u8)>,
    request: Request,
    /// The interval the autopilot said it applies, µs.
    applied_interval_us: Option<i32>,
}

impl std::fmt::Debug for MavlinkSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MavlinkSource")
            .field("url", &self.url.to_string())
            .field("target", &self.target)
            .finish_non_exhaustive()
    }
}

impl MavlinkSource {
    /// Opens the link (`url` from `mavlink:URL`, else the configuration's).
    pub fn open(cfg: &MavlinkConfig, url: Option<&LinkUrl>) -> Result<Self, MavlinkError> {
        let url = url.or(cfg.url.as_ref()).ok_or(MavlinkError::NoUrl)?.clone();
        if let Some(hz) = cfg.rate_hz {
            if !(1.0..=10_000.0).contains(&hz) {
                return Err(MavlinkError::BadRate(hz));
            }
        }
        let (signer, verifier) = mavlink_wire::signing::load_signing(cfg.signing_key.as_deref())?;
        let link = Link::open(&url)?;
        let autopilot = Autopilot::new(cfg.system_id, cfg.autopilot_component_id);
        let peer = link.is_udp_in().then(|| {
            PeerChoice::new(
                None,
                Prefer::Only(cfg.system_id, cfg.autopilot_component_id),
            )
        });
        Ok(Self {
            cfg: cfg.clone(),
            url,
            link,
            decoder: Decoder::with_signing(verifier),
            stream: ImuStream::new(cfg.imu_id),
            encoder: Encoder::new(cfg.system_id, cfg.component_id).with_signing(signer),
            queue: VecDeque::new(),
            new_session: false,
            started: false,
            end_at: None,
            next_heartbeat: Instant::now(),
            autopilot,
            peer,
            target: None,
            request: Request::Idle,
            applied_interval_us: None,
        })
    }

    /// The interval the autopilot applies to the requested message, µs, once it said.
    pub fn applied_interval_us(&self) -> Option<i32> {
        self.applied_interval_us
    }

    fn send(&mut self, msg: &MavMessage) {
        let frame = self.encoder.encode(msg);
        self.link.send(frame);
    }

    fn start(&mut self) {
        self.started = true;
        self.end_at = self
            .cfg
            .duration_s
            .and_then(|d| Instant::now().checked_add(shared::config::duration_s(d)));
        self.request_rate();
    }

    /// Asks for the configured rate (again: a rebooted autopilot forgot it).
    fn request_rate(&mut self) {
        if self.cfg.rate_hz.is_some() {
            self.request = Request::Setting {
                tries: 0,
                next: Instant::now(),
            };
        }
    }

    /// Heartbeat and rate commands, when due.
    fn housekeeping(&mut self) {
        let now = Instant::now();
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + HEARTBEAT_PERIOD;
            self.send(&heartbeat(HeartbeatType::OnboardController));
        }
        let Some(target) = self.target else {
            return;
        };
        let timeout = shared::config::duration_s(self.cfg.response_timeout_s.max(0.01));
        let message = self.cfg.request.message();
        match self.request {
            Request::Setting { tries, next } if now >= next => {
                if tries >= COMMAND_TRIES {
                    tracing::warn!(
                        "the autopilot did not answer MAV_CMD_SET_MESSAGE_INTERVAL for {}",
                        message.name()
                    );
                    self.request = Request::Getting {
                        tries: 0,
                        next: now,
                    };
                    return;
                }
                let hz = self.cfg.rate_hz.unwrap_or(1.0);
                let interval_us = (1e6 / hz).round() as f32;
                self.send(&inbound::set_message_interval(target, message, interval_us));
                self.request = Request::Setting {
                    tries: tries + 1,
                    next: now + timeout,
                };
            }
            Request::Getting { tries, next } if now >= next => {
                if tries >= COMMAND_TRIES {
                    tracing::warn!("the autopilot did not say which interval it applies");
                    self.request = Request::Idle;
                    return;
                }
                self.send(&inbound::get_message_interval(target, message));
                self.request = Request::Getting {
                    tries: tries + 1,
                    next: now + timeout,
                };
            }
            _ => {}
        }
    }

    fn on_frame(&mut self, frame: &Frame, t_host_ns: u64) {
        if !self.autopilot.admit(frame, Instant::now()) {
            return;
        }
        if self.target.is_none() && frame.message.is_some() {
            let (system, component) = self.autopilot.target();
            tracing::info!(system, component, "autopilot heard");
            self.target = Some((system, component));
        }
        match &frame.message {
            Some(MavMessage::COMMAND_ACK(ack))
                if ack.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
            {
                if let Request::Setting { .. } = self.request {
                    if ack.result != MavResult::MAV_RESULT_ACCEPTED {
                        tracing::warn!(
                            "the autopilot refused MAV_CMD_SET_MESSAGE_INTERVAL: {:?}",
                            ack.result
                        );
                    }
                    self.request = Request::Getting {
                        tries: 0,
                        next: Instant::now(),
                    };
                }
            }
            Some(MavMessage::MESSAGE_INTERVAL(m))
                if u32::from(m.message_id) == self.cfg.request.message().id() =>
            {
                self.applied_interval_us = Some(m.interval_us);
                let name = self.cfg.request.message().name();
                if m.interval_us > 0 {
                    tracing::info!(
                        "the autopilot sends {name} at {:.1} Hz (every {} µs)",
                        1e6 / f64::from(m.interval_us),
                        m.interval_us
                    );
                } else {
                    tracing::warn!(
                        "the autopilot does not send {name} (interval {})",
                        m.interval_us
                    );
                }
                if let Request::Getting { .. } = self.request {
                    self.request = Request::Idle;
                }
            }
            _ => {}
        }
        self.on_sample_frame(frame, t_host_ns);
    }

    /// An IMU message of the autopilot's into the queue; the first after a reboot starts a new
    /// session, with the stream followed afresh (no loss counted across the boot).
    fn on_sample_frame(&mut self, frame: &Frame, t_host_ns: u64) {
        let Some((mut sample, mut lost)) = self.stream.on_frame(frame) else {
            return;
        };
        let reboot = self.autopilot.rebooted(sample.t_device_ns);
        if reboot {
            self.stream = ImuStream::new(self.cfg.imu_id);
            if let Some((again, _)) = self.stream.on_frame(frame) {
                sample = again;
            }
            lost = 0;
            self.applied_interval_us = None;
            self.request_rate();
        }
        sample.t_host_ns = t_host_ns;
        self.queue.push_back((sample, lost, reboot));
    }

    /// A udpin link sends to the autopilot's address, once valid frames came from it.
    fn choose_peer(&mut self, frames: &[Frame]) {
        let (Some(choice), Some(from)) = (self.peer.as_mut(), self.link.last_sender()) else {
            return;
        };
        self.decoder.discard_partial();
        if let Some(peer) = choice.on_frames(from, frames) {
            self.link.set_peer(peer);
        }
    }

    /// Reads whatever has arrived, waiting up to `timeout` for the first bytes.
    fn read(&mut self, timeout: Duration) {
        if !self.link.wait_readable(timeout) {
            return;
        }
        let mut buf = [0u8; 2048];
        for _ in 0..256 {
            let n = self.link.recv(&mut buf);
            if n == 0 {
                break;
            }
            let t_host_ns = monotonic_ns();
            self.decoder.push(&buf[..n]);
            let frames: Vec<Frame> = std::iter::from_fn(|| self.decoder.next_frame()).collect();
            self.choose_peer(&frames);
            for frame in &frames {
                self.on_frame(frame, t_host_ns);
            }
        }
    }
}

impl Source for MavlinkSource {
    fn next_sample(&mut self) -> Result<Next, SourceError> {
        if !self.started {
            self.start();
        }
        if self.end_at.is_some_and(|end| Instant::now() >= end) {
            return Ok(Next::End);
        }
        if self.queue.is_empty() {
            self.housekeeping();
            self.read(READ_SLICE);
        }
        Ok(match self.queue.pop_front() {
            Some((sample, lost_before, new_session)) => {
                self.new_session = new_session;
                Next::Sample {
                    sample,
                    lost_before,
                }
            }
            None => Next::Pending,
        })
    }

    fn pacing(&self) -> Pacing {
        Pacing::Live
    }

    fn take_new_session(&mut self) -> bool {
        std::mem::take(&mut self.new_session)
    }

    fn describe(&self) -> Vec<(String, String)> {
        let mut out = vec![
            ("source".to_owned(), "mavlink".to_owned()),
            ("url".to_owned(), self.url.to_string()),
            ("imu_id".to_owned(), self.cfg.imu_id.to_string()),
            (
                "autopilot".to_owned(),
                format!(
                    "system {} component {}",
                    self.cfg.system_id, self.cfg.autopilot_component_id
                ),
            ),
            (
                "autopilot_reboots".to_owned(),
                self.autopilot.reboots().to_string(),
            ),
            (
                "frames".to_owned(),
                "MAVLink body FRD converted to FLU; mG, mrad/s to SI; field in gauss".to_owned(),
            ),
        ];
        if let Some(hz) = self.cfg.rate_hz {
            out.push(("requested_rate_hz".to_owned(), hz.to_string()));
            out.push((
                "requested_message".to_owned(),
                self.cfg.request.message().name().to_owned(),
            ));
        }
        out
    }

    fn report_health(&self, health: &mut Health) {
        let d = self.decoder.counters();
        health.frames = d.frames;
        health.checksum_errors = d.checksum_errors;
        health.resyncs = d.resyncs;
        health.auth_rejected = d.auth_rejected;
        // A rebooted autopilot is a source that came back, as a serial port that did.
        health.reconnects = self.link.counters().reconnects + self.autopilot.reboots();
        health.rejected = self.autopilot.ignored();
    }
}
