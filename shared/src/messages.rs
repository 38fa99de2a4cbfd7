//! The messages that cross process boundaries.
//!
//! Every type is a fixed-size `#[repr(C)]` `Copy` value with an explicit iceoryx2 type name, so
//! that processes built separately agree on its identity, and no field points anywhere. Units are
//! in the field names: `_ns` nanoseconds, `_mps2` metres per second squared, `_radps` radians per
//! second, `_rad` radians, `_au` arbitrary units (the MTi normalises the field to 1 at the site of
//! its magnetic field mapping).
//!
//! ```
//! use shared::messages::{ImuSample, SampleFlags};
//! let mut s = ImuSample::default();
//! s.acc_mps2 = [0.0, 0.0, 9.81];
//! s.flags = SampleFlags::ACC | SampleFlags::GYRO;
//! assert!(s.has(SampleFlags::ACC) && !s.has(SampleFlags::REFERENCE));
//! ```

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// A bit set of a message: a `bitflags` type that is, on the wire, in recordings and in every
/// integer output (CSV, JSON), exactly the `u32` of its bits, as before it was a type:
/// `#[repr(C)]` around one `u32` (so iceoryx2 takes it as one), serde transparent (the plain
/// integer in every format). Bits this build does not name (a recording from a newer one) are
/// kept through every operation, `!` included, as they were in the plain `u32`. `Debug` names
/// the flags: `SampleFlags(ACC | GYRO | 0x100)`.
macro_rules! message_flags {
    (
        $(#[$outer:meta])*
        pub struct $name:ident {
            $($(#[$inner:ident $($args:tt)*])* const $flag:ident = $value:expr;)*
        }
    ) => {
        $(#[$outer])*
        #[derive(Clone, Copy, Default, PartialEq, Eq, Hash, ZeroCopySend, Serialize, Deserialize)]
        #[repr(C)]
        #[serde(transparent)]
        pub struct $name(u32);

        bitflags::bitflags! {
            impl $name: u32 {
                $($(#[$inner $($args)*])* const $flag = $value;)*
                const _ = !0;
            }
        }

        impl std::fmt::Debug for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(concat!(stringify!($name), "("))?;
                if self.is_empty() {
                    f.write_str("0x0")?;
                } else {
                    bitflags::parser::to_writer(self, &mut *f)?;
                }
                f.write_str(")")
            }
        }
    };
}

message_flags! {
    /// Validity bits of an [`ImuSample`]: a field is meaningful only when its bit is set.
    pub struct SampleFlags {
        /// `acc_mps2` holds a measurement.
        const ACC = 1 << 0;
        /// `gyro_radps` holds a measurement.
        const GYRO = 1 << 1;
        /// `mag_au` holds a measurement.
        const MAG = 1 << 2;
        /// `reference_q` holds a reference orientation (synthetic truth, the device's own
        /// estimate, or a data set's ground truth).
        const REFERENCE = 1 << 3;
        /// `temperature_c` holds a measurement.
        const TEMPERATURE = 1 << 4;
        /// `status_word` holds the device's status word.
        const STATUS = 1 << 5;
        /// `t_host_measured_ns` comes from a clock-sync fit that has not converged yet (the first
        /// seconds of a session, or after a time jump): it may be milliseconds off.
        const TIME_UNSYNCED = 1 << 6;
        /// The reference is not part of the benchmark's score for this sample: a data set's rest
        /// phase that its metric leaves out (a CSV `movement = 0` row, as BROAD marks them).
        /// `eval`, the run summary and `plot` skip it; the reference itself is kept.
        const UNSCORED = 1 << 7;
    }
}

/// One inertial sample, as read from a source and published by the imu-reader.
///
/// Frames (DESIGN.md §4): vectors are in the body frame = MTi sensor frame (x forward, y left,
/// z up); the reference quaternion is scalar-first and rotates body vectors into ENU.
///
/// This struct is the one definition of the sample's fields: the recording's
/// `attitude_msgs/msg/ImuSample` is a header followed by exactly these fields in this order
/// (serialised through serde), and a test in `recording` checks the schema text against them.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("attitude::ImuSample")]
pub struct ImuSample {
    /// Sequence number assigned once by the reader; consecutive samples differ by exactly 1.
    pub seq: u64,
    /// Sensor time in ns (MTi SampleTimeFine unwrapped; synthetic and replay supply their own).
    pub t_device_ns: u64,
    /// Host `CLOCK_MONOTONIC` time in ns when the sample was read.
    pub t_host_ns: u64,
    /// Specific force in m/s² (at rest: +g along the up axis).
    pub acc_mps2: [f64; 3],
    /// Angular rate in rad/s.
    pub gyro_radps: [f64; 3],
    /// Magnetic field in a.u.
    pub mag_au: [f64; 3],
    /// Reference orientation (w, x, y, z), body → ENU.
    pub reference_q: [f64; 4],
    /// Sensor temperature in °C.
    pub temperature_c: f64,
    /// The device's status word (Xbus StatusWord), 0 when the source has none.
    pub status_word: u32,
    /// Which fields are valid.
    pub flags: SampleFlags,
    /// When the sample was measured, host `CLOCK_MONOTONIC` ns (as `t_host_ns`): the arrival
    /// time less the transport delay, estimated online from (device time, arrival) pairs by
    /// [`crate::clock_sync::ClockSync`], less the configured constant delay of the source.
    /// [`SampleFlags::TIME_UNSYNCED`] marks samples before the fit converged. 0: unknown (a
    /// recording made before this field existed). Last, so that older recordings, which end
    /// before it, still decode.
    pub t_host_measured_ns: u64,
}

impl Default for ImuSample {
    fn default() -> Self {
        Self {
            seq: 0,
            t_device_ns: 0,
            t_host_ns: 0,
            acc_mps2: [0.0; 3],
            gyro_radps: [0.0; 3],
            mag_au: [0.0; 3],
            reference_q: [1.0, 0.0, 0.0, 0.0],
            temperature_c: 0.0,
            status_word: 0,
            flags: SampleFlags::empty(),
            t_host_measured_ns: 0,
        }
    }
}

impl ImuSample {
    /// Whether every bit of `flag` is set in `self.flags`.
    pub fn has(&self, flag: SampleFlags) -> bool {
        self.flags.contains(flag)
    }
}

message_flags! {
    /// Status bits of an [`Attitude`].
    pub struct AttitudeStatus {
        /// The input sample had a non-finite value or no gyro; the state was not changed.
        const REJECTED_INPUT = 1 << 0;
        /// The step's `dt` was longer than the nominal period by the configured factor (a gap): the
        /// prediction was clamped to the maximum step.
        const GAP = 1 << 1;
        /// The filter state had diverged (non-finite or covariance out of bounds) and was reset;
        /// or the device time jumped (forward beyond `[fuser.limits] max_gap_s`, back by more
        /// than a sample period, or standing still for longer): a new time base, the attitude
        /// kept and the timing started over from this sample.
        const RESET = 1 << 2;
        /// No accelerometer correction was applied in this step.
        const NO_ACC_UPDATE = 1 << 3;
        /// The first sample: the filter has just been initialised.
        const INITIALISED = 1 << 4;
        /// `dt` was zero or negative (time did not advance): no prediction; once the device clock
        /// has stood still for longer than `max_gap_s`, the step is taken as one sample period.
        const TIME_NOT_ADVANCING = 1 << 5;
        /// The filter has a heading reference (a magnetometer): its yaw is an estimate, not an
        /// integral of the gyro.
        const HEADING_OBSERVED = 1 << 6;
        /// The accelerometer was disturbed (vibration, linear acceleration, an impact): trusted
        /// much less than at rest, or skipped.
        const ACC_DISTURBED = 1 << 7;
        /// The magnetometer was disturbed and not used for this sample.
        const MAG_DISTURBED = 1 << 8;
        /// The sensor was at rest: the gyro was taken as a measurement of its bias.
        const AT_REST = 1 << 9;
        /// The sample source started again (its `seq` went back: a restarted imu-reader, a new
        /// device session): the filter forgot the old state and started from this sample, as on the
        /// first one (`INITIALISED` is set too).
        const NEW_SESSION = 1 << 10;
    }
}

/// One fused attitude estimate, published by the fuser for every input sample.
///
/// The recording's `attitude_msgs/msg/AttitudeDetail` carries every field in another order
/// (the one recordings were first written in); a test in `recording` checks that its schema
/// text accounts for every field here and nothing else.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("attitude::Attitude")]
pub struct Attitude {
    /// `seq` of the input sample.
    pub seq: u64,
    /// `t_device_ns` of the input sample.
    pub t_device_ns: u64,
    /// `t_host_ns` of the input sample (host monotonic ns when it was read).
    pub t_host_read_ns: u64,
    /// Host monotonic ns just before this estimate was published.
    pub t_host_publish_ns: u64,
    /// Orientation (w, x, y, z), body → ENU.
    pub q: [f64; 4],
    /// Roll, pitch, yaw (Z-Y′-X″, as the MTi's EulerAngles) in rad.
    pub rpy_rad: [f64; 3],
    /// Gyro-bias estimate in rad/s, body frame.
    pub gyro_bias_radps: [f64; 3],
    /// Variances of the attitude error about the world x, y, z axes (rad²), then of the gyro
    /// bias along body x, y, z ((rad/s)²); the same meaning for every filter (`paper`'s Euler
    /// angle variances stand for the axes they turn about near level: roll, pitch, yaw).
    pub covariance_diag: [f64; 6],
    /// What happened in the step that made this estimate.
    pub status: AttitudeStatus,
    /// The filter's accelerometer vibration measure, m/s² RMS: how far the accelerometer departs
    /// from its recent mean (0 for a filter without one).
    pub vibration_mps2: f32,
}

impl Default for Attitude {
    fn default() -> Self {
        Self {
            seq: 0,
            t_device_ns: 0,
            t_host_read_ns: 0,
            t_host_publish_ns: 0,
            q: [1.0, 0.0, 0.0, 0.0],
            rpy_rad: [0.0; 3],
            gyro_bias_radps: [0.0; 3],
            covariance_diag: [0.0; 6],
            status: AttitudeStatus::empty(),
            vibration_mps2: 0.0,
        }
    }
}

/// Which process a [`Health`] message comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ProcessRole {
    /// The imu-reader.
    ImuReader = 1,
    /// The fuser.
    Fuser = 2,
    /// The logger.
    Logger = 3,
    /// The bridge to Foxglove and Zenoh (the `attitude-bridge` binary).
    Bridge = 4,
    /// The MAVLink output (`attitude mavlink`).
    Mavlink = 5,
}

impl ProcessRole {
    /// The process's name as used in logs, node names and `/diagnostics`.
    pub fn name(self) -> &'static str {
        match self {
            ProcessRole::ImuReader => "imu-reader",
            ProcessRole::Fuser => "fuser",
            ProcessRole::Logger => "logger",
            ProcessRole::Bridge => "bridge",
            ProcessRole::Mavlink => "mavlink",
        }
    }

    /// The role a [`Health::role`] value stands for, if any.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            1 => Some(ProcessRole::ImuReader),
            2 => Some(ProcessRole::Fuser),
            3 => Some(ProcessRole::Logger),
            4 => Some(ProcessRole::Bridge),
            5 => Some(ProcessRole::Mavlink),
            _ => None,
        }
    }
}

