//! The MCAP recorder: every pipeline message onto its ros2msg/CDR channels, zstd chunks closed
//! by size or age and pushed to the OS at once, so a killed logger loses at most the open chunk.
//!
//! ```
//! use recording::writer::{Recorder, RecorderOptions};
//! use shared::{Attitude, ImuSample};
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("r.mcap");
//! let mut rec = Recorder::create(&path, &RecorderOptions::default())?;
//! rec.write_metadata("session", [("prefix".to_owned(), "demo".to_owned())].into())?;
//! rec.write_imu(&ImuSample::default(), 1_700_000_000_000_000_000)?;
//! rec.write_attitude(&Attitude::default(), 1_700_000_000_000_100_000)?;
//! let stats = rec.finish()?;
//! assert_eq!(stats.messages_per_topic["/imu/sample"], 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! MCAP times: `log_time` = when the logger received the message (host `CLOCK_REALTIME` ns,
//! given by the caller); `publish_time` = the device time of the sample (`t_device_ns`; for
//! health reports their `t_host_ns`); `sequence` = `seq` truncated to 32 bits (health: 0).

use crate::cdr::{self, CdrError};
use crate::schemas::{Schema, MESSAGE_ENCODING, SCHEMA_ENCODING};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, McapError, WriteOptions};
use shared::{Attitude, AttitudeStatus, Health, ImuSample, ProcessRole, SessionInfo};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// A channel the recorder writes: topic and schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Channel {
    /// `/imu/data`, `sensor_msgs/msg/Imu`.
    ImuData,
    /// `/imu/sample`, `attitude_msgs/msg/ImuSample` (full fidelity).
    ImuSample,
    /// `/imu/reference`, `geometry_msgs/msg/QuaternionStamped` (samples with a reference only).
    ImuReference,
    /// `/imu/mag`, `sensor_msgs/msg/MagneticField` (samples with MAG only; a.u.).
    ImuMag,
    /// `/attitude`, `geometry_msgs/msg/QuaternionStamped`.
    Attitude,
    /// `/attitude/pose`, `geometry_msgs/msg/PoseStamped`.
    AttitudePose,
    /// `/attitude/detail`, `attitude_msgs/msg/AttitudeDetail` (full fidelity).
    AttitudeDetail,
    /// `/diagnostics`, `diagnostic_msgs/msg/DiagnosticArray`.
    Diagnostics,
    /// `/attitude/estimate`, `attitude_msgs/msg/AttitudeEstimate` (every attitude's published
    /// estimate, bit exact, without the filter's internal state). Last, so that the ids of the
    /// channels before it stay what they were before it existed.
    AttitudeEstimate,
}

impl Channel {
    /// Every channel, in the order they are registered.
    pub const ALL: [Channel; 9] = [
        Channel::ImuData,
        Channel::ImuSample,
        Channel::ImuReference,
        Channel::ImuMag,
        Channel::Attitude,
        Channel::AttitudePose,
        Channel::AttitudeDetail,
        Channel::Diagnostics,
        Channel::AttitudeEstimate,
    ];

    /// The MCAP topic.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::ImuData => "/imu/data",
            Channel::ImuSample => "/imu/sample",
            Channel::ImuReference => "/imu/reference",
            Channel::ImuMag => "/imu/mag",
            Channel::Attitude => "/attitude",
            Channel::AttitudePose => "/attitude/pose",
            Channel::AttitudeDetail => "/attitude/detail",
            Channel::Diagnostics => "/diagnostics",
            Channel::AttitudeEstimate => "/attitude/estimate",
        }
    }

    /// The schema of its messages.
    pub fn schema(self) -> Schema {
        match self {
            Channel::ImuData => Schema::Imu,
            Channel::ImuSample => Schema::ImuSample,
            Channel::ImuReference | Channel::Attitude => Schema::QuaternionStamped,
            Channel::ImuMag => Schema::MagneticField,
            Channel::AttitudePose => Schema::PoseStamped,
            Channel::AttitudeDetail => Schema::AttitudeDetail,
            Channel::Diagnostics => Schema::DiagnosticArray,
            Channel::AttitudeEstimate => Schema::AttitudeEstimate,
        }
    }

    /// The MCAP channel id both writers give it in a recording of every channel
    /// ([`ChannelPlan::everything`]): its place in [`Channel::ALL`], from 1. (A plan of fewer
    /// channels numbers its channels from 1 in the same order.)
    pub fn id(self) -> u16 {
        self as u16 + 1
    }

    /// The channel for `topic`, if it is one of ours.
    pub fn from_topic(topic: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == topic)
    }

    pub(crate) fn metadata(self) -> BTreeMap<String, String> {
        let (frame, unit) = match self {
            Channel::ImuData => ("imu_link", "rad/s, m/s^2"),
            Channel::ImuSample => ("imu_link", "SI (see field names); mag in a.u."),
            Channel::ImuReference | Channel::Attitude | Channel::AttitudePose => {
                ("world (ENU); body = imu_link", "quaternion body->world")
            }
            Channel::ImuMag => ("imu_link", "a.u. (MTi-normalised), not tesla"),
            Channel::AttitudeDetail | Channel::AttitudeEstimate => {
                ("world (ENU); body = imu_link", "SI (see field names)")
            }
            Channel::Diagnostics => ("", "counters; ns"),
        };
        [
            ("frame".to_owned(), frame.to_owned()),
            ("unit".to_owned(), unit.to_owned()),
        ]
        .into()
    }
}

/// A named choice of channels (`[logger] profile`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// What `verify`, `replay`, `export` and Foxglove need, once: `/imu/sample` and
    /// `/attitude/estimate` (every field, bit exact, at full rate: Foxglove plots any of them),
    /// the filter's internal state in `/attitude/detail` at 10 Hz (and at every initialisation,
    /// reset and new session), `/attitude/pose` at 50 Hz for Foxglove's 3D panel, and
    /// `/diagnostics`. The default.
    #[default]
    Compact,
    /// Every channel at full rate, the standard ROS messages too (`/imu/data` as
    /// `sensor_msgs/msg/Imu`, `/attitude`, `/attitude/pose`, `/imu/reference`, `/imu/mag`): for
    /// tools that want standard messages at full rate. About three times the size.
    Ros,
}

