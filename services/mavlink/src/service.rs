//! `attitude mavlink`: the fused attitude to a flight controller or a ground station.
//!
//! Subscribes to `/attitude` (woken by every estimate) and to the samples (polled, for the
//! gyro's rates), and sends `ATTITUDE_QUATERNION` and `ATTITUDE` at the configured rate,
//! `ODOMETRY` if asked, and a `HEARTBEAT` every second. Nothing here can slow the pipeline: in
//! the live flow a subscriber never holds a publisher back, and the link never blocks (a message
//! that cannot go now is dropped and counted in `overruns` on `/diagnostics`).
//!
//! Health (`/diagnostics`, `attitude/mavlink`): `samples_in` attitudes received, `samples_out`
//! `ATTITUDE_QUATERNION`s sent, `gaps`/`lost_samples` jumps in the attitudes' `seq`,
//! `frames` MAVLink frames sent, `overruns` frames dropped, `reconnects` of a TCP or serial
//! link, `latency_*` from the sample being read to its `ATTITUDE_QUATERNION` being sent.

use crate::codec::{Decoder, Encoder, Frame};
use crate::link::{Link, LinkError};
use crate::outbound::{self, Decimator, HeartbeatType, Rate, Rates};
use crate::peer::{PeerChoice, Prefer};
use crate::url::LinkUrl;
use serde::{Deserialize, Serialize};
use shared::ipc::{self, Inbox, IpcError, Outbox, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::seq::SeqTracker;
use shared::time::monotonic_ns;
use shared::{Attitude, AttitudeStatus, CommonConfig, Health, ImuSample, ProcessRole, SessionInfo};
use std::cell::RefCell;
use std::time::Duration;

/// How often the link is serviced without an attitude: a stream's unsent bytes, a reconnect,
/// what the peer sends (a udpin link learns its peer from it).
const LINK_PERIOD: Duration = Duration::from_millis(20);
/// Heartbeats go out at 1 Hz, as MAVLink asks.
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Recent samples kept to find the gyro rates of an attitude by `seq`.
const RATE_RING: usize = 256;

/// `[mavlink]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Where to send: `udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpout:HOST:PORT` or
    /// `serial:DEVICE:BAUD`. `attitude run` starts the output only when this is set.
    pub url: Option<LinkUrl>,
    /// `ATTITUDE_QUATERNION`/`ATTITUDE`/`ODOMETRY` rate: Hz by device time, or `"full"` (every
    /// attitude). Default 50.
    pub rate: Rate,
    /// System id of our messages. Default 1 (a companion computer shares its vehicle's).
    pub system_id: u8,
    /// Component id. Default 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`).
    pub component_id: u8,
    /// What the heartbeat says we are: `onboard-controller` (default) or `quadrotor` (to see
    /// the attitude in a ground station with no flight controller on the link).
    pub heartbeat: HeartbeatType,
    /// Also send `ATTITUDE` (#30). Default true.
    pub attitude: bool,
    /// Also send `ODOMETRY` (#331), for a flight controller that fuses external attitude.
    /// Default false.
    pub odometry: bool,
    /// Health report period, s. Default 1.
    pub health_period_s: f64,
    /// `udpin` only: the one peer to send to. Default: none (see [`crate::peer`]).
    pub peer: Option<std::net::SocketAddr>,
    /// `udpin`: the ground station's system id, the one that may take the link over. Default
    /// 255 (QGroundControl's, Mission Planner's).
    pub gcs_system_id: u8,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            url: None,
            rate: Rate::default(),
            system_id: 1,
            component_id: 191,
            heartbeat: HeartbeatType::default(),
            attitude: true,
            odometry: false,
            health_period_s: 1.0,
            peer: None,
            gcs_system_id: 255,
        }
    }
}

impl Config {
    /// Checks what serde cannot (the rate is checked as it is read); the error names the key.
    pub fn validate(&self) -> Result<(), shared::config::ConfigError> {
        if self.system_id == 0 {
            // 0 is the broadcast id: a receiver takes such messages as from no one.
            return Err(shared::config::ConfigError::OutOfRange {
                key: "mavlink.system_id",
                value: "0".to_owned(),
                expected: "1–255 (0 is MAVLink's broadcast id)",
            });
        }
        shared::config::seconds(
            "mavlink.health_period_s",
            self.health_period_s,
            0.01,
            3600.0,
            "0.01 to 3600 seconds",
        )?;
        Ok(())
    }
}

