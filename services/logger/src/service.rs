//! The logger process: subscribe to every topic, write everything into one MCAP file, publish
//! its own health, and finish the file on SIGINT/SIGTERM.
//!
//! ```no_run
//! use logger::service::{run, Config};
//! use shared::CommonConfig;
//! let cfg = Config { output: "flight.mcap".into(), ..Config::default() };
//! let report = run(&CommonConfig::default(), &cfg)?; // returns after SIGINT/SIGTERM
//! println!("{} messages in {}", report.mcap_messages, report.output.display());
//! # Ok::<(), logger::service::Error>(())
//! ```
//!
//! The file is written directly at `output` (no temporary name), so a logger killed with
//! SIGKILL leaves a readable file there, complete up to its last closed chunk (see
//! [`recording::reader`]).
//!
//! The logger's own [`Health`] (about once a second, and a final one with `final_report = 1`,
//! which also goes into the file): `samples_in` = messages received from other processes,
//! `samples_out` = of those, written; `gaps` / `lost_samples` = jumps in the `seq` of
//! `ImuSample`s; `overruns` = attitudes lost by `seq` (jumps in the fuser's output as seen
//! here); latency = `Attitude::t_host_publish_ns` → written to the file (host monotonic).

use recording::split;
use recording::writer::{
    ChannelPlan, Profile, Recorder, RecorderOptions, RecorderStats, WriteError,
};
use serde::{Deserialize, Serialize};
use shared::config::ConfigError;
use shared::ipc::{self, waitset, Inbox, IpcError, Outbox, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::seq::SeqTracker;
use shared::time::{monotonic_ns, realtime_ns};
use shared::units::{parse_duration, parse_size};
use shared::{Attitude, CommonConfig, Health, ImuSample, ProcessRole, SessionInfo};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tracing::{debug, error, info, warn};

/// How often the WaitSet wakes without data: chunk-age checks, health timing, the stop flag.
pub const TICK: Duration = Duration::from_millis(100);
/// Period of the logger's own health reports.
pub const HEALTH_PERIOD: Duration = Duration::from_secs(1);

/// Logger settings (`[logger]` in the TOML file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The MCAP file to write. Default `session.mcap`.
    pub output: PathBuf,
    /// Close a chunk (and push it to the OS) once it spans this much log time, seconds; bounds
    /// what a crash can lose. Default 1.0 s, range 0.01–3600 s.
    pub chunk_duration_s: f64,
    /// Close a chunk once its messages hold this many uncompressed bytes. Default 1 MiB
    /// (1 048 576), range 4 KiB–64 MiB.
    pub chunk_size_bytes: u64,
    /// zstd compression level: 0 = zstd's default (3), 1 (fastest) to 22 (smallest). Default 6:
    /// 3 % smaller than 3 for about a fifth more of the logger's CPU, 2 % of a core at 2 kHz
    /// (BENCHMARKS.md, "Recording size"). (Negative zstd levels are not accepted by the MCAP
    /// writer.)
    pub compression_level: i32,
    /// The zstd level instead of `compression_level` when the pipeline runs as fast as possible
    /// (`flow = "as-fast-as-possible"`: a replay at `--speed max`, an unpaced synthetic
    /// source): there the logger's compression is what bounds the whole run's speed (level 6
    /// took 45 % of the three processes' CPU), and a few percent of file size matter less.
    /// Same range. Default 1. (`--compression-level` sets both.)
    pub unpaced_compression_level: i32,
    /// Replace an existing file at `output`. When false, an existing file is an error. Default
    /// true. (Under a supervisor that restarts the logger, false keeps a crashed recording.)
    pub overwrite: bool,
    /// `fsync` after every chunk, so a power loss also loses at most the open chunk. Default
    /// true.
    pub sync_each_chunk: bool,
    /// Start a new file once the current one holds this many bytes (parts `NAME_000.mcap`,
    /// `NAME_001.mcap`, … beside `output`). A part ends at the first chunk boundary past the
    /// limit, so it may exceed it by up to one compressed chunk. Default: no size limit.
    pub split_size_bytes: Option<u64>,
    /// Start a new file once the current one spans this much log time, s. Default: none.
    pub split_duration_s: Option<f64>,
    /// Which channels: `"compact"` (default: `/imu/sample` and `/attitude/detail`, every field
    /// bit exact at full rate, `/attitude/pose` at 50 Hz, `/diagnostics`) or `"ros"` (every
    /// channel at full rate, the standard ROS messages too). Recorded in the `session` metadata.
    pub profile: Profile,
    /// Exactly these topics instead of the profile's, at full rate (e.g. `["/imu/sample",
    /// "/attitude/detail", "/imu/data"]`). Default: none (the profile decides).
    pub topics: Option<Vec<String>>,
    /// Rate of `/attitude/pose` (when recorded), Hz; 0 = every attitude. Default: 50 for
    /// `compact`, every attitude for `ros` and for explicit `topics`. Range 0–100000.
    pub pose_rate_hz: Option<f64>,
    /// Rate of `/attitude/detail` (when recorded), Hz; 0 = every attitude. An attitude where
    /// the filter initialises, resets or starts a new session always has its detail. Default: 10
    /// for `compact` (every estimate is in `/attitude/estimate`), every attitude for `ros` and
    /// for explicit `topics`. Range 0–100000.
    pub detail_rate_hz: Option<f64>,
}

/// The logger's default zstd level (see [`Config::compression_level`]).
pub const DEFAULT_COMPRESSION_LEVEL: i32 = 6;
/// The logger's default zstd level as fast as possible (see
/// [`Config::unpaced_compression_level`]): zstd's fastest.
pub const DEFAULT_UNPACED_COMPRESSION_LEVEL: i32 = 1;