/// Per-process counters, published about once a second and once more when the process stops.
///
/// Counters are totals since the process started.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("attitude::Health")]
pub struct Health {
    /// Host monotonic ns when this report was made.
    pub t_host_ns: u64,
    /// Which process: a [`ProcessRole`] as `u32` (shared memory must never hold an invalid enum).
    pub role: u32,
    /// OS process id.
    pub pid: u32,
    /// Samples (or messages) received from upstream (source bytes decoded into samples for the
    /// reader).
    pub samples_in: u64,
    /// Messages published (reader, fuser) or written (logger).
    pub samples_out: u64,
    /// Jumps in `seq` seen on input.
    pub gaps: u64,
    /// Samples lost in those jumps.
    pub lost_samples: u64,
    /// Inputs rejected (non-finite values, missing fields).
    pub rejected: u64,
    /// Device frames decoded (mti source), otherwise 0.
    pub frames: u64,
    /// Device frames with a bad checksum.
    pub checksum_errors: u64,
    /// Times the decoder lost and regained frame sync.
    pub resyncs: u64,
    /// Samples a publisher could not deliver to some subscriber, or a subscriber queue overflow.
    pub overruns: u64,
    /// Source reconnects: for the reader a serial port that vanished and came back; for the
    /// fuser a sample source that started again (a new session, e.g. a restarted reader).
    pub reconnects: u64,
    /// Filter resets after divergence (fuser).
    pub resets: u64,
    /// New time bases of the device clock (fuser): jumps forward beyond `max_gap_s`, back by
    /// more than a sample period, or a clock standing still for longer.
    pub time_jumps: u64,
    /// Latency percentiles over the last report interval, ns (fuser: sample read → attitude
    /// published; logger: publish → written).
    pub latency_p50_ns: u64,
    /// 99th percentile, ns.
    pub latency_p99_ns: u64,
    /// Maximum, ns.
    pub latency_max_ns: u64,
    /// User plus system CPU time of the process since it started, ns.
    pub cpu_time_ns: u64,
    /// Resident memory of the process, bytes.
    pub rss_bytes: u64,
    /// The deepest input queue a drain found during the last report interval, samples (0 for
    /// a process without an input queue: the imu-reader).
    pub queue_depth: u64,
    /// 1 in the last report of a stopping process, else 0.
    pub final_report: u32,
    /// Fuser: every [`AttitudeStatus`] bit set in an estimate of the last report interval
    /// (the filter's health); 0 for the other processes.
    pub filter_status: AttitudeStatus,
    /// The clock sync of the sample times (imu-reader): a [`ClockSyncReport`] value, 0
    /// ([`ClockSyncReport::NONE`]) for a process without one; the `clock_*` fields below are
    /// meaningful only when it is not 0.
    pub clock_sync: u64,
    /// Device clock rate minus host clock rate, parts per billion (positive: the device runs
    /// fast).
    pub clock_skew_ppb: i64,
    /// Host measurement time minus device time at the last sample, ns.
    pub clock_offset_ns: i64,
    /// Median of arrival minus estimated measurement time over the last report interval, ns.
    pub clock_jitter_p50_ns: u64,
    /// 99th percentile of the same, ns.
    pub clock_jitter_p99_ns: u64,
    /// Times the fit started over since the process started (new sessions, time jumps, delay
    /// steps; the MAVLink output: the autopilot's clock seen anew, as after its reboot).
    pub clock_restarts: u64,
    /// MAVLink output: messages sent before the autopilot's clock was known, so stamped in
    /// device time instead of the autopilot's (0 for the other processes).
    pub clock_unsynced_out: u64,
    /// MAVLink (output and the reader's source) with signing configured: frames refused for
    /// want of a valid signature (unsigned, MAVLink 1, signed with another key, replayed).
    pub auth_rejected: u64,
}