/// Command-line overrides of [`Config`] (for `run` and `mavlink`).
#[derive(Debug, Clone, Default, clap::Args)]
#[group(skip)]
pub struct Args {
    /// Send the attitude as MAVLink to URL: udpout:HOST:PORT (a ground station on 14550),
    /// udpin:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD (a flight controller's TELEM2)
    /// [config: mavlink.url].
    #[arg(long = "mavlink", value_name = "URL", help_heading = "MAVLink")]
    pub mavlink_url: Option<LinkUrl>,
    /// Attitude message rate: Hz (by device time) or `full` (every attitude) [config:
    /// mavlink.rate; default 50].
    #[arg(
        long = "mavlink-rate",
        value_name = "HZ|full",
        help_heading = "MAVLink"
    )]
    pub mavlink_rate: Option<Rate>,
    /// Also send ODOMETRY (#331) for a flight controller that fuses external attitude
    /// [config: mavlink.odometry].
    #[arg(long = "mavlink-odometry", help_heading = "MAVLink")]
    pub mavlink_odometry: bool,
    /// System id of our messages [config: mavlink.system_id; default 1].
    #[arg(
        long = "mavlink-system-id",
        value_name = "ID",
        help_heading = "MAVLink"
    )]
    pub mavlink_system_id: Option<u8>,
    /// Component id of our messages [config: mavlink.component_id; default 191].
    #[arg(
        long = "mavlink-component-id",
        value_name = "ID",
        help_heading = "MAVLink"
    )]
    pub mavlink_component_id: Option<u8>,
}

impl Args {
    /// Applies the overrides.
    pub fn apply(&self, cfg: &mut Config) {
        if let Some(url) = &self.mavlink_url {
            cfg.url = Some(url.clone());
        }
        if let Some(rate) = self.mavlink_rate {
            cfg.rate = rate;
        }
        if self.mavlink_odometry {
            cfg.odometry = true;
        }
        if let Some(id) = self.mavlink_system_id {
            cfg.system_id = id;
        }
        if let Some(id) = self.mavlink_component_id {
            cfg.component_id = id;
        }
    }
}

/// Errors of the MAVLink output.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No URL was given.
    #[error("no MAVLink URL: give one (e.g. udpout:127.0.0.1:14550) or set [mavlink] url")]
    NoUrl,
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A peer configured for a link that is not `udpin`.
    #[error("mavlink.peer = {peer} applies to a udpin: link only, not {url}")]
    PeerNotUdpIn {
        /// The peer.
        peer: std::net::SocketAddr,
        /// The link.
        url: String,
    },
    /// An IPC failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

impl Error {
    /// The exit code (`shared::exit`): a missing URL is bad usage.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::NoUrl | Self::PeerNotUdpIn { .. } => shared::exit::USAGE,
            Self::Link(_) => shared::exit::FAILURE,
            Self::Ipc(_) => shared::exit::IPC,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Attitudes received.
    pub attitudes: u64,
    /// `ATTITUDE_QUATERNION`s sent.
    pub sent: u64,
    /// Frames dropped by the link.
    pub dropped: u64,
}

/// The session record: process, version, link and what goes out.
fn session_json(cfg: &Config, url: &LinkUrl) -> String {
    let mut messages = vec!["HEARTBEAT", "ATTITUDE_QUATERNION"];
    if cfg.attitude {
        messages.push("ATTITUDE");
    }
    if cfg.odometry {
        messages.push("ODOMETRY");
    }
    serde_json::json!({
        "process": "mavlink",
        "version": env!("CARGO_PKG_VERSION"),
        "url": url.to_string(),
        "rate": cfg.rate.to_string(),
        "system_id": cfg.system_id.to_string(),
        "component_id": cfg.component_id.to_string(),
        "heartbeat": format!("{:?}", cfg.heartbeat),
        "messages": messages.join(","),
        "frames": "body FRD, world NED",
    })
    .to_string()
}

/// The sending side: link, encoder, decimation and counters.
struct Sender {
    cfg: Config,
    link: Link,
    encoder: Encoder,
    /// What the peer sends us: read and dropped (a udpin link chooses its peer from it).
    incoming: Decoder,
    /// A udpin link's peer.
    peer: Option<PeerChoice>,
    decimator: Decimator,
    rates: Box<[(u64, [f64; 3])]>,
    seq: SeqTracker,
    latency: LatencyWindow,
    received: u64,
    sent: u64,
    resets: u8,
}