impl Profile {
    /// The profile's name as the configuration spells it.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Compact => "compact",
            Profile::Ros => "ros",
        }
    }

    /// The profile called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "compact" => Some(Profile::Compact),
            "ros" => Some(Profile::Ros),
            _ => None,
        }
    }

    /// Its channel plan.
    pub fn plan(self) -> ChannelPlan {
        match self {
            Profile::Compact => ChannelPlan {
                channels: vec![
                    Channel::ImuSample,
                    Channel::AttitudePose,
                    Channel::AttitudeDetail,
                    Channel::Diagnostics,
                    Channel::AttitudeEstimate,
                ],
                pose_interval_ns: COMPACT_POSE_INTERVAL_NS,
                detail_interval_ns: COMPACT_DETAIL_INTERVAL_NS,
            },
            Profile::Ros => ChannelPlan::everything(),
        }
    }
}

/// The pose rate of the compact profile: 50 Hz, plenty for a 3D view.
pub const COMPACT_POSE_INTERVAL_NS: u64 = 20_000_000;

/// The rate of `/attitude/detail` in the compact profile: 10 Hz. The internal state (bias,
/// covariance) changes slowly, every estimate is in `/attitude/estimate` (Foxglove plots its
/// roll, pitch and yaw at full rate), and the state between two details is recomputed bit for
/// bit from `/imu/sample` (`verify`, `export`).
pub const COMPACT_DETAIL_INTERVAL_NS: u64 = 100_000_000;

/// Which channels a recording carries, and how often the pose and the detail.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelPlan {
    /// The channels written, in [`Channel::ALL`] order.
    pub channels: Vec<Channel>,
    /// Least device time between two `/attitude/pose` messages, ns; 0: every attitude.
    pub pose_interval_ns: u64,
    /// Least device time between two `/attitude/detail` messages, ns; 0: every attitude. An
    /// attitude that initialises, resets or starts a session has its detail written anyway.
    pub detail_interval_ns: u64,
}

impl Default for ChannelPlan {
    fn default() -> Self {
        Profile::default().plan()
    }
}

impl ChannelPlan {
    /// Every channel at full rate (the recordings written before profiles existed).
    pub fn everything() -> Self {
        Self {
            channels: Channel::ALL.to_vec(),
            pose_interval_ns: 0,
            detail_interval_ns: 0,
        }
    }

    /// The channels of `topics` (each a topic of [`Channel::ALL`]), at full rate; the name
    /// of the first unknown topic otherwise.
    pub fn of_topics<S: AsRef<str>>(topics: &[S]) -> Result<Self, String> {
        let mut channels = Vec::new();
        for t in topics {
            let c = Channel::from_topic(t.as_ref()).ok_or_else(|| t.as_ref().to_owned())?;
            if !channels.contains(&c) {
                channels.push(c);
            }
        }
        channels.sort();
        Ok(Self {
            channels,
            pose_interval_ns: 0,
            detail_interval_ns: 0,
        })
    }

    /// Whether `channel` is written.
    pub fn has(&self, channel: Channel) -> bool {
        self.channels.contains(&channel)
    }

    /// The topics, comma-separated (for the session metadata).
    pub fn topics(&self) -> String {
        self.channels
            .iter()
            .map(|c| c.topic())
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The session metadata entries saying what this plan records.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("topics".to_owned(), self.topics());
        let rate = |interval_ns: u64| {
            if interval_ns == 0 {
                "every attitude".to_owned()
            } else {
                format!("{}", 1e9 / interval_ns as f64)
            }
        };
        if self.has(Channel::AttitudePose) {
            m.insert("pose_rate_hz".to_owned(), rate(self.pose_interval_ns));
        }
        if self.has(Channel::AttitudeDetail) {
            m.insert("detail_rate_hz".to_owned(), rate(self.detail_interval_ns));
        }
        m
    }
}

/// A [`ChannelPlan`] in use: which channels, and when the last pose and detail were written.
#[derive(Debug, Clone, Default)]
pub(crate) struct PlanState {
    mask: u16,
    pose: RateLimit,
    detail: RateLimit,
    /// The standard ROS messages' stamps (module docs): how the host's realtime clock stands
    /// to its monotonic one, when known (the live recorder; offline writers stamp device time).
    pub(crate) realtime_minus_monotonic_ns: Option<i64>,
    /// The measurement times of the latest samples by `seq` (a ring), so that an attitude,
    /// which follows its sample, is stamped with that sample's measurement time.
    measured: Vec<(u64, u64)>,
}

/// How many samples back an attitude finds its sample's measurement time.
const MEASURED_RING: usize = 1024;

/// At most one message per interval of device time.
#[derive(Debug, Clone, Default)]
struct RateLimit {
    interval_ns: u64,
    last_ns: Option<u64>,
}

impl RateLimit {
    fn new(interval_ns: u64) -> Self {
        Self {
            interval_ns,
            last_ns: None,
        }
    }

    /// Whether a message at device time `t_ns` is due (noted if so, or if `forced`).
    fn due(&mut self, t_ns: u64, forced: bool) -> bool {
        let due = forced
            || match self.last_ns {
                None => true,
                // Device time going back (a new session) restarts the rate limit.
                Some(last) => t_ns < last || t_ns - last >= self.interval_ns,
            };
        if due {
            self.last_ns = Some(t_ns);
        }
        due
    }
}

impl PlanState {
    pub(crate) fn new(plan: &ChannelPlan) -> Self {
        Self {
            mask: plan.channels.iter().fold(0, |m, c| m | 1 << (*c as u16)),
            pose: RateLimit::new(plan.pose_interval_ns),
            detail: RateLimit::new(plan.detail_interval_ns),
            realtime_minus_monotonic_ns: None,
            measured: Vec::new(),
        }
    }

