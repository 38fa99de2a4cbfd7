//! ROS 2 CDR (little-endian) encoding of the pipeline's messages, and decoding back.
//!
//! Every struct here mirrors a [`crate::schemas::Schema`] field for field, in `.msg` order (the
//! sample's fields are `shared`'s [`ImuSample`] itself; `recording/tests/layout.rs` decodes what
//! each encoder writes by the schema text alone and compares), and is encoded with `cdr::serialize::<_, _, cdr::CdrLe>(&msg, cdr::Infinite)` (4-byte encapsulation
//! header `00 01 00 00`, then the body). The project schemas (`attitude_msgs/msg/ImuSample`,
//! `attitude_msgs/msg/AttitudeDetail`) carry every field bit for bit, so
//! `decode_imu_sample(encode_imu(s).sample) == s` and the same for attitudes, NaN payloads
//! included.
//!
//! ```
//! use recording::cdr::{decode_imu_sample, encode_imu};
//! use shared::{ImuSample, SampleFlags};
//! let mut s = ImuSample::default();
//! s.seq = 7;
//! s.flags = SampleFlags::ACC | SampleFlags::GYRO;
//! let msgs = encode_imu(&s)?;
//! assert!(msgs.reference.is_none() && msgs.mag.is_none());
//! assert_eq!(decode_imu_sample(&msgs.sample)?, s);
//! # Ok::<(), recording::cdr::CdrError>(())
//! ```
//!
//! Conventions (documented choices):
//! - `header.stamp` of the standard ROS messages (`sensor_msgs/msg/Imu`, `MagneticField`,
//!   `QuaternionStamped`, `PoseStamped`) written by the live recorder = the sample's measurement
//!   time on the host's realtime clock (`t_host_measured_ns` moved by realtime − monotonic: what
//!   a ROS 2 user's other topics use); otherwise (the `*_at`-less encoders, offline writers,
//!   samples without a measurement time) and in the project schemas = device time
//!   (`t_device_ns`) of the sample (for attitudes: of the input sample; for health: the
//!   report's host monotonic `t_host_ns`). Split into `sec: i32` and `nanosec: u32`; times
//!   beyond `i32::MAX` s saturate to `(i32::MAX, 999_999_999)`. The project schemas carry the
//!   exact `u64` ns besides.
//! - Frames: `imu_link` for sample data (body = MTi sensor frame, x forward, y left, z up);
//!   `world` for orientations and poses (ENU, DESIGN.md §4). The quaternion rotates `imu_link`
//!   vectors into `world`; poses have position 0.
//! - `sensor_msgs/msg/Imu`: the IMU gives no orientation estimate of its own on this channel, so
//!   `orientation` is the identity and `orientation_covariance[0] = -1` (REP 145). Rate and
//!   acceleration covariances are all 0 ("unknown"), or `[0] = -1` when the sample's GYRO / ACC
//!   flag is not set. The device's reference orientation goes to `/imu/reference`.
//! - `sensor_msgs/msg/MagneticField` holds the MTi's normalised field in **a.u., not tesla**
//!   (the channel metadata says so), covariance 0 (unknown).
//! - `diagnostic_msgs/msg/DiagnosticArray`: one status per report, level WARN when gaps or
//!   checksum errors grew since the previous report of that process, values = the counters of
//!   [`Health::counters`] plus `role`, `pid` and `t_host_ns`, all as decimal strings.

use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use shared::{
    Attitude, AttitudeStatus, ClockSyncReport, Health, ImuSample, ProcessRole, SampleFlags,
};
use std::fmt;

/// Frame of sample data (body frame = MTi sensor frame).
pub const IMU_FRAME: &str = "imu_link";
/// Frame orientations and poses are expressed in (ENU).
pub const WORLD_FRAME: &str = "world";
/// Start of every `/diagnostics` status name: `attitude/<process>`.
pub const DIAGNOSTIC_NAME_PREFIX: &str = "attitude/";

/// What can go wrong encoding or decoding CDR.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The bytes are not a valid CDR encoding of the schema.
    #[error("cannot {op} {schema} as CDR: {source}")]
    Cdr {
        /// `encode` or `decode`.
        op: &'static str,
        /// The schema name.
        schema: &'static str,
        /// The CDR library's error.
        #[source]
        source: cdr::Error,
    },
    /// A `/diagnostics` message is valid CDR but not one this logger wrote.
    #[error("diagnostic_msgs/msg/DiagnosticArray is not a pipeline health report: {reason}")]
    NotHealth {
        /// What is missing or malformed.
        reason: String,
    },
}

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second, 0–999 999 999.
    pub nanosec: u32,
}

impl Time {
    /// Splits `ns` since the epoch; saturates at `i32::MAX` s, never panics.
    pub fn from_ns(ns: u64) -> Self {
        let sec = ns / 1_000_000_000;
        match i32::try_from(sec) {
            Ok(sec) => Self {
                sec,
                nanosec: (ns % 1_000_000_000) as u32,
            },
            Err(_) => Self {
                sec: i32::MAX,
                nanosec: 999_999_999,
            },
        }
    }

    /// Back to ns; negative times give 0.
    pub fn to_ns(self) -> u64 {
        u64::try_from(self.sec)
            .unwrap_or(0)
            .saturating_mul(1_000_000_000)
            .saturating_add(u64::from(self.nanosec))
    }
}

/// A CDR string that decodes without trusting its length prefix for allocation (the `cdr`
/// crate's own string decoding allocates the claimed length before reading it).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RosString(pub String);

impl Serialize for RosString {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.0)
    }
}

impl<'de> Deserialize<'de> for RosString {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RosString;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a NUL-terminated CDR string")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<RosString, A::Error> {
                let mut bytes = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(256));
                while let Some(b) = seq.next_element::<u8>()? {
                    bytes.push(b);
                }
                if bytes.last() == Some(&0) {
                    bytes.pop();
                }
                String::from_utf8(bytes)
                    .map(RosString)
                    .map_err(|e| de::Error::custom(format!("string is not UTF-8: {e}")))
            }
        }
        // The CDR string layout (u32 length incl. NUL, bytes) equals a sequence of u8.
        d.deserialize_seq(V)
    }
}