/// Values of [`Health::clock_sync`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockSyncReport;

impl ClockSyncReport {
    /// The process has no clock sync.
    pub const NONE: u64 = 0;
    /// The fit has not converged yet: measurement times may be milliseconds off.
    pub const CONVERGING: u64 = 1;
    /// The fit has converged.
    pub const CONVERGED: u64 = 2;
}

impl Health {
    /// An all-zero report for `role` from this process.
    pub fn new(role: ProcessRole) -> Self {
        Self {
            t_host_ns: 0,
            role: role as u32,
            pid: std::process::id(),
            samples_in: 0,
            samples_out: 0,
            gaps: 0,
            lost_samples: 0,
            rejected: 0,
            frames: 0,
            checksum_errors: 0,
            resyncs: 0,
            overruns: 0,
            reconnects: 0,
            resets: 0,
            time_jumps: 0,
            latency_p50_ns: 0,
            latency_p99_ns: 0,
            latency_max_ns: 0,
            cpu_time_ns: 0,
            rss_bytes: 0,
            queue_depth: 0,
            final_report: 0,
            filter_status: AttitudeStatus::empty(),
            clock_sync: ClockSyncReport::NONE,
            clock_skew_ppb: 0,
            clock_offset_ns: 0,
            clock_jitter_p50_ns: 0,
            clock_jitter_p99_ns: 0,
            clock_restarts: 0,
            clock_unsynced_out: 0,
            auth_rejected: 0,
        }
    }