impl Default for Config {
    fn default() -> Self {
        Self {
            output: PathBuf::from("session.mcap"),
            chunk_duration_s: 1.0,
            chunk_size_bytes: 1 << 20,
            compression_level: DEFAULT_COMPRESSION_LEVEL,
            unpaced_compression_level: DEFAULT_UNPACED_COMPRESSION_LEVEL,
            overwrite: true,
            sync_each_chunk: true,
            split_size_bytes: None,
            split_duration_s: None,
            profile: Profile::default(),
            topics: None,
            pose_rate_hz: None,
            detail_rate_hz: None,
        }
    }
}

impl Config {
    /// Checks the ranges serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let d = self.chunk_duration_s;
        if !(d.is_finite() && (0.01..=3600.0).contains(&d)) {
            return Err(ConfigError::OutOfRange {
                key: "logger.chunk_duration_s",
                value: d.to_string(),
                expected: "0.01 to 3600 seconds",
            });
        }
        if !(4096..=(64 << 20)).contains(&self.chunk_size_bytes) {
            return Err(ConfigError::OutOfRange {
                key: "logger.chunk_size_bytes",
                value: self.chunk_size_bytes.to_string(),
                expected: "4096 to 67108864 bytes",
            });
        }
        for (key, level) in [
            ("logger.compression_level", self.compression_level),
            (
                "logger.unpaced_compression_level",
                self.unpaced_compression_level,
            ),
        ] {
            if !(0..=22).contains(&level) {
                return Err(ConfigError::OutOfRange {
                    key,
                    value: level.to_string(),
                    expected: "0 (zstd default) to 22",
                });
            }
        }
        if let Some(size) = self.split_size_bytes {
            if size < self.chunk_size_bytes.max(64 << 10) {
                return Err(ConfigError::OutOfRange {
                    key: "logger.split_size_bytes",
                    value: size.to_string(),
                    expected: "at least 64 KiB and at least chunk_size_bytes",
                });
            }
        }
        if let Some(d) = self.split_duration_s {
            if !(d.is_finite() && d >= self.chunk_duration_s.max(0.1)) {
                return Err(ConfigError::OutOfRange {
                    key: "logger.split_duration_s",
                    value: d.to_string(),
                    expected: "at least 0.1 s and at least chunk_duration_s",
                });
            }
        }
        if let Some(topics) = &self.topics {
            ChannelPlan::of_topics(topics).map_err(|topic| ConfigError::OutOfRange {
                key: "logger.topics",
                value: topic,
                expected: "topics of /imu/data, /imu/sample, /imu/reference, /imu/mag, /attitude, \
                           /attitude/pose, /attitude/estimate, /attitude/detail, /diagnostics",
            })?;
        }
        for (key, rate) in [
            ("logger.pose_rate_hz", self.pose_rate_hz),
            ("logger.detail_rate_hz", self.detail_rate_hz),
        ] {
            if let Some(r) = rate {
                if !(r.is_finite() && (0.0..=100_000.0).contains(&r)) {
                    return Err(ConfigError::OutOfRange {
                        key,
                        value: r.to_string(),
                        expected: "0 (every attitude) to 100000 Hz",
                    });
                }
            }
        }
        if self.output.as_os_str().is_empty() {
            return Err(ConfigError::OutOfRange {
                key: "logger.output",
                value: "\"\"".to_owned(),
                expected: "a file path",
            });
        }
        Ok(())
    }

    /// Whether the recording is split into parts.
    pub fn splits(&self) -> bool {
        self.split_size_bytes.is_some() || self.split_duration_s.is_some()
    }

    /// The file part `index` goes to: `output` itself when not splitting.
    pub fn part_path(&self, index: u32) -> PathBuf {
        if self.splits() {
            split::part_path(&self.output, index)
        } else {
            self.output.clone()
        }
    }

    /// These settings as a pipeline of `flow` uses them: as fast as possible, the
    /// `unpaced_compression_level` is the `compression_level`.
    pub fn for_flow(&self, flow: shared::FlowMode) -> Config {
        let mut cfg = self.clone();
        if flow == shared::FlowMode::AsFastAsPossible {
            cfg.compression_level = self.unpaced_compression_level;
        }
        cfg
    }

    /// The recorder options these settings stand for (call [`Config::validate`] first).
    pub fn recorder_options(&self, hardware_id: &str) -> RecorderOptions {
        RecorderOptions {
            chunk_duration_ns: (self.chunk_duration_s * 1e9) as u64,
            chunk_size_bytes: self.chunk_size_bytes,
            compression_level: u32::try_from(self.compression_level).unwrap_or(0),
            overwrite: self.overwrite,
            sync_each_chunk: self.sync_each_chunk,
            hardware_id: hardware_id.to_owned(),
            plan: self.plan(),
        }
    }

    /// The channels these settings record (call [`Config::validate`] first: an unknown topic
    /// is left out here).
    pub fn plan(&self) -> ChannelPlan {
        let mut plan = match &self.topics {
            Some(topics) => ChannelPlan::of_topics(topics).unwrap_or_else(|_| self.profile.plan()),
            None => self.profile.plan(),
        };
        let interval_ns = |hz: f64| if hz > 0.0 { (1e9 / hz) as u64 } else { 0 };
        if let Some(r) = self.pose_rate_hz {
            plan.pose_interval_ns = interval_ns(r);
        }
        if let Some(r) = self.detail_rate_hz {
            plan.detail_interval_ns = interval_ns(r);
        }
        plan
    }
}