impl From<&str> for RosString {
    fn from(s: &str) -> Self {
        Self(s.to_owned())
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time stamp.
    pub stamp: Time,
    /// Frame id.
    pub frame_id: RosString,
}

impl Header {
    fn new(ns: u64, frame: &str) -> Self {
        Self {
            stamp: Time::from_ns(ns),
            frame_id: frame.into(),
        }
    }
}

/// `geometry_msgs/Quaternion` (x, y, z, w order on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w (scalar).
    pub w: f64,
}

impl Quaternion {
    /// From the pipeline's scalar-first `[w, x, y, z]`.
    pub fn from_wxyz(q: [f64; 4]) -> Self {
        Self {
            x: q[1],
            y: q[2],
            z: q[3],
            w: q[0],
        }
    }
}

/// `geometry_msgs/Vector3` (and `geometry_msgs/Point`, same layout).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    fn from_array(v: [f64; 3]) -> Self {
        Self {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

/// `sensor_msgs/msg/Imu`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuMsg {
    /// Stamp = device time, frame `imu_link`.
    pub header: Header,
    /// Identity (not provided, see `orientation_covariance`).
    pub orientation: Quaternion,
    /// `[0] = -1`: orientation not provided (REP 145).
    pub orientation_covariance: [f64; 9],
    /// rad/s.
    pub angular_velocity: Vector3,
    /// 0 = unknown; `[0] = -1` when the sample has no gyro.
    pub angular_velocity_covariance: [f64; 9],
    /// m/s².
    pub linear_acceleration: Vector3,
    /// 0 = unknown; `[0] = -1` when the sample has no accelerometer.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `geometry_msgs/msg/QuaternionStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QuaternionStampedMsg {
    /// Stamp = device time, frame `world`.
    pub header: Header,
    /// Body → world.
    pub quaternion: Quaternion,
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Always 0: the pipeline estimates attitude only.
    pub position: Vector3,
    /// Body → world.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseStampedMsg {
    /// Stamp = device time of the input sample, frame `world`.
    pub header: Header,
    /// Position 0, orientation = the attitude.
    pub pose: Pose,
}

/// `sensor_msgs/msg/MagneticField`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MagneticFieldMsg {
    /// Stamp = device time, frame `imu_link`.
    pub header: Header,
    /// a.u. (MTi-normalised), not tesla.
    pub magnetic_field: Vector3,
    /// 0 = unknown.
    pub magnetic_field_covariance: [f64; 9],
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: RosString,
    /// Value.
    pub value: RosString,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    pub level: u8,
    /// `attitude/<process>`.
    pub name: RosString,
    /// Human-readable summary.
    pub message: RosString,
    /// Host name of the machine the process runs on.
    pub hardware_id: RosString,
    /// Counters as decimal strings.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArrayMsg {
    /// Stamp = the report's host monotonic time, frame empty.
    pub header: Header,
    /// One status.
    pub status: Vec<DiagnosticStatus>,
}

/// `attitude_msgs/msg/ImuSample`: the header, then the sample's own fields in their order.
///
/// CDR gives a nested struct no framing of its own, so serialising the [`ImuSample`] itself
/// writes exactly the schema's flat field list; the fields are defined once, in `shared`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuSampleMsg {
    /// Stamp = device time, frame `imu_link`.
    pub header: Header,
    /// Every field of the sample.
    pub sample: ImuSample,
}

/// `attitude_msgs/msg/AttitudeDetail`.
///
/// Unlike [`ImuSampleMsg`], a layout of its own: the order recordings were first written in
/// (quaternion and angles split into named fields, the times last), which differs from
/// [`Attitude`]'s; so it cannot be the struct itself. `recording/tests/layout.rs` checks that
/// the schema text, these fields and [`Attitude`]'s fields account for one another.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttitudeDetailMsg {
    /// Stamp = device time of the input sample, frame `world`.
    pub header: Header,
    /// `seq` of the input sample.
    pub seq: u64,
    /// Quaternion w.
    pub q_w: f64,
    /// Quaternion x.
    pub q_x: f64,
    /// Quaternion y.
    pub q_y: f64,
    /// Quaternion z.
    pub q_z: f64,
    /// rad.
    pub roll_rad: f64,
    /// rad.
    pub pitch_rad: f64,
    /// rad.
    pub yaw_rad: f64,
    /// rad/s, body frame.
    pub gyro_bias_radps: Vector3,
    /// Filter state order and units.
    pub covariance_diag: [f64; 6],
    /// What happened in the step (a `uint32` in the schema).
    pub status: AttitudeStatus,
    /// ns.
    pub t_device_ns: u64,
    /// ns.
    pub t_host_read_ns: u64,
    /// ns.
    pub t_host_publish_ns: u64,
    /// The filter's accelerometer vibration measure, m/s² RMS. Recordings made before it
    /// existed end before this field; they decode with 0.
    pub vibration_mps2: f32,
}

/// `attitude_msgs/msg/AttitudeEstimate`: what the fuser published for one sample, without the
/// filter's internal state. Every sample's estimate at full rate costs less than half of its
/// [`AttitudeDetailMsg`] after compression (BENCHMARKS.md, "Recording size").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttitudeEstimateMsg {
    /// Stamp = device time of the input sample, frame `world`.
    pub header: Header,
    /// `seq` of the input sample.
    pub seq: u64,
    /// Body → world (ENU), as `geometry_msgs/Quaternion` (x, y, z, w): Foxglove's `@rpy`
    /// turns it into roll, pitch and yaw.
    pub orientation: Quaternion,
    /// What happened in the step (a `uint32` in the schema).
    pub status: AttitudeStatus,
    /// ns.
    pub t_device_ns: u64,
    /// ns.
    pub t_host_read_ns: u64,
    /// ns.
    pub t_host_publish_ns: u64,
}

fn encode<T: Serialize>(schema: &'static str, msg: &T) -> Result<Vec<u8>, CdrError> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|source| CdrError::Cdr {
        op: "encode",
        schema,
        source,
    })
}

