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
//! link, `latency_*` from the sample being read to its `ATTITUDE_QUATERNION` being sent;
//! `clock_*` the autopilot's clock from `TIMESYNC` (offset autopilot − host, skew, half the round
//! trips as the jitter, restarts after a reboot, `clock_unsynced_out` messages stamped before it
//! was known).
//!
//! Time (`[mavlink] time_base`, [`TimeBase`]): every message is stamped with its sample's
//! measurement time on the host's clock (`ImuSample::t_host_measured_ns`, joined to the attitude
//! by `seq`), either as it is (`host`) or mapped onto the autopilot's clock through the
//! [`mavlink_wire::timesync`] estimate (`autopilot`, once synchronised; before, device time as before,
//! counted). The link's socket or port is attached to the wait set, so that a `TIMESYNC` is
//! stamped when it arrives rather than at the next poll: half a 20 ms poll would be the
//! error otherwise.

use iceoryx2_bb_posix::file_descriptor::{FileDescriptor, FileDescriptorBased};
use iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing;
use mavlink_wire::codec::{Decoder, Encoder, Frame};
use mavlink_wire::dialect::{MavAutopilot, MavMessage};
use mavlink_wire::link::{Link, LinkError};
use mavlink_wire::outbound::{self, Decimator, HeartbeatType, Rate, Rates};
use mavlink_wire::peer::{PeerChoice, Prefer};
use mavlink_wire::timesync::{Handled, Outcome, TimeSync};
use mavlink_wire::url::LinkUrl;
use serde::{Deserialize, Serialize};
use shared::ipc::{self, Inbox, IpcError, Outbox, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::seq::SeqTracker;
use shared::time::{monotonic_ns, realtime_ns};
use shared::{
    Attitude, AttitudeStatus, ClockSyncReport, CommonConfig, Health, ImuSample, ProcessRole,
    SessionInfo,
};
use std::cell::RefCell;
use std::time::Duration;

/// How often the link is serviced without an attitude: a stream's unsent bytes, a reconnect,
/// what the peer sends (a udpin link learns its peer from it).
const LINK_PERIOD: Duration = Duration::from_millis(20);
/// Heartbeats go out at 1 Hz, as MAVLink asks.
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Recent samples kept to find the gyro rates and measurement time of an attitude by `seq`.
const RATE_RING: usize = 256;

/// What the messages' `time_boot_ms` and `time_usec` are counted in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TimeBase {
    /// `host` for PX4 (as its HEARTBEAT says), `autopilot` for any other autopilot (ArduPilot);
    /// device time until the autopilot is heard (the default).
    #[default]
    Auto,
    /// The autopilot's clock, through `TIMESYNC` (device time, counted, until synchronised).
    Autopilot,
    /// The host's `CLOCK_MONOTONIC`, the clock our `TIMESYNC` replies carry: PX4 maps a
    /// companion's `ODOMETRY.time_usec` onto its own clock itself, through the `TIMESYNC` it
    /// runs with us, and would move a stamp already in its time by the offset once more.
    Host,
}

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
    /// `udpin` only: the one peer to send to. Default: none (see [`mavlink_wire::peer`]).
    pub peer: Option<std::net::SocketAddr>,
    /// `udpin`: the ground station's system id, the one that may take the link over. Default
    /// 255 (QGroundControl's, Mission Planner's).
    pub gcs_system_id: u8,
    /// Run `TIMESYNC` with the autopilot: answer its requests, send ours. Default true.
    pub timesync: bool,
    /// Our `TIMESYNC` requests' period once synchronised, s (10 Hz before). Default 1.
    pub timesync_period_s: f64,
    /// What the messages' times are counted in: `auto` (default), `autopilot` or `host`
    /// ([`TimeBase`]).
    pub time_base: TimeBase,
    /// MAVLink 2 signing: the key file (the 32-byte secret as 64 hex digits or 32 bytes;
    /// [`mavlink_wire::signing`]). With it every frame goes signed and only validly signed frames
    /// are heard. Default: none.
    pub signing_key: Option<std::path::PathBuf>,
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
            timesync: true,
            timesync_period_s: 1.0,
            time_base: TimeBase::default(),
            signing_key: None,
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
        shared::config::seconds(
            "mavlink.timesync_period_s",
            self.timesync_period_s,
            0.1,
            60.0,
            "0.1 to 60 seconds",
        )?;
        mavlink_wire::signing::check_signing_key(
            "mavlink.signing_key",
            self.signing_key.as_deref(),
        )?;
        if !self.timesync && self.time_base != TimeBase::Host {
            // The autopilot's clock is known only through TIMESYNC.
            return Err(shared::config::ConfigError::OutOfRange {
                key: "mavlink.time_base",
                value: format!("{:?} with mavlink.timesync = false", self.time_base).to_lowercase(),
                expected: "\"host\" when mavlink.timesync = false (the autopilot's clock is \
                           known only through TIMESYNC)",
            });
        }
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
    /// The signing key file cannot be used.
    #[error(transparent)]
    Key(#[from] mavlink_wire::signing::KeyError),
}