/// Command-line overrides of [`Config`].
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
#[group(skip)]
pub struct Args {
    /// MCAP file to write [config: logger.output; default session.mcap].
    #[arg(long, short = 'o', value_name = "PATH", help_heading = "Recording")]
    pub output: Option<PathBuf>,
    /// Close a chunk after this much log time, seconds [default 1.0].
    #[arg(long, value_name = "SECONDS", help_heading = "Recording")]
    pub chunk_duration: Option<f64>,
    /// Close a chunk after this many uncompressed bytes [default 1048576].
    #[arg(long, value_name = "BYTES", help_heading = "Recording")]
    pub chunk_size: Option<u64>,
    /// zstd level, 0 = zstd's default (3), 1–22, whatever the flow [config:
    /// logger.compression_level, default 6; logger.unpaced_compression_level, default 1, when
    /// the pipeline runs as fast as possible].
    #[arg(
        long,
        value_name = "LEVEL",
        allow_negative_numbers = true,
        help_heading = "Recording"
    )]
    pub compression_level: Option<i32>,
    /// Replace an existing output file [the default].
    #[arg(long, conflicts_with = "no_overwrite", help_heading = "Recording")]
    pub overwrite: bool,
    /// Refuse to replace an existing output file.
    #[arg(long, help_heading = "Recording")]
    pub no_overwrite: bool,
    /// Do not fsync after each chunk (a crash still loses at most the open chunk; a power loss
    /// may lose more).
    #[arg(long, help_heading = "Recording")]
    pub no_sync: bool,
    /// Start a new file (NAME_000.mcap, NAME_001.mcap, …) once one holds this much, e.g. 512MiB.
    #[arg(long, value_name = "SIZE", value_parser = parse_size, help_heading = "Recording")]
    pub split_size: Option<u64>,
    /// Start a new file once one spans this long, e.g. 10min.
    #[arg(long, value_name = "TIME", value_parser = parse_duration, help_heading = "Recording")]
    pub split_duration: Option<Duration>,
    /// Record every channel at full rate, the standard ROS messages too (`/imu/data` as
    /// sensor_msgs/Imu, `/attitude`, …): the `ros` profile [config: logger.profile; default
    /// compact: /imu/sample, /attitude/detail, /attitude/pose at 50 Hz, /diagnostics].
    #[arg(long, help_heading = "Recording")]
    pub ros: bool,
    /// Record exactly these topics, comma-separated, e.g. /imu/sample,/attitude/detail,/imu/data
    /// [config: logger.topics].
    #[arg(
        long,
        value_name = "TOPICS",
        value_delimiter = ',',
        help_heading = "Recording"
    )]
    pub topics: Option<Vec<String>>,
    /// Rate of /attitude/pose, Hz, 0 = every attitude [config: logger.pose_rate_hz; default 50
    /// with the compact profile].
    #[arg(long, value_name = "HZ", help_heading = "Recording")]
    pub pose_rate: Option<f64>,
    /// Rate of /attitude/detail (the filter's internal state), Hz, 0 = every attitude [config:
    /// logger.detail_rate_hz; default 10 with the compact profile].
    #[arg(long, value_name = "HZ", help_heading = "Recording")]
    pub detail_rate: Option<f64>,
}

impl Args {
    /// Applies the overrides that were given.
    pub fn apply(&self, cfg: &mut Config) {
        if let Some(o) = &self.output {
            cfg.output = o.clone();
        }
        if let Some(d) = self.chunk_duration {
            cfg.chunk_duration_s = d;
        }
        if let Some(s) = self.chunk_size {
            cfg.chunk_size_bytes = s;
        }
        if let Some(l) = self.compression_level {
            // The level asked for on the command line is this run's, paced or not.
            cfg.compression_level = l;
            cfg.unpaced_compression_level = l;
        }
        if self.overwrite {
            cfg.overwrite = true;
        }
        if self.no_overwrite {
            cfg.overwrite = false;
        }
        if self.no_sync {
            cfg.sync_each_chunk = false;
        }
        if let Some(size) = self.split_size {
            cfg.split_size_bytes = Some(size);
        }
        if let Some(d) = self.split_duration {
            cfg.split_duration_s = Some(d.as_secs_f64());
        }
        if self.ros {
            cfg.profile = Profile::Ros;
        }
        if let Some(t) = &self.topics {
            cfg.topics = Some(t.clone());
        }
        if let Some(r) = self.pose_rate {
            cfg.pose_rate_hz = Some(r);
        }
        if let Some(r) = self.detail_rate {
            cfg.detail_rate_hz = Some(r);
        }
    }
}

/// What can stop the logger.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The configuration is invalid.
    #[error("logger configuration: {source}")]
    Config {
        /// Why.
        #[from]
        source: ConfigError,
    },
    /// IPC set-up or transfer failed.
    #[error("logger IPC ({what}): {source}")]
    Ipc {
        /// What was being done.
        what: &'static str,
        /// Why.
        #[source]
        source: IpcError,
    },
    /// Writing the recording failed.
    #[error("logger recording: {source}")]
    Write {
        /// Why.
        #[from]
        source: WriteError,
    },
}

/// Bad configuration, IPC, or the recording could not be written.
impl shared::exit::ExitStatus for Error {
    fn exit_code(&self) -> Option<u8> {
        Some(match self {
            Error::Config { .. } => shared::exit::USAGE,
            Error::Ipc { .. } => shared::exit::IPC,
            Error::Write { .. } => shared::exit::RECORDING,
        })
    }
}

fn ipc(what: &'static str) -> impl FnOnce(IpcError) -> Error {
    move |source| Error::Ipc { what, source }
}

/// Why the logger stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StopCause {
    /// SIGTERM or SIGINT (iceoryx2 0.10's WaitSet reports both as a termination request).
    #[default]
    TerminationRequest,
    /// SIGINT, should the WaitSet ever report it apart.
    Interrupt,
    /// The stop flag of [`run_until`].
    StopFlag,
}