    /// The stamp of a standard ROS message of sample `s`: its measurement time on the host's
    /// realtime clock where both are known, else its device time. Notes it for its attitude.
    pub(crate) fn sample_stamp_ns(&mut self, s: &ImuSample) -> u64 {
        let stamp = self
            .realtime_minus_monotonic_ns
            .and_then(|offset| cdr::measured_realtime_ns(s, offset));
        if let Some(stamp) = stamp {
            if self.measured.is_empty() {
                self.measured = vec![(u64::MAX, 0); MEASURED_RING];
            }
            if let Some(slot) = self.measured.get_mut(s.seq as usize % MEASURED_RING) {
                *slot = (s.seq, stamp);
            }
        }
        stamp.unwrap_or(s.t_device_ns)
    }

    /// The stamp of a standard ROS message of attitude `a`: its sample's (see
    /// [`PlanState::sample_stamp_ns`]) when that sample was seen lately, else device time.
    pub(crate) fn attitude_stamp_ns(&self, a: &Attitude) -> u64 {
        match self.measured.get(a.seq as usize % MEASURED_RING) {
            Some(&(seq, stamp)) if seq == a.seq => stamp,
            _ => a.t_device_ns,
        }
    }

    #[inline]
    pub(crate) fn has(&self, channel: Channel) -> bool {
        self.mask & (1 << (channel as u16)) != 0
    }

    /// Whether the pose of the attitude at device time `t_ns` is written (and, if so, notes it).
    pub(crate) fn pose_due(&mut self, t_ns: u64) -> bool {
        self.has(Channel::AttitudePose) && self.pose.due(t_ns, false)
    }

    /// Whether the detail of `a` is written (and, if so, notes it): at its rate, and always
    /// where the filter starts over (its state then is worth having exactly). An attitude read
    /// back without its detail (NaN state) never has one written.
    pub(crate) fn detail_due(&mut self, a: &Attitude) -> bool {
        self.detail_due_at(a.t_device_ns, a.status, crate::estimate::has_detail(a))
    }

    /// [`PlanState::detail_due`] of an attitude at device time `t_ns` with `status`, that
    /// `has_detail` or not.
    pub(crate) fn detail_due_at(
        &mut self,
        t_ns: u64,
        status: AttitudeStatus,
        has_detail: bool,
    ) -> bool {
        const STARTS_OVER: AttitudeStatus = AttitudeStatus::INITIALISED
            .union(AttitudeStatus::RESET)
            .union(AttitudeStatus::NEW_SESSION);
        self.has(Channel::AttitudeDetail)
            && has_detail
            && self.detail.due(t_ns, status.intersects(STARTS_OVER))
    }
}

/// How the recorder writes.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderOptions {
    /// Which channels, and the pose rate. Default: [`Profile::Compact`].
    pub plan: ChannelPlan,
    /// Close the open chunk once it spans this much log time, ns. Default 1 s.
    pub chunk_duration_ns: u64,
    /// Close the open chunk once its messages hold this many uncompressed bytes. Default 1 MiB.
    pub chunk_size_bytes: u64,
    /// zstd level, 0 = zstd's default (3), up to 22. Default 0.
    pub compression_level: u32,
    /// Replace an existing file; when false an existing file is an error. Default true.
    pub overwrite: bool,
    /// `fsync` the file after each chunk and at [`Recorder::finish`], so a power loss (not
    /// only a crash) loses at most the open chunk. Default true.
    pub sync_each_chunk: bool,
    /// `hardware_id` of `/diagnostics` statuses: the host name. Default "".
    pub hardware_id: String,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            chunk_duration_ns: 1_000_000_000,
            chunk_size_bytes: 1 << 20,
            compression_level: 0,
            overwrite: true,
            sync_each_chunk: true,
            hardware_id: String::new(),
            plan: ChannelPlan::default(),
        }
    }
}

/// What can go wrong writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file exists and overwriting is off.
    #[error("{path} exists and overwrite is off")]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// A file operation failed.
    #[error("cannot {op} {path}: {source}")]
    Io {
        /// What was attempted.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("MCAP {op} failed on {path}: {source}")]
    Mcap {
        /// What was attempted.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: McapError,
    },
    /// A message could not be encoded.
    #[error("cannot encode a message for {topic} in {path}: {source}")]
    Encode {
        /// The topic.
        topic: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: CdrError,
    },
    /// A chunk could not be compressed (offline writer).
    #[error("cannot compress a chunk of {path}: {source}")]
    Compress {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: crate::offline_writer::CompressError,
    },
    /// A string or map is too long for the u32 length MCAP gives it (offline writer).
    #[error("{what} is too long for MCAP in {path}")]
    TooLong {
        /// What it was.
        what: &'static str,
        /// The file.
        path: PathBuf,
    },
    /// The recording was already finished.
    #[error("{path} is already finished: nothing more can be written")]
    Finished {
        /// The file.
        path: PathBuf,
    },
}

impl shared::exit::ExitStatus for WriteError {
    fn exit_code(&self) -> Option<u8> {
        Some(shared::exit::RECORDING)
    }
}

/// What was written so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// MCAP messages per topic.
    pub messages_per_topic: BTreeMap<String, u64>,
    /// MCAP messages in all.
    pub messages: u64,
    /// Chunks closed (the first holds only the schema and channel records).
    pub chunks: u64,
    /// Metadata records.
    pub metadata_records: u64,
    /// File size after the last chunk or the summary was pushed to the OS, bytes.
    pub bytes_flushed: u64,
    /// Whether the summary has been written.
    pub finished: bool,
}

