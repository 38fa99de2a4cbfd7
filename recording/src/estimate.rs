//! Attitudes known only by their estimate: what a reader makes of an `/attitude/estimate`
//! message that has no `/attitude/detail` beside it.
//!
//! A compact recording holds every attitude's published estimate (seq, quaternion, status,
//! times) at full rate, and the filter's internal state (gyro bias, covariance, vibration) only
//! in the `/attitude/detail` of some of them (10 Hz by default; BENCHMARKS.md, "Recording size",
//! says why). The reader hands both over as [`Attitude`]s, one per `seq`: the detail when it is
//! there, otherwise the estimate, whose unknown internal state is NaN and whose roll, pitch and
//! yaw are computed from the quaternion. [`has_detail`] tells the two apart: no filter publishes
//! a NaN variance (a non-finite covariance resets the filter).
//!
//! ```
//! use recording::estimate::{from_estimate, has_detail};
//! let a = from_estimate(7, [1.0, 0.0, 0.0, 0.0], shared::AttitudeStatus::empty(), [10, 11, 12]);
//! assert!(!has_detail(&a));
//! assert_eq!(a.rpy_rad, [0.0, 0.0, 0.0]);
//! assert!(has_detail(&shared::Attitude::default()));
//! ```

use shared::frames::rpy_from_quat;
use shared::{Attitude, AttitudeStatus};

/// The attitude of an estimate: its own fields exact, roll/pitch/yaw from the quaternion, the
/// internal state NaN. `times` = device, host read, host publish (ns).
pub fn from_estimate(seq: u64, q: [f64; 4], status: AttitudeStatus, times: [u64; 3]) -> Attitude {
    Attitude {
        seq,
        t_device_ns: times[0],
        t_host_read_ns: times[1],
        t_host_publish_ns: times[2],
        q,
        rpy_rad: rpy_from_quat(q),
        gyro_bias_radps: [f64::NAN; 3],
        covariance_diag: [f64::NAN; 6],
        status,
        vibration_mps2: f32::NAN,
    }
}

/// Whether `a` carries the filter's internal state (it came from an `/attitude/detail`, or
/// from the fuser itself), rather than only its estimate.
pub fn has_detail(a: &Attitude) -> bool {
    !a.covariance_diag[0].is_nan()
}

/// `recorded` with the internal state (and roll/pitch/yaw) of `full`, the same attitude
/// recomputed by the filter: what an `/attitude/detail` of it would have held. The estimate's
/// own fields (seq, quaternion, status, times) stay as recorded.
pub fn with_detail_of(recorded: &Attitude, full: &Attitude) -> Attitude {
    Attitude {
        rpy_rad: full.rpy_rad,
        gyro_bias_radps: full.gyro_bias_radps,
        covariance_diag: full.covariance_diag,
        vibration_mps2: full.vibration_mps2,
        ..*recorded
    }
}