/// Counts of one run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunReport {
    /// The recording (as configured; see `parts` when split).
    pub output: PathBuf,
    /// The files written, in order: just `output` unless the recording was split.
    pub parts: Vec<PathBuf>,
    /// `ImuSample`s received.
    pub imu_received: u64,
    /// `Attitude`s received.
    pub attitudes_received: u64,
    /// `Health` reports received from other processes.
    pub health_received: u64,
    /// `SessionInfo`s received (duplicates included).
    pub session_received: u64,
    /// Received messages written to the file (each becomes 1–4 MCAP messages).
    pub written: u64,
    /// MCAP messages in the file (own health reports included).
    pub mcap_messages: u64,
    /// MCAP messages per topic.
    pub messages_per_topic: BTreeMap<String, u64>,
    /// Chunks in the file.
    pub chunks: u64,
    /// Metadata records in the file.
    pub metadata_records: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// Jumps in the `seq` of samples.
    pub imu_gaps: u64,
    /// Samples lost in them.
    pub imu_lost: u64,
    /// Jumps in the `seq` of attitudes.
    pub attitude_gaps: u64,
    /// Attitudes lost in them.
    pub attitude_lost: u64,
    /// `seq`s not after their predecessor (restarted sources), samples and attitudes.
    pub out_of_order: u64,
    /// Health reports this logger published (the final one included).
    pub health_published: u64,
    /// Times the recording was paused by a failed write (a full disk).
    pub pauses: u64,
    /// Messages received but not written while paused.
    pub dropped: u64,
    /// Why it stopped.
    pub stop: StopCause,
}

/// Runs until SIGINT or SIGTERM, then drains, writes the final health report and finishes the
/// file.
pub fn run(common: &CommonConfig, cfg: &Config) -> Result<RunReport, Error> {
    let never = AtomicBool::new(false);
    run_until(common, cfg, &never)
}

struct Inboxes {
    imu: Inbox<ImuSample>,
    attitude: Inbox<Attitude>,
    health: Inbox<Health>,
    session: Inbox<SessionInfo>,
}

/// The recording stopped by a failed write (a full disk, a failing card): the logger goes on
/// receiving, counts what it cannot write, and tries a new file every [`RESUME_PERIOD`].
struct Paused {
    /// Log time of the failure, ns.
    since_ns: u64,
    /// Monotonic time of the next attempt, ns.
    next_try_ns: u64,
    /// Messages received since and not written.
    dropped: u64,
    /// Continuation files made so far, for the next one's name.
    resumes: u32,
    /// The recording could not even start: it resumes at its own name.
    never_started: bool,
}

/// How often a paused recording tries to start again.
pub const RESUME_PERIOD: Duration = Duration::from_secs(1);

struct Logger {
    /// The file being written; `None` while the recording is paused.
    rec: Option<Recorder>,
    paused: Option<Paused>,
    /// Continuation files made after failed writes.
    resumes: u32,
    common: CommonConfig,
    cfg: Config,
    host: String,
    /// Log time the current part was opened, ns.
    part_started_ns: u64,
    /// Totals of the parts already finished.
    finished: RecorderStats,
    /// Every distinct session record received, for the metadata of each new part.
    session_records: Vec<SessionInfo>,
    health_out: Outbox<Health>,
    imu_seq: SeqTracker,
    attitude_seq: SeqTracker,
    latency: LatencyWindow,
    report: RunReport,
    sessions_seen: BTreeSet<(u32, String)>,
    last_health_ns: u64,
    pid: u32,
    /// Parts of an older split recording may still lie beside the output.
    stale_parts_pending: bool,
}

impl Logger {
    fn drain_imu(&mut self, inbox: &Inbox<ImuSample>) -> Result<(), Error> {
        inbox
            .try_drain(|s| {
                self.report.imu_received += 1;
                self.imu_seq.observe(s.seq);
                let now = realtime_ns();
                self.record(|rec| rec.write_imu(s, now))?;
                // Checked per message: a drain as fast as possible can hold megabytes.
                self.split_if_due(now)
            })
            .map_err(ipc("receive samples"))?
            .map(drop)
    }

    fn drain_attitude(&mut self, inbox: &Inbox<Attitude>) -> Result<(), Error> {
        inbox
            .try_drain(|a| {
                self.report.attitudes_received += 1;
                self.attitude_seq.observe(a.seq);
                let now = realtime_ns();
                self.record(|rec| rec.write_attitude(a, now))?;
                self.latency
                    .record(monotonic_ns().saturating_sub(a.t_host_publish_ns));
                self.split_if_due(now)
            })
            .map_err(ipc("receive attitudes"))?
            .map(drop)
    }

    fn drain_health(&mut self, inbox: &Inbox<Health>) -> Result<(), Error> {
        let own = (ProcessRole::Logger as u32, self.pid);
        inbox
            .try_drain(|h| {
                // Our own reports come back through our subscriber: they are written directly.
                if (h.role, h.pid) == own {
                    return Ok(());
                }
                self.report.health_received += 1;
                self.record(|rec| rec.write_health(h, realtime_ns()))
            })
            .map_err(ipc("receive health"))?
            .map(drop)
    }

    fn drain_session(&mut self, inbox: &Inbox<SessionInfo>) -> Result<(), Error> {
        inbox
            .try_drain(|s| {
                self.report.session_received += 1;
                // History is re-delivered to every new subscriber; record each setup once.
                // Kept even while paused: every new file starts with them.
                if self.sessions_seen.insert((s.role, s.text().to_owned())) {
                    self.session_records.push(*s);
                    self.record(|rec| rec.write_session_info(s))?;
                }
                Ok::<(), Error>(())
            })
            .map_err(ipc("receive session info"))?
            .map(drop)
    }

    fn drain_all(&mut self, inboxes: &Inboxes) -> Result<(), Error> {
        self.drain_session(&inboxes.session)?;
        self.drain_imu(&inboxes.imu)?;
        self.drain_attitude(&inboxes.attitude)?;
        self.drain_health(&inboxes.health)
    }