/// Bytes a message record adds to a chunk besides its payload: opcode, length, header.
const MESSAGE_RECORD_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// Writes one MCAP recording.
pub struct Recorder {
    path: PathBuf,
    options: RecorderOptions,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// A second handle on the file, for `fsync` and its size.
    file: File,
    channels: BTreeMap<Channel, u16>,
    /// Log time of the first message in the open chunk, and the open chunk's message bytes.
    chunk_start_ns: Option<u64>,
    chunk_bytes: u64,
    last_health: BTreeMap<(u32, u32), Health>,
    stats: RecorderStats,
    /// While an existing file at `path` is still kept: the name being written instead, until
    /// the first sample or attitude is safely in the file.
    pending: Option<PathBuf>,
    /// Samples and attitudes written (what makes the recording worth more than the old file).
    data_messages: u64,
    /// A sample or an attitude has been pushed to the OS in a closed chunk.
    holds_data: bool,
    /// The descriptor the MCAP writer writes through (see [`abandon`](Recorder::abandon)).
    writer_fd: std::os::fd::RawFd,
    /// File length after the last flush that succeeded: the end of the last complete chunk.
    good_len: u64,
    plan: PlanState,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// What both writers (the live [`Recorder`] and the offline writer) do with one encoded
/// message. The mapping of samples and attitudes onto channels is written once, in the
/// provided methods, so that the two files hold the same messages.
pub(crate) trait MessageSink {
    /// Appends one message to the open chunk.
    fn put(
        &mut self,
        channel: Channel,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError>;
    /// Closes the chunk when it is full or old enough, judged at log time `now_ns`.
    fn close_chunk_if_due(&mut self, now_ns: u64) -> Result<bool, WriteError>;
    /// The error for a message of `topic` that does not encode.
    fn encode_error(&self, topic: &'static str, source: CdrError) -> WriteError;
    /// The channel plan in use.
    fn plan_state(&mut self) -> &mut PlanState;

    /// One sample on the channels of the plan among `/imu/data`, `/imu/sample` and, as its
    /// flags say, `/imu/reference` and `/imu/mag` (only those are encoded).
    fn put_imu(&mut self, s: &ImuSample, log_time_ns: u64) -> Result<(), WriteError> {
        let seq = s.seq as u32;
        let t = s.t_device_ns;
        let stamp = self.plan_state().sample_stamp_ns(s);
        let plan = self.plan_state();
        let plan = PlanState {
            mask: plan.mask,
            ..PlanState::default()
        };
        let enc = |r: Result<Vec<u8>, CdrError>, sink: &Self, topic| {
            r.map_err(|e| sink.encode_error(topic, e))
        };
        if plan.has(Channel::ImuData) {
            let m = enc(cdr::encode_imu_data_at(s, stamp), self, "/imu/data")?;
            self.put(Channel::ImuData, seq, log_time_ns, t, &m)?;
        }
        if plan.has(Channel::ImuSample) {
            let m = enc(cdr::encode_imu_sample(s), self, "/imu/sample")?;
            self.put(Channel::ImuSample, seq, log_time_ns, t, &m)?;
        }
        if plan.has(Channel::ImuReference) {
            let r = cdr::encode_imu_reference_at(s, stamp)
                .map_err(|e| self.encode_error("/imu/reference", e))?;
            if let Some(r) = &r {
                self.put(Channel::ImuReference, seq, log_time_ns, t, r)?;
            }
        }
        if plan.has(Channel::ImuMag) {
            let m =
                cdr::encode_imu_mag_at(s, stamp).map_err(|e| self.encode_error("/imu/mag", e))?;
            if let Some(m) = &m {
                self.put(Channel::ImuMag, seq, log_time_ns, t, m)?;
            }
        }
        self.close_chunk_if_due(log_time_ns)?;
        Ok(())
    }

    /// One attitude on the channels of the plan among `/attitude`, `/attitude/pose` (at its
    /// rate), `/attitude/estimate` and `/attitude/detail` (at its rate).
    fn put_attitude(&mut self, a: &Attitude, log_time_ns: u64) -> Result<(), WriteError> {
        let seq = a.seq as u32;
        let t = a.t_device_ns;
        let (quaternion, estimate) = {
            let plan = self.plan_state();
            (
                plan.has(Channel::Attitude),
                plan.has(Channel::AttitudeEstimate),
            )
        };
        let pose = self.plan_state().pose_due(t);
        let detail = self.plan_state().detail_due(a);
        let stamp = self.plan_state().attitude_stamp_ns(a);
        let enc = |r: Result<Vec<u8>, CdrError>, sink: &Self, topic| {
            r.map_err(|e| sink.encode_error(topic, e))
        };
        if quaternion {
            let m = enc(
                cdr::encode_attitude_quaternion_at(a, stamp),
                self,
                "/attitude",
            )?;
            self.put(Channel::Attitude, seq, log_time_ns, t, &m)?;
        }
        if pose {
            let m = enc(
                cdr::encode_attitude_pose_at(a, stamp),
                self,
                "/attitude/pose",
            )?;
            self.put(Channel::AttitudePose, seq, log_time_ns, t, &m)?;
        }
        if estimate {
            let m = enc(cdr::encode_attitude_estimate(a), self, "/attitude/estimate")?;
            self.put(Channel::AttitudeEstimate, seq, log_time_ns, t, &m)?;
        }
        if detail {
            let m = enc(cdr::encode_attitude_detail(a), self, "/attitude/detail")?;
            self.put(Channel::AttitudeDetail, seq, log_time_ns, t, &m)?;
        }
        self.close_chunk_if_due(log_time_ns)?;
        Ok(())
    }
}

/// One message of a session written offline, in the order it goes into the file.
#[derive(Debug, Clone, Copy)]
pub(crate) enum SessionMessage<'a> {
    /// A sample.
    Imu(&'a ImuSample),
    /// An attitude.
    Attitude(&'a Attitude),
}

/// Hands `f` the samples and attitudes of a session in file order: each sample followed by
/// the attitudes of its `seq`, then any attitudes left over.
pub(crate) fn in_file_order<E>(
    samples: &[ImuSample],
    attitudes: &[Attitude],
    mut f: impl FnMut(SessionMessage<'_>) -> Result<(), E>,
) -> Result<(), E> {
    let mut next = attitudes.iter().peekable();
    for s in samples {
        f(SessionMessage::Imu(s))?;
        while let Some(a) = next.next_if(|a| a.seq == s.seq) {
            f(SessionMessage::Attitude(a))?;
        }
    }
    next.try_for_each(|a| f(SessionMessage::Attitude(a)))
}

/// Writes one [`SessionMessage`], logged at its device time (files written offline).
pub(crate) fn put_session_message(
    sink: &mut impl MessageSink,
    message: SessionMessage<'_>,
) -> Result<(), WriteError> {
    match message {
        SessionMessage::Imu(s) => sink.put_imu(s, s.t_device_ns),
        SessionMessage::Attitude(a) => sink.put_attitude(a, a.t_device_ns),
    }
}

/// Creates the file a recording goes to: truncates an existing one with `overwrite`, else
/// refuses it with [`WriteError::Exists`], so that a kept recording is never lost.
pub(crate) fn create_output(path: &Path, overwrite: bool) -> Result<File, WriteError> {
    let mut open = OpenOptions::new();
    open.write(true).read(true);
    if overwrite {
        open.create(true).truncate(true);
    } else {
        open.create_new(true);
    }
    open.open(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::AlreadyExists {
            WriteError::Exists {
                path: path.to_owned(),
            }
        } else {
            WriteError::Io {
                op: "create",
                path: path.to_owned(),
                source,
            }
        }
    })
}

/// The name a recording is written under while an older file at `path` is kept: hidden, beside
/// it (so that the final rename stays on one file system), and this process's own.
pub fn pending_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.new-{}", std::process::id()))
}

impl Recorder {
    /// Creates `path` (with `overwrite`, over an existing file), writes the MCAP header,
    /// registers every schema and channel and pushes that to the OS.
    ///
    /// An existing file is not replaced at once: the recording goes to [`pending_path`] and is
    /// renamed over it once it holds a sample or an attitude (a logger that fails or is killed
    /// before that leaves the old file as it was, and [`finish`](Self::finish) with nothing
    /// recorded removes the new one).
    pub fn create(path: &Path, options: &RecorderOptions) -> Result<Self, WriteError> {
        let (file, pending) = if options.overwrite && path.exists() {
            let temp = pending_path(path);
            (create_output(&temp, false)?, Some(temp))
        } else {
            (create_output(path, options.overwrite)?, None)
        };
        let io = |op: &'static str| {
            let path = path.to_owned();
            move |source| WriteError::Io { op, path, source }
        };
        let file_for_sync = file.try_clone().map_err(io("duplicate the handle of"))?;
        let writer_fd = std::os::fd::AsRawFd::as_raw_fd(&file);
        let mcap_err = |op: &'static str| {
            let path = path.to_owned();
            move |source| WriteError::Mcap { op, path, source }
        };
        // compression_threads(0): zstd's NbWorkers = 0, i.e. single-threaded compression in the
        // calling thread and no worker threads at all (the crate's default is one per physical
        // CPU). chunk_size(None): chunks are closed here, by size or age, so that every close is
        // followed by a flush to the OS.
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(options.compression_level)
            .compression_threads(0)
            .chunk_size(None)
            .use_chunks(true)
            .emit_message_indexes(true)
            .emit_chunk_indexes(true)
            .emit_statistics(true)
            .emit_summary_offsets(true)
            .profile("ros2")
            .create(BufWriter::with_capacity(256 * 1024, file))
            .map_err(mcap_err("create"))?;
        let mut channels = BTreeMap::new();
        for channel in options.plan.channels.iter().copied() {
            let schema = channel.schema();
            let schema_id = writer
                .add_schema(schema.name(), SCHEMA_ENCODING, schema.text().as_bytes())
                .map_err(mcap_err("add schema"))?;
            let id = writer
                .add_channel(
                    schema_id,
                    channel.topic(),
                    MESSAGE_ENCODING,
                    &channel.metadata(),
                )
                .map_err(mcap_err("add channel"))?;
            channels.insert(channel, id);
        }
        writer.flush().map_err(mcap_err("flush"))?;
        let mut rec = Self {
            path: path.to_owned(),
            options: options.clone(),
            writer: Some(writer),
            file: file_for_sync,
            channels,
            chunk_start_ns: None,
            chunk_bytes: 0,
            last_health: BTreeMap::new(),
            plan: PlanState {
                realtime_minus_monotonic_ns: Some(shared::time::realtime_minus_monotonic_ns()),
                ..PlanState::new(&options.plan)
            },
            // Schemas and channels went into a first chunk of their own.
            stats: RecorderStats {
                chunks: 1,
                ..RecorderStats::default()
            },
            pending,
            data_messages: 0,
            holds_data: false,
            writer_fd,
            good_len: 0,
        };
        rec.after_flush()?;
        Ok(rec)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the file at [`path`](Self::path) is this recording (false while an older file
    /// there is still kept, see [`create`](Self::create)).
    pub fn is_in_place(&self) -> bool {
        self.pending.is_none()
    }

    /// Whether a sample or an attitude is safely in the file (in a closed chunk, pushed to the
    /// OS): from then on the recording is worth more than whatever it replaces.
    pub fn holds_data(&self) -> bool {
        self.holds_data
    }

    /// Whether a sample or an attitude was written, flushed or not: at [`finish`](Self::finish)
    /// such a recording replaces any older file.
    pub fn has_data(&self) -> bool {
        self.holds_data || self.data_messages > 0
    }

    /// Once a sample or an attitude is safely in the file: the recording takes the place of the
    /// older file. Called after each flush.
    fn replace_older_file_if_due(&mut self) -> Result<(), WriteError> {
        self.holds_data |= self.data_messages > 0;
        if !self.holds_data {
            return Ok(());
        }
        let Some(temp) = self.pending.take() else {
            return Ok(());
        };
        std::fs::rename(&temp, &self.path).map_err(|source| WriteError::Io {
            op: "replace the older file with",
            path: self.path.clone(),
            source,
        })?;
        Ok(())
    }

    /// What was written so far.
    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, WriteError> {
        match self.writer.as_mut() {
            Some(w) => Ok(w),
            None => Err(WriteError::Finished {
                path: self.path.clone(),
            }),
        }
    }

    fn mcap_err(&self, op: &'static str) -> impl FnOnce(McapError) -> WriteError {
        let path = self.path.clone();
        move |source| WriteError::Mcap { op, path, source }
    }

    pub(crate) fn encode_err(&self, topic: &'static str) -> impl FnOnce(CdrError) -> WriteError {
        let path = self.path.clone();
        move |source| WriteError::Encode {
            topic,
            path,
            source,
        }
    }

    /// Writes one sample on `/imu/data`, `/imu/sample` and, as its flags say, `/imu/reference`
    /// and `/imu/mag`. `log_time_ns`: host `CLOCK_REALTIME` when it was received.
    pub fn write_imu(&mut self, s: &ImuSample, log_time_ns: u64) -> Result<(), WriteError> {
        self.put_imu(s, log_time_ns)
    }

    /// Writes one attitude on `/attitude`, `/attitude/pose` and `/attitude/detail`.
    pub fn write_attitude(&mut self, a: &Attitude, log_time_ns: u64) -> Result<(), WriteError> {
        self.put_attitude(a, log_time_ns)
    }

    /// Writes one health report on `/diagnostics` (WARN when its process's gaps or checksum
    /// errors grew since its previous report).
    pub fn write_health(&mut self, h: &Health, log_time_ns: u64) -> Result<(), WriteError> {
        if !self.plan.has(Channel::Diagnostics) {
            return Ok(());
        }
        let key = (h.role, h.pid);
        let bytes = cdr::encode_health(h, self.last_health.get(&key), &self.options.hardware_id)
            .map_err(self.encode_err("/diagnostics"))?;
        self.put(Channel::Diagnostics, 0, log_time_ns, h.t_host_ns, &bytes)?;
        self.last_health.insert(key, *h);
        self.close_chunk_if_due(log_time_ns)?;
        Ok(())
    }

    /// Writes one MCAP metadata record (this closes the open chunk, and pushes both to the OS).
    pub fn write_metadata(
        &mut self,
        name: &str,
        values: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        let err = self.mcap_err("write metadata");
        self.writer()?
            .write_metadata(&Metadata {
                name: name.to_owned(),
                metadata: values,
            })
            .map_err(err)?;
        self.stats.metadata_records += 1;
        // write_metadata closed any open chunk; flush() counts it and pushes it out.
        self.flush()
    }

    /// Writes a process's [`SessionInfo`] as a metadata record named after its role
    /// (`imu-reader`, …; unknown roles `role-<n>`), the JSON object's entries as strings (string
    /// values as they are, others as JSON text). Text that is not a JSON object is kept whole
    /// under `json`, with the parse error under `parse_error`.
    pub fn write_session_info(&mut self, info: &SessionInfo) -> Result<(), WriteError> {
        let name = ProcessRole::from_u32(info.role)
            .map(|r| r.name().to_owned())
            .unwrap_or_else(|| format!("role-{}", info.role));
        self.write_metadata(&name, session_values(info.text()))
    }

    /// Closes the chunk if it has spanned the chunk duration by log time `now_ns` (call this on a
    /// timer, so a quiet stream is also pushed out). Returns whether a chunk was closed.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, WriteError> {
        if self.writer.is_none() {
            return Ok(false);
        }
        self.close_chunk_if_due(now_ns)
    }

    /// Closes the open chunk (if any) and pushes everything to the OS (and, with
    /// `sync_each_chunk`, to the disk).
    pub fn flush(&mut self) -> Result<(), WriteError> {
        let err = self.mcap_err("flush");
        // mcap's flush closes the chunk and flushes the BufWriter into the file.
        self.writer()?.flush().map_err(err)?;
        if self.chunk_start_ns.take().is_some() {
            self.stats.chunks += 1;
        }
        self.chunk_bytes = 0;
        // The realtime clock may have been stepped (NTP, GNSS time): the next chunk's stamps
        // follow it.
        self.plan.realtime_minus_monotonic_ns = Some(shared::time::realtime_minus_monotonic_ns());
        self.after_flush()
    }

    fn after_flush(&mut self) -> Result<(), WriteError> {
        if self.options.sync_each_chunk {
            self.file.sync_data().map_err(|source| WriteError::Io {
                op: "sync",
                path: self.path.clone(),
                source,
            })?;
        }
        self.stats.bytes_flushed = self.file.metadata().map(|m| m.len()).unwrap_or(0);
        self.good_len = self.stats.bytes_flushed;
        self.replace_older_file_if_due()
    }

    /// Gives up a file that can no longer be written (the disk is full, the device failed):
    /// cuts it back to its last complete chunk, so that it reads back like the file of a
    /// killed logger, and frees the writer without it writing anything more. A file that holds
    /// no data yet is removed (an older file it was to replace is kept). Returns the file left
    /// behind, if any.
    pub fn abandon(mut self) -> Option<PathBuf> {
        // The MCAP writer finishes the file when dropped; on a file that failed mid-chunk that
        // would append a summary after a torn record. Its descriptor is pointed first at an
        // anonymous in-memory file at the same offset (the writer's arithmetic needs its
        // positions to hold), so what it writes goes nowhere and its buffers are freed.
        // SAFETY: plain descriptor calls on descriptors this recorder owns (the writer's) or
        // has just made; the writer is dropped right after, without its descriptor escaping.
        unsafe {
            let offset = libc::lseek(self.writer_fd, 0, libc::SEEK_CUR).max(0);
            let scratch = libc::memfd_create(c"attitude-abandoned".as_ptr(), libc::MFD_CLOEXEC);
            if scratch >= 0
                && libc::lseek(scratch, offset, libc::SEEK_SET) == offset
                && libc::dup2(scratch, self.writer_fd) >= 0
            {
                libc::close(scratch);
                drop(self.writer.take());
            } else {
                if scratch >= 0 {
                    libc::close(scratch);
                }
                // No way to make its last writes harmless: leak it rather than tear the file.
                std::mem::forget(self.writer.take());
            }
        }
        let written = self.pending.clone().unwrap_or_else(|| self.path.clone());
        if !self.holds_data {
            let _ = std::fs::remove_file(&written);
            return None;
        }
        let _ = self.file.set_len(self.good_len);
        Some(written)
    }

    /// Closes the last chunk, writes the summary and footer, flushes and (with
    /// `sync_each_chunk`) syncs. A second call
    /// returns the same stats; writing afterwards is [`WriteError::Finished`].
    pub fn finish(&mut self) -> Result<RecorderStats, WriteError> {
        let Some(mut writer) = self.writer.take() else {
            return Ok(self.stats.clone());
        };
        if self.chunk_start_ns.take().is_some() {
            self.stats.chunks += 1;
        }
        writer.finish().map_err(self.mcap_err("finish"))?;
        let buffered = writer.into_inner();
        let file = buffered.into_inner().map_err(|e| WriteError::Io {
            op: "write the end of",
            path: self.path.clone(),
            source: e.into_error(),
        })?;
        // Without `sync_each_chunk` (files written offline) nothing is live to lose: the OS
        // writes the file out in its own time.
        if self.options.sync_each_chunk {
            file.sync_all().map_err(|source| WriteError::Io {
                op: "sync",
                path: self.path.clone(),
                source,
            })?;
        }
        self.stats.finished = true;
        self.stats.bytes_flushed = file.metadata().map(|m| m.len()).unwrap_or(0);
        self.replace_older_file_if_due()?;
        if let Some(temp) = self.pending.take() {
            // Nothing was recorded: the older file stays.
            std::fs::remove_file(&temp).map_err(|source| WriteError::Io {
                op: "remove",
                path: temp.clone(),
                source,
            })?;
        }
        Ok(self.stats.clone())
    }
}

impl MessageSink for Recorder {
    fn put(
        &mut self,
        channel: Channel,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let channel_id = self.channels.get(&channel).copied().unwrap_or(0);
        let err = self.mcap_err("write message");
        self.writer()?
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time,
                },
                data,
            )
            .map_err(err)?;
        // Looked up before inserting: no String allocated per message.
        match self.stats.messages_per_topic.get_mut(channel.topic()) {
            Some(n) => *n += 1,
            None => {
                self.stats
                    .messages_per_topic
                    .insert(channel.topic().to_owned(), 1);
            }
        }
        self.stats.messages += 1;
        if matches!(channel, Channel::ImuSample | Channel::AttitudeDetail) {
            self.data_messages += 1;
        }
        self.chunk_bytes += MESSAGE_RECORD_OVERHEAD + data.len() as u64;
        self.chunk_start_ns.get_or_insert(log_time);
        Ok(())
    }