impl Sender {
    fn new(cfg: &Config, link: Link) -> Self {
        let peer = link
            .is_udp_in()
            .then(|| PeerChoice::new(cfg.peer, Prefer::FirstThenSystem(cfg.gcs_system_id)));
        let mut link = link;
        if let Some(addr) = cfg.peer {
            link.set_peer(addr);
        }
        Self {
            cfg: cfg.clone(),
            link,
            encoder: Encoder::new(cfg.system_id, cfg.component_id),
            incoming: Decoder::default(),
            peer,
            decimator: Decimator::default(),
            rates: vec![(u64::MAX, [0.0; 3]); RATE_RING].into_boxed_slice(),
            seq: SeqTracker::default(),
            latency: LatencyWindow::new(),
            received: 0,
            sent: 0,
            resets: 0,
        }
    }

    fn send(&mut self, msg: &crate::dialect::MavMessage) -> bool {
        let frame = self.encoder.encode(msg);
        self.link.send(frame)
    }

    fn remember_sample(&mut self, s: &ImuSample) {
        self.rates[(s.seq % RATE_RING as u64) as usize] = (s.seq, s.gyro_radps);
    }

    fn rates_of(&self, seq: u64) -> Option<Rates> {
        let (s, gyro) = self.rates[(seq % RATE_RING as u64) as usize];
        (s == seq).then(|| Rates::from_gyro_flu(gyro))
    }

    /// One attitude in: decimated, then out as the configured messages.
    fn on_attitude(&mut self, a: &Attitude, samples: &Inbox<ImuSample>) -> Result<(), IpcError> {
        self.received += 1;
        self.seq.observe(a.seq);
        if a.status & AttitudeStatus::RESET != 0 {
            self.resets = self.resets.wrapping_add(1);
        }
        if !self.decimator.due(self.cfg.rate, a.t_device_ns) {
            return Ok(());
        }
        let rates = match self.rates_of(a.seq) {
            Some(r) => r,
            None => {
                // Its sample may have been published after the samples were last drained.
                self.drain_samples(samples)?;
                self.rates_of(a.seq).unwrap_or_else(Rates::unknown)
            }
        };
        if self.send(&outbound::attitude_quaternion(a, rates)) {
            self.sent += 1;
            self.latency
                .record(monotonic_ns().saturating_sub(a.t_host_read_ns));
        }
        if self.cfg.attitude {
            self.send(&outbound::attitude(a, rates));
        }
        if self.cfg.odometry {
            self.send(&outbound::odometry(a, rates, self.resets));
        }
        Ok(())
    }

    fn drain_samples(&mut self, samples: &Inbox<ImuSample>) -> Result<(), IpcError> {
        samples.drain(|s| self.remember_sample(s)).map(drop)
    }

    /// Flushes a stream, reconnects, and reads (and forgets) what the peer sent.
    fn service_link(&mut self) {
        self.link.flush();
        let mut buf = [0u8; 2048];
        for _ in 0..64 {
            let n = self.link.recv(&mut buf);
            if n == 0 {
                break;
            }
            self.incoming.push(&buf[..n]);
            let frames: Vec<Frame> = std::iter::from_fn(|| self.incoming.next_frame()).collect();
            self.choose_peer(&frames);
        }
    }

    /// A udpin link: whether the datagram just read moves the peer ([`crate::peer`]).
    fn choose_peer(&mut self, frames: &[Frame]) {
        let (Some(choice), Some(from)) = (self.peer.as_mut(), self.link.last_sender()) else {
            return;
        };
        // A datagram holds whole frames: what one left unfinished is no start of the next
        // sender's.
        self.incoming.discard_partial();
        if let Some(peer) = choice.on_frames(from, frames) {
            self.link.set_peer(peer);
        }
    }

    fn health(&mut self, final_report: bool) -> Health {
        let lat = self.latency.take_summary();
        let link = self.link.counters();
        let incoming = self.incoming.counters();
        let mut h = Health::new(ProcessRole::Mavlink);
        h.t_host_ns = monotonic_ns();
        h.samples_in = self.received;
        h.samples_out = self.sent;
        h.gaps = self.seq.gaps();
        h.lost_samples = self.seq.lost();
        h.frames = link.frames_sent;
        h.overruns = link.frames_dropped;
        h.reconnects = link.reconnects;
        h.checksum_errors = incoming.checksum_errors;
        h.resyncs = incoming.resyncs;
        h.latency_p50_ns = lat.p50_ns;
        h.latency_p99_ns = lat.p99_ns;
        h.latency_max_ns = lat.max_ns;
        h.final_report = u32::from(final_report);
        h
    }
}