    /// The health report now; `queue_depth` is the deepest input queue since the last one.
    fn health(&mut self, final_report: bool, queue_depth: u64) -> Health {
        let lat = self.latency.take_summary();
        let mut h = Health::new(ProcessRole::Logger);
        h.stamp();
        h.queue_depth = queue_depth;
        h.samples_in = self.report.imu_received
            + self.report.attitudes_received
            + self.report.health_received
            + self.report.session_received;
        h.samples_out = self.report.written;
        h.gaps = self.imu_seq.gaps();
        h.lost_samples = self.imu_seq.lost();
        h.overruns = self.attitude_seq.lost();
        // Received but not written (the recording paused by a full disk).
        h.rejected = self.report.dropped;
        h.latency_p50_ns = lat.p50_ns;
        h.latency_p99_ns = lat.p99_ns;
        h.latency_max_ns = lat.max_ns;
        h.final_report = u32::from(final_report);
        h
    }

    fn report_health(&mut self, final_report: bool, inboxes: &Inboxes) -> Result<(), Error> {
        let depth = inboxes
            .imu
            .take_deepest()
            .max(inboxes.attitude.take_deepest());
        let h = self.health(final_report, depth);
        self.record(|rec| rec.write_health(&h, realtime_ns()))?;
        self.last_health_ns = h.t_host_ns;
        match self.health_out.publish(h) {
            Ok(_) => self.report.health_published += 1,
            // Health is advisory: a failed publish must not stop the recording.
            Err(e) => warn!("cannot publish the logger's health: {e}"),
        }
        Ok(())
    }

    fn on_tick(&mut self, inboxes: &Inboxes) -> Result<(), Error> {
        // Notifications are coalesced; a tick also catches anything a wake-up did not cover.
        self.drain_all(inboxes)?;
        self.resume_if_due();
        let flushed = self.record(|rec| rec.flush_if_due(realtime_ns()).map(drop));
        flushed?;
        self.split_if_due(realtime_ns())?;
        self.remove_stale_parts_if_due()?;
        let period = HEALTH_PERIOD.as_nanos() as u64;
        if monotonic_ns().saturating_sub(self.last_health_ns) >= period {
            self.report_health(false, inboxes)?;
        }
        Ok(())
    }
}

/// Opens part `index` (or the one file) and writes the session metadata into it: the logger's
/// own and every session record received so far, so that each part says how it was made.
fn open_part(
    common: &CommonConfig,
    cfg: &Config,
    host: &str,
    index: u32,
    session_records: &[SessionInfo],
) -> Result<Recorder, Error> {
    let path = cfg.part_path(index);
    let mut rec = Recorder::create(&path, &cfg.recorder_options(host))?;
    let mut session = session_metadata(common, cfg, host);
    if cfg.splits() {
        session.insert("part".to_owned(), index.to_string());
    }
    rec.write_metadata("session", session)?;
    for info in session_records {
        rec.write_session_info(info)?;
    }
    Ok(rec)
}

impl Logger {
    /// Runs one write on the recording and counts it. A failed write pauses the recording
    /// instead of ending the logger (the pipeline must not lose its logger to a full disk);
    /// while paused, the message is counted as dropped.
    fn record(
        &mut self,
        write: impl FnOnce(&mut Recorder) -> Result<(), WriteError>,
    ) -> Result<(), Error> {
        let Some(rec) = self.rec.as_mut() else {
            if let Some(p) = self.paused.as_mut() {
                p.dropped += 1;
            }
            self.report.dropped += 1;
            return Ok(());
        };
        match write(rec) {
            Ok(()) => {
                self.report.written += 1;
                Ok(())
            }
            // Not the file's fault: a message that cannot be encoded is a bug to report.
            Err(e @ WriteError::Encode { .. }) => Err(e.into()),
            Err(e) => {
                self.pause(e);
                self.report.dropped += 1;
                Ok(())
            }
        }
    }

    fn pause(&mut self, cause: WriteError) {
        let resumes = self.paused.as_ref().map_or(self.resumes, |p| p.resumes);
        let kept = self.rec.take().and_then(Recorder::abandon);
        error!(
            kept = %kept.as_ref().map_or("nothing".to_owned(), |p| p.display().to_string()),
            "recording paused: {}; receiving goes on, what cannot be written is counted, and \
             a new file is tried once there is space for a chunk",
            error_chain(&cause)
        );
        self.report.pauses += 1;
        self.paused = Some(Paused {
            since_ns: realtime_ns(),
            next_try_ns: monotonic_ns() + RESUME_PERIOD.as_nanos() as u64,
            dropped: 0,
            resumes,
            never_started: false,
        });
    }

    /// While paused: tries a new file (the next part of a split recording, else
    /// `NAME.resumedN.mcap`), which works once there is space again.
    fn resume_if_due(&mut self) {
        let Some(p) = self.paused.as_mut() else {
            return;
        };
        if monotonic_ns() < p.next_try_ns {
            return;
        }
        p.next_try_ns = monotonic_ns() + RESUME_PERIOD.as_nanos() as u64;
        // A new file on a disk that is still full would fail at its first chunk again: wait
        // until a whole chunk fits.
        if free_bytes(&self.cfg.output).is_some_and(|free| free < self.cfg.chunk_size_bytes) {
            return;
        }
        let mut resumed_n = p.resumes;
        let (index, path) = if p.never_started {
            (0, self.cfg.part_path(0))
        } else if self.cfg.splits() {
            let index = u32::try_from(self.report.parts.len()).unwrap_or(u32::MAX);
            (index, self.cfg.part_path(index))
        } else {
            // The first number no file uses: an earlier session's resumed file stays.
            let (n, path) =
                split::free_continuation_path(&self.cfg.output, "resumed", p.resumes + 1);
            resumed_n = n;
            (0, path)
        };
        let never_started = p.never_started;
        let mut cfg = self.cfg.clone();
        cfg.output = path.clone();
        cfg.split_size_bytes = None;
        cfg.split_duration_s = None;
        match open_part(&self.common, &cfg, &self.host, index, &self.session_records) {
            Ok(rec) => {
                let lost_s = realtime_ns().saturating_sub(p.since_ns) as f64 * 1e-9;
                warn!(
                    path = %path.display(),
                    dropped = p.dropped,
                    "recording resumed after {lost_s:.1} s"
                );
                self.resumes = resumed_n;
                if !never_started {
                    self.report.parts.push(path);
                }
                self.part_started_ns = realtime_ns();
                self.rec = Some(rec);
                self.paused = None;
            }
            Err(e) => {
                debug!("recording still paused: {e}");
                // What the failed attempt created holds nothing: not left behind to pile up.
                let _ = std::fs::remove_file(&path);
            }
        }
    }