    /// Closes the chunk when it is full or old enough, judged at log time `now_ns`.
    fn close_chunk_if_due(&mut self, now_ns: u64) -> Result<bool, WriteError> {
        let Some(start) = self.chunk_start_ns else {
            return Ok(false);
        };
        let old = now_ns.saturating_sub(start) >= self.options.chunk_duration_ns;
        let full = self.chunk_bytes >= self.options.chunk_size_bytes;
        if old || full {
            self.flush()?;
            return Ok(true);
        }
        Ok(false)
    }

    fn encode_error(&self, topic: &'static str, source: CdrError) -> WriteError {
        self.encode_err(topic)(source)
    }

    fn plan_state(&mut self) -> &mut PlanState {
        &mut self.plan
    }
}

/// Writes a whole recording at once (offline tools: `attitude fuse`, `import`): the metadata
/// records first, then every sample followed by the attitudes of its `seq`, in order.
/// Attitudes are matched to samples in a single pass, so they must come in the samples' order;
/// those left over are written at the end. No sample has a host log time here, so MCAP
/// `log_time` is the device time `t_device_ns` (and chunks close by device time and size).
///
/// The messages are laid into chunks by [`crate::offline_writer`], whose worker threads
/// compress them: the records of [`write_session_with_mcap_writer`], only sooner.
pub fn write_session(
    path: &Path,
    options: &RecorderOptions,
    metadata: &[(&str, BTreeMap<String, String>)],
    samples: &[ImuSample],
    attitudes: &[Attitude],
) -> Result<RecorderStats, WriteError> {
    let mut w = crate::offline_writer::OfflineWriter::create(path, options)?;
    for (name, values) in metadata {
        w.write_metadata(name, values)?;
    }
    // Encoded here, not on a thread of its own: the compression has threads of its own, and
    // the hand-over of encoded batches cost more than it saved (0.3 s of CPU for 1.2 M
    // samples, measured).
    in_file_order(samples, attitudes, |m| put_session_message(&mut w, m))?;
    w.finish()
}