fn decode<'de, T: Deserialize<'de>>(schema: &'static str, bytes: &[u8]) -> Result<T, CdrError> {
    cdr::deserialize::<T>(bytes).map_err(|source| CdrError::Cdr {
        op: "decode",
        schema,
        source,
    })
}

/// The CDR messages of one [`ImuSample`].
#[derive(Debug, Clone, PartialEq)]
pub struct ImuMessages {
    /// `sensor_msgs/msg/Imu` for `/imu/data`.
    pub imu: Vec<u8>,
    /// `geometry_msgs/msg/QuaternionStamped` for `/imu/reference`, when the REFERENCE flag is set.
    pub reference: Option<Vec<u8>>,
    /// `sensor_msgs/msg/MagneticField` for `/imu/mag`, when the MAG flag is set.
    pub mag: Option<Vec<u8>>,
    /// `attitude_msgs/msg/ImuSample` for `/imu/sample`.
    pub sample: Vec<u8>,
}

fn covariance(valid: bool) -> [f64; 9] {
    let mut c = [0.0; 9];
    if !valid {
        c[0] = -1.0;
    }
    c
}

/// Encodes one sample into every channel it belongs on, the standard ROS messages stamped
/// with device time.
pub fn encode_imu(s: &ImuSample) -> Result<ImuMessages, CdrError> {
    encode_imu_at(s, s.t_device_ns)
}

/// [`encode_imu`] with the standard ROS messages (`/imu/data`, `/imu/reference`, `/imu/mag`)
/// stamped `stamp_ns` (the live convention: [`measured_realtime_ns`]); `/imu/sample` keeps
/// every time in its own fields, its header device time.
pub fn encode_imu_at(s: &ImuSample, stamp_ns: u64) -> Result<ImuMessages, CdrError> {
    Ok(ImuMessages {
        imu: encode_imu_data_at(s, stamp_ns)?,
        reference: encode_imu_reference_at(s, stamp_ns)?,
        mag: encode_imu_mag_at(s, stamp_ns)?,
        sample: encode_imu_sample(s)?,
    })
}

/// The measurement time of `s` on the host's realtime clock, given how that clock stands to the
/// monotonic one (`realtime_minus_monotonic_ns`); `None` when the sample has no measurement time
/// (a recording made before it existed) or the sum is out of range.
pub fn measured_realtime_ns(s: &ImuSample, realtime_minus_monotonic_ns: i64) -> Option<u64> {
    if s.t_host_measured_ns == 0 {
        return None;
    }
    s.t_host_measured_ns
        .checked_add_signed(realtime_minus_monotonic_ns)
}

/// The `sensor_msgs/msg/Imu` of `/imu/data`, stamped with device time.
pub fn encode_imu_data(s: &ImuSample) -> Result<Vec<u8>, CdrError> {
    encode_imu_data_at(s, s.t_device_ns)
}

/// The `sensor_msgs/msg/Imu` of `/imu/data`, stamped `stamp_ns`.
pub fn encode_imu_data_at(s: &ImuSample, stamp_ns: u64) -> Result<Vec<u8>, CdrError> {
    let imu = ImuMsg {
        header: Header::new(stamp_ns, IMU_FRAME),
        orientation: Quaternion::from_wxyz([1.0, 0.0, 0.0, 0.0]),
        orientation_covariance: covariance(false),
        angular_velocity: Vector3::from_array(s.gyro_radps),
        angular_velocity_covariance: covariance(s.has(SampleFlags::GYRO)),
        linear_acceleration: Vector3::from_array(s.acc_mps2),
        linear_acceleration_covariance: covariance(s.has(SampleFlags::ACC)),
    };
    encode("sensor_msgs/msg/Imu", &imu)
}

/// The `geometry_msgs/msg/QuaternionStamped` of `/imu/reference`, when the REFERENCE flag is set.
pub fn encode_imu_reference(s: &ImuSample) -> Result<Option<Vec<u8>>, CdrError> {
    encode_imu_reference_at(s, s.t_device_ns)
}

/// [`encode_imu_reference`] stamped `stamp_ns`.
pub fn encode_imu_reference_at(s: &ImuSample, stamp_ns: u64) -> Result<Option<Vec<u8>>, CdrError> {
    if !s.has(SampleFlags::REFERENCE) {
        return Ok(None);
    }
    let msg = QuaternionStampedMsg {
        header: Header::new(stamp_ns, WORLD_FRAME),
        quaternion: Quaternion::from_wxyz(s.reference_q),
    };
    encode("geometry_msgs/msg/QuaternionStamped", &msg).map(Some)
}

/// The `sensor_msgs/msg/MagneticField` of `/imu/mag`, when the MAG flag is set.
pub fn encode_imu_mag(s: &ImuSample) -> Result<Option<Vec<u8>>, CdrError> {
    encode_imu_mag_at(s, s.t_device_ns)
}

/// [`encode_imu_mag`] stamped `stamp_ns`.
pub fn encode_imu_mag_at(s: &ImuSample, stamp_ns: u64) -> Result<Option<Vec<u8>>, CdrError> {
    if !s.has(SampleFlags::MAG) {
        return Ok(None);
    }
    let msg = MagneticFieldMsg {
        header: Header::new(stamp_ns, IMU_FRAME),
        magnetic_field: Vector3::from_array(s.mag_au),
        magnetic_field_covariance: [0.0; 9],
    };
    encode("sensor_msgs/msg/MagneticField", &msg).map(Some)
}

/// The `attitude_msgs/msg/ImuSample` of `/imu/sample`.
pub fn encode_imu_sample(s: &ImuSample) -> Result<Vec<u8>, CdrError> {
    let sample = ImuSampleMsg {
        header: Header::new(s.t_device_ns, IMU_FRAME),
        sample: *s,
    };
    encode("attitude_msgs/msg/ImuSample", &sample)
}

/// Decodes an `attitude_msgs/msg/ImuSample` back into the exact sample.
pub fn decode_imu_sample(bytes: &[u8]) -> Result<ImuSample, CdrError> {
    match decode_imu_sample_by_hand(bytes) {
        Some(s) => Ok(s),
        None => decode_imu_sample_with_serde(bytes),
    }
}