    fn remove_stale_parts_if_due(&mut self) -> Result<(), Error> {
        let holds_data = self.rec.as_ref().is_some_and(Recorder::holds_data);
        if self.stale_parts_pending && (holds_data || self.report.parts.len() > 1) {
            self.stale_parts_pending = false;
            remove_stale_parts(&self.cfg, &self.report.parts)?;
        }
        Ok(())
    }

    /// Finishes the current part and starts the next once the current one is big or old
    /// enough. Called between drains, so no message falls between two files.
    fn split_if_due(&mut self, now_ns: u64) -> Result<(), Error> {
        let Some(rec) = self.rec.as_ref() else {
            return Ok(());
        };
        let by_size = self
            .cfg
            .split_size_bytes
            .is_some_and(|limit| rec.stats().bytes_flushed >= limit);
        let by_time = self.cfg.split_duration_s.is_some_and(|limit| {
            now_ns.saturating_sub(self.part_started_ns) as f64 * 1e-9 >= limit
        });
        if !(by_size || by_time) {
            return Ok(());
        }
        let index = u32::try_from(self.report.parts.len()).unwrap_or(u32::MAX);
        let next = open_part(
            &self.common,
            &self.cfg,
            &self.host,
            index,
            &self.session_records,
        )?;
        self.part_started_ns = now_ns;
        self.report.parts.push(next.path().to_owned());
        let Some(mut done) = self.rec.replace(next) else {
            return Ok(());
        };
        done.finish()?;
        add_stats(&mut self.finished, done.stats());
        info!(path = %done.path().display(), "recording part finished");
        Ok(())
    }
}

fn add_stats(total: &mut RecorderStats, part: &RecorderStats) {
    for (topic, n) in &part.messages_per_topic {
        *total.messages_per_topic.entry(topic.clone()).or_default() += n;
    }
    total.messages += part.messages;
    total.chunks += part.chunks;
    total.metadata_records += part.metadata_records;
    total.bytes_flushed += part.bytes_flushed;
}

/// The error and its sources, as one line ("MCAP flush failed …: … No space left on device").
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let s_text = s.to_string();
        if !text.contains(&s_text) {
            text.push_str(": ");
            text.push_str(&s_text);
        }
        source = s.source();
    }
    text
}

/// Whether a failed write may succeed later, unchanged (a full disk or quota, a file-size
/// limit, a device error): the logger then waits instead of failing.
fn is_transient(e: &WriteError) -> bool {
    let mut source: Option<&dyn std::error::Error> = Some(e);
    while let Some(s) = source {
        if let Some(io) = s.downcast_ref::<std::io::Error>() {
            return matches!(
                io.raw_os_error(),
                Some(libc::ENOSPC | libc::EDQUOT | libc::EFBIG | libc::EIO)
            );
        }
        source = s.source();
    }
    false
}

/// Bytes free for this user on the file system of `path`'s directory.
fn free_bytes(path: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs writes into the struct we pass; the path is NUL-terminated.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}

/// Where a recording paused by a failed write goes on, the `n`-th time (not split):
/// `session.mcap` → `session.resumed1.mcap`, beside it.
pub fn resumed_path(output: &std::path::Path, n: u32) -> PathBuf {
    split::continuation_path(output, "resumed", n)
}

/// Removes the parts `NAME_NNN.mcap` that a previous, longer recording left beside `output`,
/// so that the parts on disk are this recording's only. Called once this recording holds data:
/// a recording that fails at its start must not cost the older one.
fn remove_stale_parts(cfg: &Config, ours: &[PathBuf]) -> Result<(), Error> {
    if !cfg.splits() || !cfg.overwrite {
        return Ok(());
    }
    for path in split::existing_parts(&cfg.output) {
        if ours.contains(&path) {
            continue;
        }
        warn!(path = %path.display(), "removing a part of an earlier recording");
        std::fs::remove_file(&path).map_err(|source| WriteError::Io {
            op: "remove",
            path: path.clone(),
            source,
        })?;
    }
    Ok(())
}