/// A [`Recorder`] on `path` with `metadata` already written: the start of both reference
/// session writers below.
fn recorder_with_metadata(
    path: &Path,
    options: &RecorderOptions,
    metadata: &[(&str, BTreeMap<String, String>)],
) -> Result<Recorder, WriteError> {
    let mut rec = Recorder::create(path, options)?;
    for (name, values) in metadata {
        rec.write_metadata(name, values.clone())?;
    }
    Ok(rec)
}

/// As [`write_session`], with the `mcap` crate's writer (the [`Recorder`], compressing in this
/// thread) and the encoding on a second thread: the reference the offline writer is tested
/// and measured against.
pub fn write_session_with_mcap_writer(
    path: &Path,
    options: &RecorderOptions,
    metadata: &[(&str, BTreeMap<String, String>)],
    samples: &[ImuSample],
    attitudes: &[Attitude],
) -> Result<RecorderStats, WriteError> {
    let mut rec = recorder_with_metadata(path, options, metadata)?;
    crate::session::write_encoded_ahead(&mut rec, samples, attitudes)?;
    rec.finish()
}

/// As [`write_session_with_mcap_writer`], on one thread: each message encoded and written in
/// turn (the reference the encoding thread is tested against).
pub fn write_session_sequentially(
    path: &Path,
    options: &RecorderOptions,
    metadata: &[(&str, BTreeMap<String, String>)],
    samples: &[ImuSample],
    attitudes: &[Attitude],
) -> Result<RecorderStats, WriteError> {
    let mut rec = recorder_with_metadata(path, options, metadata)?;
    in_file_order(samples, attitudes, |m| put_session_message(&mut rec, m))?;
    rec.finish()
}