fn decode_imu_sample_with_serde(bytes: &[u8]) -> Result<ImuSample, CdrError> {
    const SCHEMA: &str = "attitude_msgs/msg/ImuSample";
    let m: ImuSampleMsg = match decode(SCHEMA, bytes) {
        Ok(m) => m,
        Err(e) => {
            // A recording older than `t_host_measured_ns` ends right before it; the field follows
            // two u32 at an 8-byte boundary, so it needs no padding and eight zero bytes are
            // exactly the 0 ("unknown") it stands for.
            let mut padded = bytes.to_vec();
            padded.extend_from_slice(&[0; 8]);
            decode(SCHEMA, &padded).map_err(|_| e)?
        }
    };
    Ok(m.sample)
}

/// [`decode_imu_sample`]'s fast path (the reader's hottest decode): the layout the writer
/// produces (little-endian CDR, a UTF-8 frame id, nothing after the last field), read field by
/// field without allocating; a message of a recording made before `t_host_measured_ns` existed
/// ends before it and reads as 0. `None` for anything else, which the serde decoder then
/// decodes or refuses with its own error; so the result is always the serde decoder's. Its
/// offsets are the serde layout's, checked on random and damaged messages by the test
/// `the_hand_decoder_of_samples_takes_what_the_writer_writes_and_agrees_with_serde`.
fn decode_imu_sample_by_hand(bytes: &[u8]) -> Option<ImuSample> {
    /// seq, two times, acc, gyro, mag, reference, temperature: 8-byte fields after the header.
    const WORDS: usize = 3 + 3 + 3 + 3 + 4 + 1;
    let body = bytes.strip_prefix(&[0, 1, 0, 0])?;
    let u32_at = |at: usize| -> Option<u32> {
        Some(u32::from_le_bytes(body.get(at..at + 4)?.try_into().ok()?))
    };
    // stamp (sec, nanosec), then the frame id: u32 length (with its NUL), bytes.
    let len = usize::try_from(u32_at(8)?).ok()?;
    let text = body.get(12..12usize.checked_add(len)?)?;
    let text = text.strip_suffix(&[0]).unwrap_or(text);
    std::str::from_utf8(text).ok()?;
    let start = (12 + len).next_multiple_of(8);
    let tail = start + WORDS * 8;
    let has_measured = match body.len().checked_sub(tail)? {
        16 => true,
        8 => false,
        _ => return None,
    };
    let mut words = [0u64; WORDS];
    for (i, w) in words.iter_mut().enumerate() {
        let at = start + i * 8;
        *w = u64::from_le_bytes(body.get(at..at + 8)?.try_into().ok()?);
    }
    let f = |i: usize| f64::from_bits(words[i]);
    let t_host_measured_ns = if has_measured {
        u64::from_le_bytes(body.get(tail + 8..tail + 16)?.try_into().ok()?)
    } else {
        0
    };
    Some(ImuSample {
        seq: words[0],
        t_device_ns: words[1],
        t_host_ns: words[2],
        acc_mps2: [f(3), f(4), f(5)],
        gyro_radps: [f(6), f(7), f(8)],
        mag_au: [f(9), f(10), f(11)],
        reference_q: [f(12), f(13), f(14), f(15)],
        temperature_c: f(16),
        status_word: u32_at(tail)?,
        flags: SampleFlags::from_bits_retain(u32_at(tail + 4)?),
        t_host_measured_ns,
    })
}

/// Decodes a `sensor_msgs/msg/Imu` (for tests and tools).
pub fn decode_imu(bytes: &[u8]) -> Result<ImuMsg, CdrError> {
    decode("sensor_msgs/msg/Imu", bytes)
}

/// Decodes a `geometry_msgs/msg/QuaternionStamped`.
pub fn decode_quaternion_stamped(bytes: &[u8]) -> Result<QuaternionStampedMsg, CdrError> {
    decode("geometry_msgs/msg/QuaternionStamped", bytes)
}

/// Decodes a `geometry_msgs/msg/PoseStamped`.
pub fn decode_pose_stamped(bytes: &[u8]) -> Result<PoseStampedMsg, CdrError> {
    decode("geometry_msgs/msg/PoseStamped", bytes)
}

/// Decodes a `sensor_msgs/msg/MagneticField`.
pub fn decode_magnetic_field(bytes: &[u8]) -> Result<MagneticFieldMsg, CdrError> {
    decode("sensor_msgs/msg/MagneticField", bytes)
}

/// The CDR messages of one [`Attitude`].
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeMessages {
    /// `geometry_msgs/msg/QuaternionStamped` for `/attitude`.
    pub quaternion: Vec<u8>,
    /// `geometry_msgs/msg/PoseStamped` for `/attitude/pose`.
    pub pose: Vec<u8>,
    /// `attitude_msgs/msg/AttitudeEstimate` for `/attitude/estimate`.
    pub estimate: Vec<u8>,
    /// `attitude_msgs/msg/AttitudeDetail` for `/attitude/detail`.
    pub detail: Vec<u8>,
}

/// Encodes one attitude into its four channels, the standard ROS messages stamped with device
/// time.
pub fn encode_attitude(a: &Attitude) -> Result<AttitudeMessages, CdrError> {
    encode_attitude_at(a, a.t_device_ns)
}

/// [`encode_attitude`] with the standard ROS messages (`/attitude`, `/attitude/pose`) stamped
/// `stamp_ns` (live: its sample's measurement time on the realtime clock); the project's
/// estimate and detail keep device time.
pub fn encode_attitude_at(a: &Attitude, stamp_ns: u64) -> Result<AttitudeMessages, CdrError> {
    Ok(AttitudeMessages {
        quaternion: encode_attitude_quaternion_at(a, stamp_ns)?,
        pose: encode_attitude_pose_at(a, stamp_ns)?,
        estimate: encode_attitude_estimate(a)?,
        detail: encode_attitude_detail(a)?,
    })
}