    /// Stamps the report with the time and what this process costs now (CPU, memory).
    pub fn stamp(&mut self) {
        let usage = crate::usage::ProcessUsage::now();
        self.t_host_ns = crate::time::monotonic_ns();
        self.cpu_time_ns = usage.cpu_time_ns;
        self.rss_bytes = usage.rss_bytes;
    }

    /// The counters as (name, value) pairs, in a fixed order (used for `/diagnostics`).
    pub fn counters(&self) -> [(&'static str, u64); 21] {
        [
            ("samples_in", self.samples_in),
            ("samples_out", self.samples_out),
            ("gaps", self.gaps),
            ("lost_samples", self.lost_samples),
            ("rejected", self.rejected),
            ("frames", self.frames),
            ("checksum_errors", self.checksum_errors),
            ("resyncs", self.resyncs),
            ("overruns", self.overruns),
            ("reconnects", self.reconnects),
            ("resets", self.resets),
            ("latency_p50_ns", self.latency_p50_ns),
            ("latency_p99_ns", self.latency_p99_ns),
            ("latency_max_ns", self.latency_max_ns),
            ("final_report", u64::from(self.final_report)),
            ("cpu_time_ns", self.cpu_time_ns),
            ("rss_bytes", self.rss_bytes),
            ("queue_depth", self.queue_depth),
            ("filter_status", u64::from(self.filter_status.bits())),
            ("time_jumps", self.time_jumps),
            ("auth_rejected", self.auth_rejected),
        ]
    }
}

/// How one process was set up (source, filter and parameters, device identity, versions), as a
/// JSON object; published once at start with history, so that a logger started late still
/// records it as MCAP metadata.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("attitude::SessionInfo")]
pub struct SessionInfo {
    /// Which process: a [`ProcessRole`] as `u32`.
    pub role: u32,
    /// Bytes of `json` in use.
    pub len: u32,
    /// UTF-8 JSON object of string values, `len` bytes long.
    pub json: [u8; SessionInfo::CAPACITY],
}

impl SessionInfo {
    /// Room for the JSON text.
    pub const CAPACITY: usize = 8184;