/// Runs until SIGINT/SIGTERM, then sends what is queued and stops.
pub fn run(common: &CommonConfig, cfg: &Config) -> Result<RunReport, Error> {
    let url = cfg.url.clone().ok_or(Error::NoUrl)?;
    if let Some(peer) = cfg.peer {
        if !matches!(url, LinkUrl::UdpIn { .. }) {
            return Err(Error::PeerNotUdpIn {
                peer,
                url: url.to_string(),
            });
        }
    }
    let link = Link::open(&url)?;
    let pipeline = Pipeline::open(ProcessRole::Mavlink, common)?;
    let health_out: Outbox<Health> = pipeline.publisher(Topic::Health)?;
    let session_out: Outbox<SessionInfo> = pipeline.publisher(Topic::Session)?;
    if let Some(info) = SessionInfo::new(ProcessRole::Mavlink, &session_json(cfg, &url)) {
        session_out.publish(info)?;
    }
    let mut first = Health::new(ProcessRole::Mavlink);
    first.t_host_ns = monotonic_ns();
    health_out.publish(first)?;
    session_out.update_connections()?;
    // Samples first, so that an attitude's sample is already queued when the attitude comes.
    let samples = pipeline.polled_subscriber::<ImuSample>(Topic::Imu)?;
    let attitudes = pipeline.subscriber::<Attitude>(Topic::Attitude)?;
    tracing::info!(
        url = %url,
        rate = %cfg.rate,
        prefix = common.prefix,
        "MAVLink output of {}",
        attitudes.name()
    );

    let sender = RefCell::new(Sender::new(cfg, link));
    let waitset = ipc::waitset()?;
    let on_attitude = attitudes.attach(&waitset)?.ok_or_else(|| {
        IpcError::waitset(
            "attach the attitudes",
            "the attitude subscriber has no listener",
        )
    })?;
    let on_health = waitset
        .attach_interval(shared::config::duration_s(cfg.health_period_s.max(0.01)))
        .map_err(|e| IpcError::waitset("attach the health timer", e))?;
    let on_heartbeat = waitset
        .attach_interval(HEARTBEAT_PERIOD)
        .map_err(|e| IpcError::waitset("attach the heartbeat timer", e))?;
    let on_link = waitset
        .attach_interval(LINK_PERIOD)
        .map_err(|e| IpcError::waitset("attach the link timer", e))?;
    let heartbeat = outbound::heartbeat(cfg.heartbeat);
    sender.borrow_mut().send(&heartbeat);

    let mut failure: Option<IpcError> = None;
    let drain = |failure: &mut Option<IpcError>| {
        let mut s = sender.borrow_mut();
        let result = s.drain_samples(&samples).and_then(|()| {
            attitudes
                .try_drain(|a| s.on_attitude(a, &samples))
                .and_then(|r| r.map(drop))
        });
        if let Err(e) = result {
            failure.get_or_insert(e);
        }
    };
    let outcome = ipc::wait_and_process(&waitset, |id| {
        if id.has_event_from(&on_attitude) || id.has_event_from(&on_link) {
            drain(&mut failure);
        }
        if id.has_event_from(&on_link) {
            sender.borrow_mut().service_link();
        }
        if id.has_event_from(&on_heartbeat) {
            sender.borrow_mut().send(&heartbeat);
        }
        if id.has_event_from(&on_health) {
            let h = sender.borrow_mut().health(false);
            if let Err(e) = health_out
                .publish(h)
                .and_then(|_| session_out.update_connections())
            {
                failure.get_or_insert(e);
            }
        }
        if failure.is_some() {
            iceoryx2::prelude::CallbackProgression::Stop
        } else {
            iceoryx2::prelude::CallbackProgression::Continue
        }
    });
    // What is already queued still goes out.
    drain(&mut failure);
    sender.borrow_mut().link.flush();
    let final_health = sender.borrow_mut().health(true);
    health_out.publish(final_health)?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    outcome?;
    let s = sender.borrow();
    let report = RunReport {
        attitudes: s.received,
        sent: s.sent,
        dropped: s.link.counters().frames_dropped,
    };
    tracing::info!(?report, "MAVLink output stopped");
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_defaults_hold() {
        let c = Config::default();
        assert_eq!(
            (c.rate, c.system_id, c.component_id),
            (Rate::Hz(50.0), 1, 191)
        );
        assert!(c.attitude && !c.odometry && c.url.is_none());
    }

    #[test]
    fn a_config_section_reads_back_equal() {
        let text = "url = \"serial:/dev/ttyAMA0:921600\"\nrate = \"full\"\nodometry = true\nheartbeat = \"quadrotor\"\n";
        let cfg: Config = toml::from_str(text).unwrap();
        assert_eq!(cfg.rate, Rate::Full);
        assert_eq!(cfg.heartbeat, HeartbeatType::Quadrotor);
        let back: Config = toml::from_str(&toml::to_string(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
        assert!(toml::from_str::<Config>("urll = \"x\"").is_err());
    }
}