/// The `geometry_msgs/msg/QuaternionStamped` of `/attitude`, stamped with device time.
pub fn encode_attitude_quaternion(a: &Attitude) -> Result<Vec<u8>, CdrError> {
    encode_attitude_quaternion_at(a, a.t_device_ns)
}

/// [`encode_attitude_quaternion`] stamped `stamp_ns`.
pub fn encode_attitude_quaternion_at(a: &Attitude, stamp_ns: u64) -> Result<Vec<u8>, CdrError> {
    let quaternion = QuaternionStampedMsg {
        header: Header::new(stamp_ns, WORLD_FRAME),
        quaternion: Quaternion::from_wxyz(a.q),
    };
    encode("geometry_msgs/msg/QuaternionStamped", &quaternion)
}

/// The `geometry_msgs/msg/PoseStamped` of `/attitude/pose`, stamped with device time.
pub fn encode_attitude_pose(a: &Attitude) -> Result<Vec<u8>, CdrError> {
    encode_attitude_pose_at(a, a.t_device_ns)
}

/// [`encode_attitude_pose`] stamped `stamp_ns`.
pub fn encode_attitude_pose_at(a: &Attitude, stamp_ns: u64) -> Result<Vec<u8>, CdrError> {
    let pose = PoseStampedMsg {
        header: Header::new(stamp_ns, WORLD_FRAME),
        pose: Pose {
            position: Vector3::from_array([0.0; 3]),
            orientation: Quaternion::from_wxyz(a.q),
        },
    };
    encode("geometry_msgs/msg/PoseStamped", &pose)
}

/// The `attitude_msgs/msg/AttitudeDetail` of `/attitude/detail`.
pub fn encode_attitude_detail(a: &Attitude) -> Result<Vec<u8>, CdrError> {
    let detail = AttitudeDetailMsg {
        header: Header::new(a.t_device_ns, WORLD_FRAME),
        seq: a.seq,
        q_w: a.q[0],
        q_x: a.q[1],
        q_y: a.q[2],
        q_z: a.q[3],
        roll_rad: a.rpy_rad[0],
        pitch_rad: a.rpy_rad[1],
        yaw_rad: a.rpy_rad[2],
        gyro_bias_radps: Vector3::from_array(a.gyro_bias_radps),
        covariance_diag: a.covariance_diag,
        status: a.status,
        t_device_ns: a.t_device_ns,
        t_host_read_ns: a.t_host_read_ns,
        t_host_publish_ns: a.t_host_publish_ns,
        vibration_mps2: a.vibration_mps2,
    };
    encode("attitude_msgs/msg/AttitudeDetail", &detail)
}

/// Decodes an `attitude_msgs/msg/AttitudeDetail` back into the exact attitude.
pub fn decode_attitude_detail(bytes: &[u8]) -> Result<Attitude, CdrError> {
    const SCHEMA: &str = "attitude_msgs/msg/AttitudeDetail";
    let m: AttitudeDetailMsg = match decode(SCHEMA, bytes) {
        Ok(m) => m,
        Err(e) => {
            // A recording older than `vibration_mps2` ends right before it; the field follows a
            // u64, so it needs no padding and four zero bytes are exactly the 0 it stands for.
            let mut padded = bytes.to_vec();
            padded.extend_from_slice(&[0; 4]);
            decode(SCHEMA, &padded).map_err(|_| e)?
        }
    };
    Ok(Attitude {
        seq: m.seq,
        t_device_ns: m.t_device_ns,
        t_host_read_ns: m.t_host_read_ns,
        t_host_publish_ns: m.t_host_publish_ns,
        q: [m.q_w, m.q_x, m.q_y, m.q_z],
        rpy_rad: [m.roll_rad, m.pitch_rad, m.yaw_rad],
        gyro_bias_radps: [
            m.gyro_bias_radps.x,
            m.gyro_bias_radps.y,
            m.gyro_bias_radps.z,
        ],
        covariance_diag: m.covariance_diag,
        status: m.status,
        vibration_mps2: m.vibration_mps2,
    })
}

/// The `attitude_msgs/msg/AttitudeEstimate` of `/attitude/estimate`.
pub fn encode_attitude_estimate(a: &Attitude) -> Result<Vec<u8>, CdrError> {
    let estimate = AttitudeEstimateMsg {
        header: Header::new(a.t_device_ns, WORLD_FRAME),
        seq: a.seq,
        orientation: Quaternion::from_wxyz(a.q),
        status: a.status,
        t_device_ns: a.t_device_ns,
        t_host_read_ns: a.t_host_read_ns,
        t_host_publish_ns: a.t_host_publish_ns,
    };
    encode("attitude_msgs/msg/AttitudeEstimate", &estimate)
}

/// Decodes an `attitude_msgs/msg/AttitudeEstimate` into an attitude whose internal state is
/// unknown: see [`crate::estimate`] for what its other fields hold.
pub fn decode_attitude_estimate(bytes: &[u8]) -> Result<Attitude, CdrError> {
    let m: AttitudeEstimateMsg = decode("attitude_msgs/msg/AttitudeEstimate", bytes)?;
    let q = m.orientation;
    Ok(crate::estimate::from_estimate(
        m.seq,
        [q.w, q.x, q.y, q.z],
        m.status,
        [m.t_device_ns, m.t_host_read_ns, m.t_host_publish_ns],
    ))
}

/// Diagnostic levels.
pub mod level {
    /// OK.
    pub const OK: u8 = 0;
    /// WARN.
    pub const WARN: u8 = 1;
}

/// The `/diagnostics` name of a process role (`attitude/imu-reader`; unknown roles
/// `attitude/role-<n>`).
pub fn diagnostic_name(role: u32) -> String {
    match ProcessRole::from_u32(role) {
        Some(r) => format!("{DIAGNOSTIC_NAME_PREFIX}{}", r.name()),
        None => format!("{DIAGNOSTIC_NAME_PREFIX}role-{role}"),
    }
}