    /// Packs `json`; `None` when it does not fit.
    pub fn new(role: ProcessRole, json: &str) -> Option<Self> {
        let bytes = json.as_bytes();
        if bytes.len() > Self::CAPACITY {
            return None;
        }
        let mut out = Self {
            role: role as u32,
            len: bytes.len() as u32,
            json: [0; Self::CAPACITY],
        };
        out.json[..bytes.len()].copy_from_slice(bytes);
        Some(out)
    }

    /// The JSON text; empty when `len` is out of range or the bytes are not UTF-8.
    pub fn text(&self) -> &str {
        let len = (self.len as usize).min(Self::CAPACITY);
        std::str::from_utf8(&self.json[..len]).unwrap_or("")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_sizes_are_fixed_and_8_byte_aligned() {
        assert_eq!(std::mem::size_of::<ImuSample>(), 24 + 13 * 8 + 8 + 8 + 8);
        assert_eq!(std::mem::size_of::<Attitude>() % 8, 0);
        assert_eq!(std::mem::size_of::<Health>() % 8, 0);
        assert_eq!(std::mem::align_of::<ImuSample>(), 8);
    }

    #[test]
    fn flag_bits_are_the_ones_on_the_wire_and_in_recordings() {
        let sample = [
            (SampleFlags::ACC, 1 << 0),
            (SampleFlags::GYRO, 1 << 1),
            (SampleFlags::MAG, 1 << 2),
            (SampleFlags::REFERENCE, 1 << 3),
            (SampleFlags::TEMPERATURE, 1 << 4),
            (SampleFlags::STATUS, 1 << 5),
            (SampleFlags::TIME_UNSYNCED, 1 << 6),
            (SampleFlags::UNSCORED, 1 << 7),
        ];
        for (flag, bits) in sample {
            assert_eq!(flag.bits(), bits, "{flag:?}");
        }
        // Every named flag is in the table.
        assert_eq!(SampleFlags::all().iter_names().count(), sample.len());
        let status = [
            (AttitudeStatus::REJECTED_INPUT, 1 << 0),
            (AttitudeStatus::GAP, 1 << 1),
            (AttitudeStatus::RESET, 1 << 2),
            (AttitudeStatus::NO_ACC_UPDATE, 1 << 3),
            (AttitudeStatus::INITIALISED, 1 << 4),
            (AttitudeStatus::TIME_NOT_ADVANCING, 1 << 5),
            (AttitudeStatus::HEADING_OBSERVED, 1 << 6),
            (AttitudeStatus::ACC_DISTURBED, 1 << 7),
            (AttitudeStatus::MAG_DISTURBED, 1 << 8),
            (AttitudeStatus::AT_REST, 1 << 9),
            (AttitudeStatus::NEW_SESSION, 1 << 10),
        ];
        for (flag, bits) in status {
            assert_eq!(flag.bits(), bits, "{flag:?}");
        }
        assert_eq!(AttitudeStatus::all().iter_names().count(), status.len());
        // Shared memory holds them as the `u32` they replace.
        for (size, align) in [
            (size_of::<SampleFlags>(), align_of::<SampleFlags>()),
            (size_of::<AttitudeStatus>(), align_of::<AttitudeStatus>()),
        ] {
            assert_eq!((size, align), (size_of::<u32>(), align_of::<u32>()));
        }
    }

    #[test]
    fn flags_serialise_as_the_plain_integer_and_keep_bits_this_build_does_not_name() {
        let unknown = 1 << 31 | 1 << 20;
        let flags = SampleFlags::from_bits_retain(unknown | 0b1011);
        assert_eq!(
            serde_json::to_string(&flags).unwrap(),
            (unknown | 0b1011).to_string()
        );
        let back: SampleFlags = serde_json::from_str(&(unknown | 0b1011).to_string()).unwrap();
        assert_eq!(back.bits(), unknown | 0b1011);
        let status: AttitudeStatus = serde_json::from_str(&u32::MAX.to_string()).unwrap();
        assert_eq!(status.bits(), u32::MAX);
        assert_eq!(
            serde_json::to_string(&status).unwrap(),
            u32::MAX.to_string()
        );

        let s = ImuSample {
            flags,
            ..ImuSample::default()
        };
        let tree = serde_json::to_value(s).unwrap();
        assert_eq!(tree["flags"], serde_json::json!(unknown | 0b1011));
        let back: ImuSample = serde_json::from_value(tree).unwrap();
        assert_eq!(back.flags.bits(), unknown | 0b1011);
        let a = Attitude {
            status: AttitudeStatus::from_bits_retain(unknown | 0b101),
            ..Attitude::default()
        };
        let tree = serde_json::to_value(a).unwrap();
        assert_eq!(tree["status"], serde_json::json!(unknown | 0b101));
        let back: Attitude = serde_json::from_value(tree).unwrap();
        assert_eq!(back.status.bits(), unknown | 0b101);

        // Every operation keeps them, `!` too, as the plain `u32` did.
        assert_eq!((flags & !SampleFlags::ACC).bits(), unknown | 0b1010);
        assert_eq!(flags.difference(SampleFlags::GYRO).bits(), unknown | 0b1001);
        assert_eq!((flags | SampleFlags::MAG).bits(), unknown | 0b1111);
        assert_eq!(SampleFlags::from_bits_truncate(unknown).bits(), unknown);
        assert!(flags.contains(SampleFlags::ACC | SampleFlags::REFERENCE));
        assert!(!flags.contains(SampleFlags::MAG));
        assert_eq!(
            format!("{flags:?}"),
            "SampleFlags(ACC | GYRO | REFERENCE | 0x80100000)"
        );
        assert_eq!(
            format!("{:?}", AttitudeStatus::empty()),
            "AttitudeStatus(0x0)"
        );
    }

    #[test]
    fn session_info_round_trips_text_and_refuses_what_does_not_fit() {
        let s = SessionInfo::new(ProcessRole::Fuser, "{\"filter\":\"paper\"}").unwrap();
        assert_eq!(s.text(), "{\"filter\":\"paper\"}");
        assert!(
            SessionInfo::new(ProcessRole::Fuser, &"x".repeat(SessionInfo::CAPACITY + 1)).is_none()
        );
        let mut bad = s;
        bad.len = u32::MAX;
        assert_eq!(
            bad.text().len(),
            SessionInfo::CAPACITY.min(bad.text().len())
        );
    }

    #[test]
    fn health_counters_name_every_counter_once() {
        let h = Health::new(ProcessRole::Fuser);
        let names: std::collections::BTreeSet<_> = h.counters().iter().map(|c| c.0).collect();
        assert_eq!(names.len(), h.counters().len());
    }
}
