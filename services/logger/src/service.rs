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
use recording::writer::{Recorder, RecorderStats, WriteError};
use shared::config::ConfigError;
use shared::ipc::{self, waitset, Inbox, IpcError, Outbox, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::seq::SeqTracker;
use shared::time::{monotonic_ns, realtime_ns};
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

pub use crate::config::{
    Args, Config, DEFAULT_COMPRESSION_LEVEL, DEFAULT_UNPACED_COMPRESSION_LEVEL,
};
pub use crate::metadata::{session_metadata, utc_string};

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
    survive_file_size_limit();
    let host = shared::host::hostname();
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

/// A file-size limit (ulimit -f) must fail a write (EFBIG, then a paused recording), not kill
/// the logger: SIGXFSZ is caught (its flag never read: the failed write says it all) instead of
/// its default, which ends the process. Once per process, however many loggers it runs.
fn survive_file_size_limit() {
    static CAUGHT: std::sync::Once = std::sync::Once::new();
    CAUGHT.call_once(|| {
        let reached = std::sync::Arc::new(AtomicBool::new(false));
        if let Err(e) = signal_hook::flag::register(signal_hook::consts::SIGXFSZ, reached) {
            warn!("cannot catch SIGXFSZ: a file-size limit will end the logger: {e}");
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    // The only test of this binary that writes a file: the limit it sets for the process
    // meanwhile reaches no other test's writes.
    #[test]
    fn a_file_size_limit_fails_the_write_instead_of_ending_the_logger() {
        survive_file_size_limit();
        let dir = tempfile::tempdir().unwrap();
        let limit: libc::rlim_t = 64 * 1024;
        let mut old = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit and setrlimit of this process, with valid pointers.
        assert_eq!(unsafe { libc::getrlimit(libc::RLIMIT_FSIZE, &mut old) }, 0);
        let lower = libc::rlimit {
            rlim_cur: limit,
            rlim_max: old.rlim_max,
        };
        assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_FSIZE, &lower) }, 0);
        let written = std::fs::write(dir.path().join("big"), vec![0u8; 2 * limit as usize]);
        assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_FSIZE, &old) }, 0);
        let err = written.unwrap_err();
        assert_eq!(err.raw_os_error(), Some(libc::EFBIG), "{err}");
    }
}