/// Encodes a health report as a `diagnostic_msgs/msg/DiagnosticArray` with one status.
///
/// `previous` is the previous report of the same process, if any: the level is WARN when gaps or
/// checksum errors grew since then (or, for a first report, are non-zero). `hardware_id` is the
/// host name.
pub fn encode_health(
    h: &Health,
    previous: Option<&Health>,
    hardware_id: &str,
) -> Result<Vec<u8>, CdrError> {
    let (prev_gaps, prev_checksum) = previous.map_or((0, 0), |p| (p.gaps, p.checksum_errors));
    let new_gaps = h.gaps.saturating_sub(prev_gaps);
    let new_checksum = h.checksum_errors.saturating_sub(prev_checksum);
    let mut problems = Vec::new();
    if new_gaps > 0 {
        problems.push(format!(
            "{new_gaps} new gap(s), {} samples lost in total",
            h.lost_samples
        ));
    }
    if new_checksum > 0 {
        problems.push(format!("{new_checksum} new checksum error(s)"));
    }
    let level = if problems.is_empty() {
        level::OK
    } else {
        level::WARN
    };
    let mut message = if problems.is_empty() {
        "OK".to_owned()
    } else {
        problems.join("; ")
    };
    if h.final_report != 0 {
        message.push_str(" (final report)");
    }
    let mut values: Vec<KeyValue> = h
        .counters()
        .iter()
        .map(|(k, v)| KeyValue {
            key: (*k).into(),
            value: RosString(v.to_string()),
        })
        .collect();
    for (k, v) in [
        ("role", u64::from(h.role)),
        ("pid", u64::from(h.pid)),
        ("t_host_ns", h.t_host_ns),
    ] {
        values.push(KeyValue {
            key: k.into(),
            value: RosString(v.to_string()),
        });
    }
    values.extend(clock_values(h));
    let msg = DiagnosticArrayMsg {
        header: Header::new(h.t_host_ns, ""),
        status: vec![DiagnosticStatus {
            level,
            name: RosString(diagnostic_name(h.role)),
            message: RosString(message),
            hardware_id: hardware_id.into(),
            values,
        }],
    };
    encode("diagnostic_msgs/msg/DiagnosticArray", &msg)
}

/// Decodes a `diagnostic_msgs/msg/DiagnosticArray` written by [`encode_health`] back into the
/// exact report (counters a recording made before they existed read as 0).
pub fn decode_health(bytes: &[u8]) -> Result<Health, CdrError> {
    let m: DiagnosticArrayMsg = decode("diagnostic_msgs/msg/DiagnosticArray", bytes)?;
    let status = m.status.first().ok_or_else(|| CdrError::NotHealth {
        reason: "no status".to_owned(),
    })?;
    let get = |key: &str| -> Result<u64, CdrError> {
        let kv = status
            .values
            .iter()
            .find(|kv| kv.key.0 == key)
            .ok_or_else(|| CdrError::NotHealth {
                reason: format!("no value {key:?}"),
            })?;
        kv.value.0.parse().map_err(|_| CdrError::NotHealth {
            reason: format!(
                "value {key:?} = {:?} is not an unsigned integer",
                kv.value.0
            ),
        })
    };
    let get32 = |key: &str| -> Result<u32, CdrError> {
        u32::try_from(get(key)?).map_err(|_| CdrError::NotHealth {
            reason: format!("value {key:?} does not fit 32 bits"),
        })
    };
    let mut h = Health::new(ProcessRole::Logger);
    h.t_host_ns = get("t_host_ns")?;
    h.role = get32("role")?;
    h.pid = get32("pid")?;
    h.samples_in = get("samples_in")?;
    h.samples_out = get("samples_out")?;
    h.gaps = get("gaps")?;
    h.lost_samples = get("lost_samples")?;
    h.rejected = get("rejected")?;
    h.frames = get("frames")?;
    h.checksum_errors = get("checksum_errors")?;
    h.resyncs = get("resyncs")?;
    h.overruns = get("overruns")?;
    h.reconnects = get("reconnects")?;
    h.resets = get("resets")?;
    h.latency_p50_ns = get("latency_p50_ns")?;
    h.latency_p99_ns = get("latency_p99_ns")?;
    h.latency_max_ns = get("latency_max_ns")?;
    h.final_report = get32("final_report")?;
    // Added later: a recording made before has none of them (zero).
    let has = |key: &str| status.values.iter().any(|kv| kv.key.0 == key);
    let optional = |key: &str| if has(key) { get(key) } else { Ok(0) };
    h.cpu_time_ns = optional("cpu_time_ns")?;
    h.rss_bytes = optional("rss_bytes")?;
    h.queue_depth = optional("queue_depth")?;
    h.time_jumps = optional("time_jumps")?;
    h.auth_rejected = optional("auth_rejected")?;
    h.filter_status = if has("filter_status") {
        AttitudeStatus::from_bits_retain(get32("filter_status")?)
    } else {
        AttitudeStatus::empty()
    };
    if has("clock_converged") {
        let signed = |key: &str| -> Result<i64, CdrError> {
            let text = status
                .values
                .iter()
                .find(|kv| kv.key.0 == key)
                .map(|kv| kv.value.0.as_str())
                .unwrap_or("");
            text.parse().map_err(|_| CdrError::NotHealth {
                reason: format!("value {key:?} = {text:?} is not an integer"),
            })
        };
        h.clock_sync = match get("clock_converged")? {
            0 => ClockSyncReport::CONVERGING,
            _ => ClockSyncReport::CONVERGED,
        };
        h.clock_skew_ppb = signed("clock_skew_ppb")?;
        h.clock_offset_ns = signed("clock_offset_ns")?;
        h.clock_jitter_p50_ns = get("clock_jitter_p50_ns")?;
        h.clock_jitter_p99_ns = get("clock_jitter_p99_ns")?;
        h.clock_restarts = get("clock_restarts")?;
        h.clock_unsynced_out = optional("clock_unsynced_out")?;
    }
    Ok(h)
}