/// As [`run`], and also returns (after the same drain and finish) once `stop` is set; the flag
/// is checked at least every [`TICK`].
pub fn run_until(
    common: &CommonConfig,
    cfg: &Config,
    stop: &AtomicBool,
) -> Result<RunReport, Error> {
    cfg.validate()?;
    common.validate()?;
    let cfg = &cfg.for_flow(common.flow);
    // A file-size limit (ulimit -f) must fail a write (EFBIG, then a paused recording), not
    // kill the logger.
    // SAFETY: setting a signal's disposition to ignore has no preconditions.
    unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
    let host = hostname();
    let pipeline = Pipeline::open(ProcessRole::Logger, common).map_err(ipc("open the node"))?;
    // Session and health first: publishers wait for sample and attitude subscribers, then
    // deliver their session history to the subscribers that exist at that moment.
    let session = pipeline
        .subscriber::<SessionInfo>(Topic::Session)
        .map_err(ipc("subscribe to session info"))?;
    let health = pipeline
        .subscriber::<Health>(Topic::Health)
        .map_err(ipc("subscribe to health"))?;
    // Live, the logger drains samples and attitudes on its tick: a wake-up per message would
    // cost a syscall in every publisher and compete with the fuser for the CPU. As fast as
    // possible, publishers wait for the logger, so it must be woken to keep up.
    let woken = common.flow == shared::FlowMode::AsFastAsPossible;
    let inboxes = Inboxes {
        imu: if woken {
            pipeline.subscriber::<ImuSample>(Topic::Imu)
        } else {
            pipeline.polled_subscriber::<ImuSample>(Topic::Imu)
        }
        .map_err(ipc("subscribe to samples"))?,
        attitude: if woken {
            pipeline.subscriber::<Attitude>(Topic::Attitude)
        } else {
            pipeline.polled_subscriber::<Attitude>(Topic::Attitude)
        }
        .map_err(ipc("subscribe to attitudes"))?,
        health,
        session,
    };
    let health_out = pipeline
        .publisher::<Health>(Topic::Health)
        .map_err(ipc("publish health"))?;

    // A full disk at start (a logger restarted on it) waits for space like a full disk later.
    let (first, paused) = match open_part(common, cfg, &host, 0, &[]) {
        Ok(rec) => {
            info!(path = %rec.path().display(), prefix = %common.prefix, "logger recording");
            (Some(rec), None)
        }
        Err(Error::Write { source: e }) if is_transient(&e) => {
            let _ = std::fs::remove_file(cfg.part_path(0));
            error!(
                "cannot start the recording: {}; waiting for space",
                error_chain(&e)
            );
            let paused = Paused {
                since_ns: realtime_ns(),
                next_try_ns: monotonic_ns(),
                dropped: 0,
                resumes: 0,
                never_started: true,
            };
            (None, Some(paused))
        }
        Err(e) => return Err(e),
    };

    let mut logger = Logger {
        rec: first,
        paused,
        resumes: 0,
        common: common.clone(),
        cfg: cfg.clone(),
        host,
        part_started_ns: realtime_ns(),
        finished: RecorderStats::default(),
        session_records: Vec::new(),
        health_out,
        imu_seq: SeqTracker::default(),
        attitude_seq: SeqTracker::default(),
        latency: LatencyWindow::new(),
        report: RunReport {
            output: cfg.output.clone(),
            parts: vec![cfg.part_path(0)],
            ..RunReport::default()
        },
        sessions_seen: BTreeSet::new(),
        last_health_ns: monotonic_ns(),
        pid: std::process::id(),
        stale_parts_pending: cfg.splits() && cfg.overwrite,
    };

    let outcome = event_loop(&mut logger, &inboxes, stop);
    // Whatever ended the loop: drain once more, report, and close the file with its summary.
    let mut first_error = outcome.as_ref().err().map(|e| e.to_string());
    let stop_cause = outcome.as_ref().ok().copied().unwrap_or_default();
    let tail = logger
        .drain_all(&inboxes)
        .and_then(|()| logger.report_health(true, &inboxes));
    if let Err(e) = &tail {
        first_error.get_or_insert_with(|| e.to_string());
    }
    // A recording still in its temporary file replaces the older one at `finish` when it holds
    // anything (a replay at full speed can be over before its first chunk is flushed).
    if let Some(rec) = logger
        .rec
        .as_ref()
        .filter(|r| !r.is_in_place() && !r.has_data())
    {
        warn!(
            path = %rec.path().display(),
            "nothing was recorded: the existing file is left as it was"
        );
    }
    let finished = logger.rec.as_mut().map(Recorder::finish).transpose();
    if let Err(e) = logger.remove_stale_parts_if_due() {
        first_error.get_or_insert_with(|| e.to_string());
    }
    let mut stats = logger.finished.clone();
    if let Some(rec) = logger.rec.as_ref() {
        add_stats(&mut stats, rec.stats());
    }
    let mut report = logger.report;
    report.stop = stop_cause;
    report.mcap_messages = stats.messages;
    report.messages_per_topic = stats.messages_per_topic;
    report.chunks = stats.chunks;
    report.metadata_records = stats.metadata_records;
    report.bytes = stats.bytes_flushed;
    report.imu_gaps = logger.imu_seq.gaps();
    report.imu_lost = logger.imu_seq.lost();
    report.attitude_gaps = logger.attitude_seq.gaps();
    report.attitude_lost = logger.attitude_seq.lost();
    report.out_of_order = logger.imu_seq.out_of_order() + logger.attitude_seq.out_of_order();
    if let Some(e) = &first_error {
        error!(path = %cfg.output.display(), "logger stopped on an error: {e}");
    }
    outcome?;
    tail?;
    finished?;
    info!(
        path = %report.output.display(),
        samples = report.imu_received,
        attitudes = report.attitudes_received,
        health = report.health_received,
        mcap_messages = report.mcap_messages,
        chunks = report.chunks,
        bytes = report.bytes,
        imu_lost = report.imu_lost,
        attitude_lost = report.attitude_lost,
        "logger finished the recording"
    );
    Ok(report)
}