/// A missing URL is bad usage.
impl shared::exit::ExitStatus for Error {
    fn exit_code(&self) -> Option<u8> {
        Some(match self {
            Self::NoUrl | Self::PeerNotUdpIn { .. } | Self::Key(_) => shared::exit::USAGE,
            Self::Link(_) => shared::exit::FAILURE,
            Self::Ipc(_) => shared::exit::IPC,
        })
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

/// A link's descriptor as the wait set takes it (not owned: the link closes it).
#[derive(Debug)]
struct LinkFd(FileDescriptor);

impl LinkFd {
    fn new(fd: std::os::fd::RawFd) -> Option<Self> {
        FileDescriptor::non_owning_new(fd).map(Self)
    }
}

impl FileDescriptorBased for LinkFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}

impl SynchronousMultiplexing for LinkFd {}

/// The session record: process, version, link and what goes out.
fn session_json(cfg: &Config, url: &LinkUrl) -> String {
    let mut messages = vec!["HEARTBEAT", "SYSTEM_TIME", "ATTITUDE_QUATERNION"];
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
        "timesync": cfg.timesync.to_string(),
        "time_base": format!("{:?}", cfg.time_base).to_lowercase(),
        "signing": cfg.signing_key.is_some().to_string(),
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
    /// Recent samples by `seq`: (seq, gyro, measurement time on the host's clock).
    rates: Box<[(u64, [f64; 3], u64)]>,
    seq: SeqTracker,
    latency: LatencyWindow,
    received: u64,
    sent: u64,
    resets: u8,
    timesync: Option<TimeSync>,
    /// What the autopilot's HEARTBEAT says it is (for [`TimeBase::Auto`]).
    autopilot: Option<MavAutopilot>,
    /// Messages sent stamped in device time for want of the autopilot's clock.
    unsynced_out: u64,
    /// Whether the last attitude sent was stamped in the autopilot's time (for the log).
    was_synced: bool,
}

impl Sender {
    fn new(
        cfg: &Config,
        link: Link,
        (signer, verifier): (
            Option<mavlink_wire::signing::Signer>,
            Option<mavlink_wire::signing::Verifier>,
        ),
    ) -> Self {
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
            encoder: Encoder::new(cfg.system_id, cfg.component_id).with_signing(signer),
            incoming: Decoder::with_signing(verifier),
            peer,
            decimator: Decimator::default(),
            rates: vec![(u64::MAX, [0.0; 3], 0); RATE_RING].into_boxed_slice(),
            seq: SeqTracker::default(),
            latency: LatencyWindow::new(),
            received: 0,
            sent: 0,
            resets: 0,
            timesync: cfg.timesync.then(|| {
                TimeSync::new(
                    cfg.system_id,
                    cfg.component_id,
                    (cfg.timesync_period_s * 1e9) as u64,
                )
            }),
            autopilot: None,
            unsynced_out: 0,
            was_synced: false,
        }
    }

    fn send(&mut self, msg: &mavlink_wire::dialect::MavMessage) -> bool {
        let frame = self.encoder.encode(msg);
        self.link.send(frame)
    }

    fn remember_sample(&mut self, s: &ImuSample) {
        self.rates[(s.seq % RATE_RING as u64) as usize] =
            (s.seq, s.gyro_radps, s.t_host_measured_ns);
    }

    /// The gyro rates and the measurement time (host, 0 = unknown) of sample `seq`.
    fn sample_of(&self, seq: u64) -> Option<(Rates, u64)> {
        let (s, gyro, measured) = self.rates[(seq % RATE_RING as u64) as usize];
        (s == seq).then(|| (Rates::from_gyro_flu(gyro), measured))
    }