/// The clock sync's values of a report for `/diagnostics` (none when the process has none):
/// skew both in ppm (for people) and exactly in ppb, offset, jitter, whether converged.
fn clock_values(h: &Health) -> Vec<KeyValue> {
    if h.clock_sync == ClockSyncReport::NONE {
        return Vec::new();
    }
    let converged = u64::from(h.clock_sync == ClockSyncReport::CONVERGED);
    [
        ("clock_converged", converged.to_string()),
        (
            "clock_skew_ppm",
            format!("{:.3}", h.clock_skew_ppb as f64 / 1000.0),
        ),
        ("clock_skew_ppb", h.clock_skew_ppb.to_string()),
        ("clock_offset_ns", h.clock_offset_ns.to_string()),
        ("clock_jitter_p50_ns", h.clock_jitter_p50_ns.to_string()),
        ("clock_jitter_p99_ns", h.clock_jitter_p99_ns.to_string()),
        ("clock_restarts", h.clock_restarts.to_string()),
        ("clock_unsynced_out", h.clock_unsynced_out.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| KeyValue {
        key: k.into(),
        value: RosString(v),
    })
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<u64>().prop_map(f64::from_bits),
            Just(0.0),
            Just(-0.0),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::NAN),
            any::<f64>(),
        ]
    }

    fn arr<const N: usize>() -> impl Strategy<Value = [f64; N]> {
        proptest::collection::vec(any_f64(), N).prop_map(|v| {
            let mut a = [0.0; N];
            a.copy_from_slice(&v);
            a
        })
    }

    fn bits<const N: usize>(a: &[f64; N]) -> [u64; N] {
        a.map(f64::to_bits)
    }

    /// Every field of a sample as integers (NaN payloads included).
    fn sample_bits(s: &ImuSample) -> Vec<u64> {
        let mut v = vec![s.seq, s.t_device_ns, s.t_host_ns, s.temperature_c.to_bits()];
        v.extend(bits(&s.acc_mps2).into_iter().chain(bits(&s.gyro_radps)));
        v.extend(bits(&s.mag_au).into_iter().chain(bits(&s.reference_q)));
        v.extend([
            u64::from(s.status_word),
            u64::from(s.flags.bits()),
            s.t_host_measured_ns,
        ]);
        v
    }

    prop_compose! {
        fn any_sample()(seq in any::<u64>(), t_device_ns in any::<u64>(), t_host_ns in any::<u64>(),
            acc in arr::<3>(), gyro in arr::<3>(), mag in arr::<3>(), q in arr::<4>(),
            temperature_c in any_f64(), status_word in any::<u32>(),
            flags in any::<u32>().prop_map(SampleFlags::from_bits_retain),
            t_host_measured_ns in any::<u64>()) -> ImuSample {
            ImuSample { seq, t_device_ns, t_host_ns, acc_mps2: acc, gyro_radps: gyro, mag_au: mag,
                reference_q: q, temperature_c, status_word, flags, t_host_measured_ns }
        }
    }

    prop_compose! {
        fn any_attitude()(seq in any::<u64>(), t in any::<[u64; 3]>(), q in arr::<4>(),
            rpy in arr::<3>(), bias in arr::<3>(), cov in arr::<6>(),
            status in any::<u32>().prop_map(AttitudeStatus::from_bits_retain),
            vibration in any::<u32>().prop_map(f32::from_bits)) -> Attitude {
            Attitude { seq, t_device_ns: t[0], t_host_read_ns: t[1], t_host_publish_ns: t[2], q,
                rpy_rad: rpy, gyro_bias_radps: bias, covariance_diag: cov, status,
                vibration_mps2: vibration }
        }
    }

    proptest! {
        #[test]
        fn imu_sample_round_trips_bit_for_bit(s in any_sample()) {
            let msgs = encode_imu(&s).unwrap();
            let back = decode_imu_sample(&msgs.sample).unwrap();
            prop_assert_eq!((back.seq, back.t_device_ns, back.t_host_ns), (s.seq, s.t_device_ns, s.t_host_ns));
            prop_assert_eq!(bits(&back.acc_mps2), bits(&s.acc_mps2));
            prop_assert_eq!(bits(&back.gyro_radps), bits(&s.gyro_radps));
            prop_assert_eq!(bits(&back.mag_au), bits(&s.mag_au));
            prop_assert_eq!(bits(&back.reference_q), bits(&s.reference_q));
            prop_assert_eq!(back.temperature_c.to_bits(), s.temperature_c.to_bits());
            prop_assert_eq!((back.status_word, back.flags), (s.status_word, s.flags));
            prop_assert_eq!(back.t_host_measured_ns, s.t_host_measured_ns);
            prop_assert_eq!(msgs.reference.is_some(), s.has(SampleFlags::REFERENCE));
            prop_assert_eq!(msgs.mag.is_some(), s.has(SampleFlags::MAG));
        }

        #[test]
        fn attitude_round_trips_bit_for_bit(a in any_attitude()) {
            let back = decode_attitude_detail(&encode_attitude(&a).unwrap().detail).unwrap();
            prop_assert_eq!((back.seq, back.t_device_ns, back.t_host_read_ns, back.t_host_publish_ns),
                (a.seq, a.t_device_ns, a.t_host_read_ns, a.t_host_publish_ns));
            prop_assert_eq!(bits(&back.q), bits(&a.q));
            prop_assert_eq!(bits(&back.rpy_rad), bits(&a.rpy_rad));
            prop_assert_eq!(bits(&back.gyro_bias_radps), bits(&a.gyro_bias_radps));
            prop_assert_eq!(bits(&back.covariance_diag), bits(&a.covariance_diag));
            prop_assert_eq!((back.status, back.vibration_mps2.to_bits()), (a.status, a.vibration_mps2.to_bits()));
        }

        #[test]
        fn health_round_trips_exactly(c in any::<[u64; 20]>(), role in any::<u32>(), pid in any::<u32>(), fin in 0u32..2,
            filter_status in any::<u32>().prop_map(AttitudeStatus::from_bits_retain),
            clock in proptest::option::of((1u64..3, any::<i64>(), any::<i64>(), any::<[u64; 4]>()))) {
            let (clock_sync, skew, offset, k) = clock.unwrap_or((0, 0, 0, [0; 4]));
            let h = Health { t_host_ns: c[0], role, pid, samples_in: c[1], samples_out: c[2], gaps: c[3],
                lost_samples: c[4], rejected: c[5], frames: c[6], checksum_errors: c[7], resyncs: c[8],
                overruns: c[9], reconnects: c[10], resets: c[11], time_jumps: c[18], latency_p50_ns: c[12],
                latency_p99_ns: c[13], latency_max_ns: c[14], cpu_time_ns: c[15], rss_bytes: c[16],
                queue_depth: c[17], final_report: fin, filter_status, clock_sync,
                clock_skew_ppb: skew, clock_offset_ns: offset, clock_jitter_p50_ns: k[0],
                clock_jitter_p99_ns: k[1], clock_restarts: k[2], clock_unsynced_out: k[3],
                auth_rejected: c[19] };
            prop_assert_eq!(decode_health(&encode_health(&h, None, "host").unwrap()).unwrap(), h);
        }

        #[test]
        fn the_hand_decoder_of_samples_takes_what_the_writer_writes_and_agrees_with_serde(
            s in any_sample(),
            frame in "[a-z_]{0,12}|\\PC{0,5}",
            flip in proptest::option::of((0usize..200, 1u8..=255)),
            cut in proptest::option::of(0usize..200),
            extra in proptest::collection::vec(any::<u8>(), 0..3),
        ) {
            let msg = ImuSampleMsg { header: Header::new(s.t_device_ns, &frame), sample: s };
            let mut bytes = encode("attitude_msgs/msg/ImuSample", &msg).unwrap();
            // What the writer writes is taken by the fast path.
            prop_assert!(decode_imu_sample_by_hand(&encode_imu(&s).unwrap().sample).is_some());
            prop_assert!(decode_imu_sample_by_hand(&bytes).is_some());
            if let Some((at, x)) = flip {
                let n = bytes.len();
                bytes[at % n] ^= x;
            }
            if let Some(n) = cut {
                bytes.truncate(n);
            }
            bytes.extend_from_slice(&extra);
            // Wherever the fast path answers, it answers as serde does, to the bit.
            if let Some(fast) = decode_imu_sample_by_hand(&bytes) {
                let slow = decode_imu_sample_with_serde(&bytes);
                prop_assert!(slow.is_ok(), "serde refuses what the fast path took: {:?}", slow);
                let slow = slow.unwrap();
                prop_assert_eq!(sample_bits(&fast), sample_bits(&slow));
            }
        }

        #[test]
        fn a_sample_recorded_before_the_measurement_time_existed_decodes_with_it_unknown(
            s in any_sample(),
        ) {
            // Such a message is today's without its last field, which is 8-byte aligned.
            let mut old = encode_imu(&s).unwrap().sample;
            old.truncate(old.len() - 8);
            let expected = ImuSample { t_host_measured_ns: 0, ..s };
            let fast = decode_imu_sample_by_hand(&old);
            prop_assert!(fast.is_some());
            prop_assert_eq!(sample_bits(&fast.unwrap()), sample_bits(&expected));
            let slow = decode_imu_sample_with_serde(&old).unwrap();
            prop_assert_eq!(sample_bits(&slow), sample_bits(&expected));
        }

        #[test]
        fn decoders_never_panic_on_garbage(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = decode_imu_sample(&bytes);
            let _ = decode_attitude_detail(&bytes);
            let _ = decode_health(&bytes);
            let _ = decode_imu(&bytes);
        }

        #[test]
        fn stamps_split_any_ns_without_panicking(ns in any::<u64>()) {
            let t = Time::from_ns(ns);
            prop_assert!(t.nanosec < 1_000_000_000);
            if ns < (i32::MAX as u64 + 1) * 1_000_000_000 {
                prop_assert_eq!(t.to_ns(), ns);
            }
        }
    }

    #[test]
    fn imu_message_is_324_bytes_with_rep145_orientation_flag() {
        let s = ImuSample {
            flags: SampleFlags::ACC | SampleFlags::GYRO,
            t_device_ns: 1_700_000_000_123_456_789,
            ..ImuSample::default()
        };
        let bytes = encode_imu(&s).unwrap().imu;
        assert_eq!(bytes.len(), 324);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        let m = decode_imu(&bytes).unwrap();
        assert_eq!(m.header.frame_id.0, "imu_link");
        assert_eq!(
            m.header.stamp,
            Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            }
        );
        assert_eq!(m.orientation_covariance[0], -1.0);
        assert_eq!(m.angular_velocity_covariance, [0.0; 9]);
    }

    #[test]
    fn missing_gyro_is_flagged_not_provided() {
        let s = ImuSample {
            flags: SampleFlags::ACC,
            ..ImuSample::default()
        };
        let m = decode_imu(&encode_imu(&s).unwrap().imu).unwrap();
        assert_eq!(m.angular_velocity_covariance[0], -1.0);
        assert_eq!(m.linear_acceleration_covariance[0], 0.0);
    }

    #[test]
    fn health_is_warn_only_when_gaps_or_checksum_errors_grew() {
        let level_of = |bytes: &[u8]| {
            let m: DiagnosticArrayMsg = cdr::deserialize(bytes).unwrap();
            (m.status[0].level, m.status[0].name.0.clone())
        };
        let mut a = Health::new(ProcessRole::ImuReader);
        a.gaps = 2;
        let mut b = a;
        b.samples_in = 10;
        assert_eq!(
            level_of(&encode_health(&b, Some(&a), "h").unwrap()),
            (level::OK, "attitude/imu-reader".to_owned())
        );
        b.checksum_errors = 1;
        assert_eq!(
            level_of(&encode_health(&b, Some(&a), "h").unwrap()).0,
            level::WARN
        );
        assert_eq!(
            level_of(&encode_health(&a, None, "h").unwrap()).0,
            level::WARN
        );
    }

    #[test]
    fn a_huge_string_length_is_an_error_not_an_allocation() {
        let mut bytes = encode_imu(&ImuSample::default()).unwrap().sample;
        // header.frame_id length sits after the 4-byte encapsulation and the 8-byte stamp.
        bytes[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_imu_sample(&bytes).is_err());
    }
}