/// The entries of a SessionInfo JSON text as metadata strings.
pub fn session_values(text: &str) -> BTreeMap<String, String> {
    match serde_json::from_str::<serde_json::Value>(text) {
        Ok(serde_json::Value::Object(map)) => map
            .into_iter()
            .map(|(k, v)| {
                let v = match v {
                    serde_json::Value::String(s) => s,
                    other => other.to_string(),
                };
                (k, v)
            })
            .collect(),
        Ok(other) => [
            ("json".to_owned(), text.to_owned()),
            (
                "parse_error".to_owned(),
                format!("not a JSON object but {}", json_kind(&other)),
            ),
        ]
        .into(),
        Err(e) => [
            ("json".to_owned(), text.to_owned()),
            ("parse_error".to_owned(), e.to_string()),
        ]
        .into(),
    }
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> RecorderOptions {
        RecorderOptions {
            sync_each_chunk: false,
            ..RecorderOptions::default()
        }
    }

    #[test]
    fn finishing_twice_and_dropping_after_finish_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mcap");
        let mut rec = Recorder::create(&path, &opts()).unwrap();
        rec.write_imu(&ImuSample::default(), 5).unwrap();
        let a = rec.finish().unwrap();
        let b = rec.finish().unwrap();
        assert_eq!(a, b);
        assert!(matches!(
            rec.write_imu(&ImuSample::default(), 6),
            Err(WriteError::Finished { .. })
        ));
        assert!(matches!(rec.flush(), Err(WriteError::Finished { .. })));
        assert!(!rec.flush_if_due(u64::MAX).unwrap());
        drop(rec);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[bytes.len() - 8..], mcap::MAGIC);
    }

    #[test]
    fn an_existing_file_is_kept_when_overwrite_is_off() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keep.mcap");
        std::fs::write(&path, b"precious").unwrap();
        let err = Recorder::create(
            &path,
            &RecorderOptions {
                overwrite: false,
                ..opts()
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("keep.mcap"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"precious");
    }

    #[test]
    fn chunks_close_by_log_time_and_reach_the_os_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.mcap");
        let mut rec = Recorder::create(&path, &opts()).unwrap();
        for i in 0..300u64 {
            rec.write_attitude(&Attitude::default(), i * 10_000_000)
                .unwrap();
        }
        // 0 … 2.99 s: chunks closed at 1.00 s (0–1.00) and 2.01 s (1.01–2.01).
        assert_eq!(rec.stats().chunks, 1 + 2);
        let on_disk = std::fs::metadata(&path).unwrap().len();
        assert!(on_disk >= rec.stats().bytes_flushed);
        // What a crash now would leave: both closed chunks, readable.
        let now = crate::reader::read_recording(&path).unwrap();
        assert!(!now.complete);
        assert_eq!(
            (now.chunks, now.attitudes.len()),
            (3, 202),
            "{:?}",
            now.note
        );
        assert!(rec.flush_if_due(4_000_000_000).unwrap());
        assert_eq!(rec.stats().chunks, 4);
    }

    #[test]
    fn the_compact_profile_records_every_estimate_and_the_detail_at_10_hz_and_where_the_filter_starts_over(
    ) {
        // GIVEN 1 s of attitudes at 1 kHz, the filter resetting at 0.5 s and a new session
        // (device time back to 0) at 0.75 s
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("compact.mcap");
        let mut rec = Recorder::create(&path, &opts()).unwrap();
        let mut written = Vec::new();
        for seq in 0..1000u64 {
            let (t_device_ns, status) = match seq {
                0 => (0, AttitudeStatus::INITIALISED),
                500 => (seq * 1_000_000, AttitudeStatus::RESET),
                750 => (0, AttitudeStatus::NEW_SESSION | AttitudeStatus::INITIALISED),
                s if s > 750 => ((s - 750) * 1_000_000, AttitudeStatus::empty()),
                s => (s * 1_000_000 + 7, AttitudeStatus::empty()),
            };
            let a = Attitude {
                seq,
                t_device_ns,
                q: [0.5f64.sqrt(), 0.5f64.sqrt(), 0.0, 0.0],
                rpy_rad: [0.123, 0.0, 0.0],
                covariance_diag: [seq as f64; 6],
                status,
                ..Attitude::default()
            };
            rec.write_attitude(&a, seq * 1_000_000).unwrap();
            written.push(a);
        }
        rec.finish().unwrap();
        // WHEN it is read back
        let back = crate::reader::read_recording(&path).unwrap();
        // THEN every attitude is there once, in order
        assert_eq!(back.counts["/attitude/estimate"], 1000);
        let seqs: Vec<u64> = back.attitudes.iter().map(|a| a.seq).collect();
        assert_eq!(seqs, (0..1000).collect::<Vec<_>>());
        // AND those with a detail are every 100 ms of device time, and where it starts over
        let detailed: Vec<u64> = back
            .attitudes
            .iter()
            .filter(|a| crate::estimate::has_detail(a))
            .map(|a| a.seq)
            .collect();
        let mut expected: Vec<u64> = (0..500).step_by(100).collect();
        expected.extend((500..750).step_by(100));
        expected.extend((750..1000).step_by(100));
        assert_eq!(detailed, expected);
        assert_eq!(back.counts["/attitude/detail"], expected.len() as u64);
        for (a, w) in back.attitudes.iter().zip(&written) {
            if crate::estimate::has_detail(a) {
                assert_eq!(a, w);
            } else {
                // the estimate exact, the internal state unknown, the angles from q
                assert_eq!(
                    (a.q, a.status, a.t_device_ns),
                    (w.q, w.status, w.t_device_ns)
                );
                assert!(a.covariance_diag.iter().all(|v| v.is_nan()));
                assert!((a.rpy_rad[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
            }
        }
        assert_eq!(
            ChannelPlan::default().metadata()["detail_rate_hz"],
            "10",
            "what the logger records in its session metadata"
        );
    }

    #[test]
    fn chunks_close_by_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        let mut rec = Recorder::create(
            &path,
            &RecorderOptions {
                chunk_size_bytes: 4096,
                plan: ChannelPlan::everything(),
                ..opts()
            },
        )
        .unwrap();
        for _ in 0..100 {
            rec.write_imu(&ImuSample::default(), 0).unwrap();
        }
        assert!(rec.stats().chunks >= 10, "{:?}", rec.stats());
    }

    #[test]
    fn session_json_values_become_strings() {
        let v = session_values(r#"{"filter":"paper","rate_hz":100,"ok":true}"#);
        assert_eq!(v["filter"], "paper");
        assert_eq!(v["rate_hz"], "100");
        assert_eq!(v["ok"], "true");
        let bad = session_values("{nope");
        assert_eq!(bad["json"], "{nope");
        assert!(bad.contains_key("parse_error"));
    }
}