    /// The time base in use now ([`TimeBase::Auto`] resolved by the autopilot's HEARTBEAT;
    /// `None`: not known yet).
    fn time_base(&self) -> Option<TimeBase> {
        match self.cfg.time_base {
            TimeBase::Auto => self.autopilot.map(|kind| {
                if kind == MavAutopilot::MAV_AUTOPILOT_PX4 {
                    TimeBase::Host
                } else {
                    TimeBase::Autopilot
                }
            }),
            base => Some(base),
        }
    }

    /// The stamp of attitude `a` (ns, in the time base: module docs), and whether it is in the
    /// chosen base (false: device time, the base not known yet).
    fn stamp(&self, a: &Attitude, measured_ns: u64) -> (u64, bool) {
        // The measurement time; a sample no longer in the ring (or from a source without one)
        // was at least read at t_host_read_ns.
        let host_ns = if measured_ns != 0 {
            measured_ns
        } else {
            a.t_host_read_ns
        };
        match self.time_base() {
            Some(TimeBase::Host) => (host_ns, true),
            Some(TimeBase::Autopilot) => match self
                .timesync
                .as_ref()
                .and_then(|t| t.estimator().to_remote_ns(host_ns))
            {
                Some(t) => (t, true),
                None => (a.t_device_ns, false),
            },
            _ => (a.t_device_ns, false),
        }
    }

    /// One attitude in: decimated, then out as the configured messages.
    fn on_attitude(&mut self, a: &Attitude, samples: &Inbox<ImuSample>) -> Result<(), IpcError> {
        self.received += 1;
        self.seq.observe(a.seq);
        if a.status.contains(AttitudeStatus::RESET) {
            self.resets = self.resets.wrapping_add(1);
        }
        if !self.decimator.due(self.cfg.rate, a.t_device_ns) {
            return Ok(());
        }
        let (rates, measured_ns) = match self.sample_of(a.seq) {
            Some(r) => r,
            None => {
                // Its sample may have been published after the samples were last drained.
                self.drain_samples(samples)?;
                self.sample_of(a.seq).unwrap_or((Rates::unknown(), 0))
            }
        };
        let (t_ns, synced) = self.stamp(a, measured_ns);
        if synced != self.was_synced {
            self.was_synced = synced;
            if synced {
                tracing::info!(
                    base = ?self.time_base(),
                    unsynced_before = self.unsynced_out,
                    "MAVLink times now in the {:?} time base",
                    self.time_base().unwrap_or_default()
                );
            } else {
                tracing::warn!("the autopilot's clock is lost (a reboot?): device time until it is synchronised again");
            }
        }
        let mut unsynced = 0;
        if self.send(&outbound::attitude_quaternion(a, rates, t_ns)) {
            self.sent += 1;
            unsynced += 1;
            self.latency
                .record(monotonic_ns().saturating_sub(a.t_host_read_ns));
        }
        if self.cfg.attitude && self.send(&outbound::attitude(a, rates, t_ns)) {
            unsynced += 1;
        }
        if self.cfg.odometry && self.send(&outbound::odometry(a, rates, self.resets, t_ns)) {
            unsynced += 1;
        }
        if !synced {
            self.unsynced_out += unsynced;
        }
        Ok(())
    }

    /// Sends a `TIMESYNC` request when one is due; its `ts1` is taken right before it goes.
    fn timesync_tick(&mut self) {
        let Some(ts) = self.timesync.as_mut() else {
            return;
        };
        if let Some(request) = ts.request_due(monotonic_ns()) {
            self.send(&request);
        }
    }

    /// The heartbeat, and `SYSTEM_TIME` with it.
    fn heartbeat(&mut self, heartbeat: &mavlink_wire::dialect::MavMessage) {
        self.send(heartbeat);
        self.send(&outbound::system_time(realtime_ns(), monotonic_ns()));
    }