fn event_loop(
    logger: &mut Logger,
    inboxes: &Inboxes,
    stop: &AtomicBool,
) -> Result<StopCause, Error> {
    let ws = waitset().map_err(ipc("create the waitset"))?;
    let attach = |e: iceoryx2::waitset::WaitSetAttachmentError| Error::Ipc {
        what: "attach to the waitset",
        source: IpcError::waitset("attach", e),
    };
    let attach_inbox = |e| Error::Ipc {
        what: "attach to the waitset",
        source: e,
    };
    let g_imu = inboxes.imu.attach(&ws).map_err(attach_inbox)?;
    let g_att = inboxes.attitude.attach(&ws).map_err(attach_inbox)?;
    let g_health = inboxes.health.attach(&ws).map_err(attach_inbox)?;
    let g_session = inboxes.session.attach(&ws).map_err(attach_inbox)?;
    let g_tick = ws.attach_interval(TICK).map_err(attach)?;
    // Session history may already be waiting.
    logger.drain_all(inboxes)?;

    let mut failure: Option<Error> = None;
    let mut stopped_by_flag = false;
    let result = ipc::wait_and_process(&ws, |id| {
        let woke = |guard: &Option<_>| guard.as_ref().is_some_and(|g| id.has_event_from(g));
        let step = if woke(&g_imu) {
            logger.drain_imu(&inboxes.imu)
        } else if woke(&g_att) {
            logger.drain_attitude(&inboxes.attitude)
        } else if woke(&g_health) {
            logger.drain_health(&inboxes.health)
        } else if woke(&g_session) {
            logger.drain_session(&inboxes.session)
        } else if id.has_event_from(&g_tick) {
            logger.on_tick(inboxes)
        } else {
            Ok(())
        };
        if let Err(e) = step {
            failure = Some(e);
            return iceoryx2::prelude::CallbackProgression::Stop;
        }
        if stop.load(Ordering::Relaxed) {
            stopped_by_flag = true;
            return iceoryx2::prelude::CallbackProgression::Stop;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if let Some(e) = failure {
        return Err(e);
    }
    use iceoryx2::waitset::WaitSetRunResult;
    match result {
        Ok(WaitSetRunResult::TerminationRequest) => Ok(StopCause::TerminationRequest),
        Ok(WaitSetRunResult::Interrupt) => Ok(StopCause::Interrupt),
        Ok(_) if stopped_by_flag => Ok(StopCause::StopFlag),
        Ok(other) => {
            // StopRequest without our flag, or AllEventsHandled: not expected from
            // wait_and_process; treat as a stop request.
            debug!("waitset returned {other:?}");
            Ok(StopCause::StopFlag)
        }
        Err(e) => Err(Error::Ipc {
            what: "wait for messages",
            source: e,
        }),
    }
}

/// The `session` metadata record: logger version, start time, prefix, flow, output, host.
pub fn session_metadata(
    common: &CommonConfig,
    cfg: &Config,
    host: &str,
) -> BTreeMap<String, String> {
    let now = realtime_ns();
    let flow = match common.flow {
        shared::FlowMode::Live => "live",
        shared::FlowMode::AsFastAsPossible => "as-fast-as-possible",
    };
    [
        ("logger_version", env!("CARGO_PKG_VERSION").to_owned()),
        ("start_time_ns", now.to_string()),
        ("start_time_utc", utc_string(now)),
        ("prefix", common.prefix.clone()),
        ("flow", flow.to_owned()),
        ("output", cfg.output.display().to_string()),
        ("hostname", host.to_owned()),
        ("pid", std::process::id().to_string()),
        ("chunk_duration_s", cfg.chunk_duration_s.to_string()),
        ("chunk_size_bytes", cfg.chunk_size_bytes.to_string()),
        (
            "compression",
            format!("zstd level {}", cfg.compression_level),
        ),
        (
            "profile",
            if cfg.topics.is_some() {
                "topics".to_owned()
            } else {
                cfg.profile.name().to_owned()
            },
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .chain(cfg.plan().metadata())
    .collect()
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` for ns since the Unix epoch.
pub fn utc_string(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let millis = (ns % 1_000_000_000) / 1_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{millis:03}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// This machine's host name ("" when unknown).
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: `buf` is valid and writable for its length; gethostname writes at most that many
    // bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return String::new();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn defaults_are_valid_and_documented_values() {
        let c = Config::default();
        c.validate().unwrap();
        assert_eq!(c.output, PathBuf::from("session.mcap"));
        assert_eq!(c.chunk_size_bytes, 1_048_576);
        let o = c.recorder_options("h");
        assert_eq!(o.chunk_duration_ns, 1_000_000_000);
    }

    #[test]
    fn unknown_keys_are_rejected_by_name() {
        let err = toml::from_str::<Config>("outptu = \"x\"").unwrap_err();
        assert!(err.to_string().contains("outptu"), "{err}");
    }

    #[test]
    fn out_of_range_values_are_rejected_naming_the_key() {
        for (cfg, key) in [
            (
                Config {
                    chunk_duration_s: 0.0,
                    ..Config::default()
                },
                "chunk_duration_s",
            ),
            (
                Config {
                    chunk_duration_s: f64::NAN,
                    ..Config::default()
                },
                "chunk_duration_s",
            ),
            (
                Config {
                    chunk_size_bytes: 10,
                    ..Config::default()
                },
                "chunk_size_bytes",
            ),
            (
                Config {
                    compression_level: -1,
                    ..Config::default()
                },
                "compression_level",
            ),
        ] {
            let err = cfg.validate().unwrap_err();
            assert!(err.to_string().contains(key), "{err}");
        }
    }

    #[test]
    fn command_line_overrides_only_what_was_given() {
        let cli = Cli::parse_from([
            "x",
            "-o",
            "a.mcap",
            "--chunk-duration",
            "0.5",
            "--no-overwrite",
        ]);
        let mut c = Config::default();
        cli.args.apply(&mut c);
        assert_eq!(c.output, PathBuf::from("a.mcap"));
        assert_eq!(c.chunk_duration_s, 0.5);
        assert!(!c.overwrite);
        assert_eq!(c.chunk_size_bytes, Config::default().chunk_size_bytes);
    }

    #[test]
    fn utc_strings_match_known_instants() {
        assert_eq!(utc_string(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            utc_string(1_700_000_000_123_000_000),
            "2023-11-14T22:13:20.123Z"
        );
        assert_eq!(
            utc_string(951_782_400_000_000_000),
            "2000-02-29T00:00:00.000Z"
        );
    }
}