    /// What a frame from the link asks of us: a `TIMESYNC` to answer or take, the autopilot's
    /// HEARTBEAT (what it is, for [`TimeBase::Auto`]).
    fn on_frame(&mut self, frame: &Frame, read_ns: u64) {
        match &frame.message {
            Some(MavMessage::TIMESYNC(m)) => {
                let Some(ts) = self.timesync.as_mut() else {
                    return;
                };
                match ts.on_timesync(frame.system_id, frame.component_id, m, read_ns) {
                    Handled::Reply(reply) => {
                        self.send(&MavMessage::TIMESYNC(reply));
                    }
                    Handled::Took(Outcome::Restarted(why)) => tracing::warn!(
                        ?why,
                        "the autopilot's clock started anew (a reboot?): synchronising again"
                    ),
                    Handled::Took(_) | Handled::Ignored => {}
                }
            }
            Some(MavMessage::HEARTBEAT(h))
                if frame.system_id == self.cfg.system_id
                    && frame.component_id == mavlink_wire::timesync::AUTOPILOT_COMPONENT
                    && self.autopilot != Some(h.autopilot) =>
            {
                tracing::info!(autopilot = ?h.autopilot, "the autopilot is heard");
                self.autopilot = Some(h.autopilot);
            }
            _ => {}
        }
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
            // When the bytes were read: a TIMESYNC's time (the link wakes us as they arrive).
            let read_ns = monotonic_ns();
            if n == 0 {
                break;
            }
            self.incoming.push(&buf[..n]);
            let frames: Vec<Frame> = std::iter::from_fn(|| self.incoming.next_frame()).collect();
            self.choose_peer(&frames);
            for frame in &frames {
                self.on_frame(frame, read_ns);
            }
        }
    }

    /// A udpin link: whether the datagram just read moves the peer ([`mavlink_wire::peer`]).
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
        h.auth_rejected = incoming.auth_rejected;
        h.latency_p50_ns = lat.p50_ns;
        h.latency_p99_ns = lat.p99_ns;
        h.latency_max_ns = lat.max_ns;
        h.final_report = u32::from(final_report);
        if let Some(ts) = &self.timesync {
            let est = ts.estimator();
            let now = monotonic_ns();
            h.clock_sync = if est.synced() {
                ClockSyncReport::CONVERGED
            } else {
                ClockSyncReport::CONVERGING
            };
            h.clock_offset_ns = est.offset_ns(now).unwrap_or(0);
            h.clock_skew_ppb = est.skew_ppb().unwrap_or(0);
            let (p50, p99) = est.rtt_percentiles_ns();
            h.clock_jitter_p50_ns = p50 / 2;
            h.clock_jitter_p99_ns = p99 / 2;
            h.clock_restarts = est.restarts();
            h.clock_unsynced_out = self.unsynced_out;
        }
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
    let signing = mavlink_wire::signing::load_signing(cfg.signing_key.as_deref())?;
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

    let sender = RefCell::new(Sender::new(cfg, link, signing));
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
    sender.borrow_mut().heartbeat(&heartbeat);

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
    let outcome = loop {
        // The link's descriptor wakes us when bytes arrive (a TIMESYNC is stamped then, not at
        // the next poll); a stream that reconnects has a new one, attached anew.
        let fd = sender.borrow().link.raw_fd();
        let link_fd = fd.and_then(LinkFd::new);
        let on_readable = link_fd
            .as_ref()
            .map(|f| waitset.attach_notification(f))
            .transpose()
            .map_err(|e| IpcError::waitset("attach the link", Box::new(e)))?;
        let mut fd_changed = false;
        let outcome = ipc::wait_and_process(&waitset, |id| {
            let readable = on_readable.as_ref().is_some_and(|g| id.has_event_from(g));
            let tick = id.has_event_from(&on_link);
            if readable || tick {
                sender.borrow_mut().service_link();
            }
            if id.has_event_from(&on_attitude) || tick {
                drain(&mut failure);
            }
            if tick {
                let mut s = sender.borrow_mut();
                s.timesync_tick();
                fd_changed = s.link.raw_fd() != fd;
            }
            if id.has_event_from(&on_heartbeat) {
                sender.borrow_mut().heartbeat(&heartbeat);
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
            if failure.is_some() || fd_changed {
                iceoryx2::prelude::CallbackProgression::Stop
            } else {
                iceoryx2::prelude::CallbackProgression::Continue
            }
        });
        drop(on_readable);
        if !(fd_changed && failure.is_none() && outcome.is_ok()) {
            break outcome;
        }
    };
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
