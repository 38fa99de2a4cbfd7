//! The pipeline's attitude as MAVLink messages, in MAVLink's frames (body FRD, world NED).
//!
//! ```
//! use mavlink_wire::outbound::{attitude_quaternion, Rates};
//! use mavlink_wire::dialect::MavMessage;
//! use shared::Attitude;
//! // Level, nose to the east (the pipeline's identity): MAVLink yaw +90°.
//! let att = Attitude { t_device_ns: 1_500_000_000, ..Attitude::default() };
//! let MavMessage::ATTITUDE_QUATERNION(m) = attitude_quaternion(&att, Rates::unknown(), att.t_device_ns) else { unreachable!() };
//! assert_eq!(m.time_boot_ms, 1500);
//! assert!((m.q1 - m.q4).abs() < 1e-7 && (m.q1 - 0.5f32.sqrt()).abs() < 1e-7);
//! ```

use crate::dialect::{
    MavAutopilot, MavEstimatorType, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, ODOMETRY_DATA, SYSTEM_TIME_DATA,
};
use shared::frames::{
    flu_to_frd, quat_flu_enu_to_frd_ned, rpy_from_quat, rpy_variances_from_world_error, V3,
};
use shared::{Attitude, AttitudeStatus};

/// Body rates for a message, FRD, rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates(pub [f32; 3]);

impl Rates {
    /// The gyro's measurement (body FLU, rad/s) in FRD.
    pub fn from_gyro_flu(gyro_radps: V3) -> Self {
        let frd = flu_to_frd(gyro_radps);
        Self([frd[0] as f32, frd[1] as f32, frd[2] as f32])
    }

    /// No measurement at hand: NaN, which MAVLink reads as "unknown".
    pub fn unknown() -> Self {
        Self([f32::NAN; 3])
    }
}

/// A time (ns) as MAVLink's `time_boot_ms` (it wraps after 49.7 days, as a u32 of ms does).
pub fn time_boot_ms(t_ns: u64) -> u32 {
    (t_ns / 1_000_000) as u32
}

/// The attitude (body FRD → NED) as f32, scalar first.
fn q_ned(att: &Attitude) -> [f32; 4] {
    let q = quat_flu_enu_to_frd_ned(att.q);
    [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32]
}

/// `ATTITUDE_QUATERNION` (#61): the attitude body FRD → NED and the body rates, stamped `t_ns`
/// (the sender's time base: `attitude-mavlink`'s `TimeBase` says which).
pub fn attitude_quaternion(att: &Attitude, rates: Rates, t_ns: u64) -> MavMessage {
    let [q1, q2, q3, q4] = q_ned(att);
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: time_boot_ms(t_ns),
        q1,
        q2,
        q3,
        q4,
        rollspeed: rates.0[0],
        pitchspeed: rates.0[1],
        yawspeed: rates.0[2],
        // No offset between the estimate's body frame and the vehicle's.
        repr_offset_q: [0.0; 4],
    })
}

/// `ATTITUDE` (#30): roll, pitch, yaw (MAVLink's: yaw from north, clockwise) and the rates,
/// stamped `t_ns`.
pub fn attitude(att: &Attitude, rates: Rates, t_ns: u64) -> MavMessage {
    let rpy = rpy_from_quat(quat_flu_enu_to_frd_ned(att.q));
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: time_boot_ms(t_ns),
        roll: rpy[0] as f32,
        pitch: rpy[1] as f32,
        yaw: rpy[2] as f32,
        rollspeed: rates.0[0],
        pitchspeed: rates.0[1],
        yawspeed: rates.0[2],
    })
}

/// Index of row `r`, column `c` (r ≤ c) in MAVLink's 21-element upper triangle of a 6×6 matrix.
fn triangle_index(r: usize, c: usize) -> usize {
    debug_assert!(r <= c && c < 6);
    // Rows before r hold 6, 5, … entries: 6r − r(r−1)/2 of them.
    6 * r - r * r.saturating_sub(1) / 2 + (c - r)
}

/// `ODOMETRY` (#331) for a flight controller that fuses external attitude: the attitude with its
/// covariance and the body rates; position and velocity unknown (NaN).
///
/// - `frame_id` `MAV_FRAME_LOCAL_FRD`, `child_frame_id` `MAV_FRAME_BODY_FRD`: the only pair
///   ArduPilot accepts, and one PX4 accepts.
/// - `pose_covariance`: NaN for the position rows, the roll, pitch and yaw variances (rad²) on
///   the diagonal from the filter's covariance (see
///   [`shared::frames::rpy_variances_from_world_error`]), zero between them.
/// - `reset_counter`: how many times the filter was reset (the estimate jumped).
/// - `estimator_type` `MAV_ESTIMATOR_TYPE_VIO`: PX4 passes VISION, VIO (and UNKNOWN) to its
///   external-vision input and drops anything else.
/// - `quality`: −1 (failed) for an estimate from a rejected sample or a reset, 0 (unknown)
///   otherwise.
/// - `time_usec`: `t_ns` in µs.
pub fn odometry(att: &Attitude, rates: Rates, reset_counter: u8, t_ns: u64) -> MavMessage {
    let var = rpy_variances_from_world_error(
        att.q,
        [
            att.covariance_diag[0],
            att.covariance_diag[1],
            att.covariance_diag[2],
        ],
    );
    let mut pose_covariance = [0.0f32; 21];
    for r in 0..3 {
        for c in r..6 {
            pose_covariance[triangle_index(r, c)] = f32::NAN;
        }
    }
    for (i, v) in var.iter().enumerate() {
        pose_covariance[triangle_index(3 + i, 3 + i)] = *v as f32;
    }
    let mut velocity_covariance = [0.0f32; 21];
    velocity_covariance[0] = f32::NAN;
    let failed = att
        .status
        .intersects(AttitudeStatus::REJECTED_INPUT | AttitudeStatus::RESET);
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: t_ns / 1000,
        frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        x: f32::NAN,
        y: f32::NAN,
        z: f32::NAN,
        q: q_ned(att),
        vx: f32::NAN,
        vy: f32::NAN,
        vz: f32::NAN,
        rollspeed: rates.0[0],
        pitchspeed: rates.0[1],
        yawspeed: rates.0[2],
        pose_covariance,
        velocity_covariance,
        reset_counter,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
        quality: if failed { -1 } else { 0 },
    })
}

/// What the heartbeat says this system is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeartbeatType {
    /// `MAV_TYPE_ONBOARD_CONTROLLER` with `MAV_AUTOPILOT_INVALID`: a companion computer beside
    /// a flight controller (the default).
    #[default]
    OnboardController,
    /// `MAV_TYPE_QUADROTOR` with `MAV_AUTOPILOT_GENERIC`: for a ground station with no flight
    /// controller on the link, which lists only vehicles (QGroundControl makes no vehicle of an
    /// onboard controller).
    Quadrotor,
}

/// `HEARTBEAT` (#0), active.
pub fn heartbeat(kind: HeartbeatType) -> MavMessage {
    let (mavtype, autopilot) = match kind {
        HeartbeatType::OnboardController => (
            MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            MavAutopilot::MAV_AUTOPILOT_INVALID,
        ),
        HeartbeatType::Quadrotor => (
            MavType::MAV_TYPE_QUADROTOR,
            MavAutopilot::MAV_AUTOPILOT_GENERIC,
        ),
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype,
        autopilot,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// 2020-01-01 00:00 UTC, Unix µs: a realtime clock before it has not been set.
const UNIX_TIME_PLAUSIBLE_US: u64 = 1_577_836_800_000_000;

/// `SYSTEM_TIME` (#2): our Unix time (`realtime_ns`, 0 when the host's clock has plainly not
/// been set: an autopilot without GPS sets its clock from this) and our time since boot
/// (`monotonic_ns`, the host's `CLOCK_MONOTONIC`). MAVLink asks a companion computer with a
/// Unix time to send it, at 1 Hz here with the heartbeat.
pub fn system_time(realtime_ns: u64, monotonic_ns: u64) -> MavMessage {
    let unix_us = realtime_ns / 1000;
    MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec: if unix_us >= UNIX_TIME_PLAUSIBLE_US {
            unix_us
        } else {
            0
        },
        time_boot_ms: time_boot_ms(monotonic_ns),
    })
}

/// Which attitudes go out: every one, or at most `hz` a second by device time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Every attitude.
    Full,
    /// At most this many per second (device time), evenly spaced.
    Hz(f64),
}

impl Default for Rate {
    fn default() -> Self {
        Self::Hz(50.0)
    }
}

/// A rate that does not parse or is out of range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad MAVLink rate {0:?}: expected `full` or a rate in Hz from 0.1 to 10000")]
pub struct RateError(pub String);

impl std::str::FromStr for Rate {
    type Err = RateError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("full") {
            return Ok(Self::Full);
        }
        let hz: f64 = s
            .trim_end_matches("Hz")
            .trim()
            .parse()
            .map_err(|_| RateError(s.to_owned()))?;
        Self::hz(hz).ok_or_else(|| RateError(s.to_owned()))
    }
}

impl Rate {
    /// `Hz(hz)` when `hz` is in range.
    pub fn hz(hz: f64) -> Option<Self> {
        (0.1..=10_000.0).contains(&hz).then_some(Self::Hz(hz))
    }
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Full => f.write_str("full"),
            Self::Hz(hz) => write!(f, "{hz}"),
        }
    }
}

/// How a rate is written in TOML: `rate = "full"` or `rate = 50` (Hz).
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
enum RateRepr {
    Hz(f64),
    Text(String),
}

impl serde::Serialize for Rate {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Full => RateRepr::Text("full".to_owned()),
            Self::Hz(hz) => RateRepr::Hz(*hz),
        }
        .serialize(s)
    }
}

impl<'de> serde::Deserialize<'de> for Rate {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match RateRepr::deserialize(d)? {
            RateRepr::Hz(hz) => Self::hz(hz).ok_or_else(|| RateError(hz.to_string())),
            RateRepr::Text(text) => text.parse(),
        }
        .map_err(serde::de::Error::custom)
    }
}

/// Picks the attitudes a [`Rate`] lets through, by device time: on a grid of the period, so
/// that 1 kHz at 50 Hz is exactly every 20th sample, and a gap restarts the grid rather than
/// sending a burst.
#[derive(Debug, Clone, Default)]
pub struct Decimator {
    next_due_ns: Option<u64>,
}

impl Decimator {
    /// Whether the attitude at `t_device_ns` goes out.
    pub fn due(&mut self, rate: Rate, t_device_ns: u64) -> bool {
        let Rate::Hz(hz) = rate else {
            return true;
        };
        let period_ns = (1e9 / hz).round() as u64;
        // Half a sample of slack, so that device-time jitter never skips a slot.
        match self.next_due_ns {
            Some(due) if t_device_ns < due => false,
            Some(due) if t_device_ns < due.saturating_add(period_ns) => {
                self.next_due_ns = Some(due + period_ns);
                true
            }
            _ => {
                self.next_due_ns = Some(t_device_ns.saturating_add(period_ns));
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::quat_from_rpy;
    const D: f64 = std::f64::consts::PI / 180.0;

    fn at(rpy_deg: [f64; 3]) -> Attitude {
        Attitude {
            q: quat_from_rpy([rpy_deg[0] * D, rpy_deg[1] * D, rpy_deg[2] * D]),
            ..Attitude::default()
        }
    }

    fn euler(msg: MavMessage) -> [f32; 3] {
        let MavMessage::ATTITUDE(a) = msg else {
            panic!("not ATTITUDE")
        };
        [a.roll, a.pitch, a.yaw]
    }

    fn close(a: [f32; 3], b_deg: [f64; 3]) -> bool {
        a.iter()
            .zip(b_deg)
            .all(|(x, y)| (f64::from(*x) - y * D).abs() < 1e-5)
    }

    #[test]
    fn known_attitudes_read_as_mavlink_defines_them() {
        // Nose up 30° (the pipeline's pitch −30°, facing north): MAVLink pitch +30°.
        assert!(close(
            euler(attitude(&at([0.0, -30.0, 90.0]), Rates::unknown(), 0)),
            [0.0, 30.0, 0.0]
        ));
        // Right side down 20°, facing north: roll +20°.
        assert!(close(
            euler(attitude(&at([20.0, 0.0, 90.0]), Rates::unknown(), 0)),
            [20.0, 0.0, 0.0]
        ));
        // Nose to the east: yaw +90°.
        assert!(close(
            euler(attitude(&at([0.0, 0.0, 0.0]), Rates::unknown(), 0)),
            [0.0, 0.0, 90.0]
        ));
    }

    #[test]
    fn rates_are_sent_in_frd() {
        // A roll to the right, a pitch up and a turn to the left (FLU: +x, −y, +z).
        let r = Rates::from_gyro_flu([0.1, -0.2, 0.3]);
        assert_eq!(r.0, [0.1, 0.2, -0.3]);
    }

    #[test]
    fn the_covariance_triangle_has_the_variances_on_its_diagonal() {
        let diag: Vec<usize> = (0..6).map(|i| triangle_index(i, i)).collect();
        assert_eq!(diag, [0, 6, 11, 15, 18, 20]);
        assert_eq!(triangle_index(0, 5), 5);
        assert_eq!(triangle_index(4, 5), 19);
        let att = Attitude {
            covariance_diag: [1e-4, 2e-4, 3e-4, 0.0, 0.0, 0.0],
            ..at([0.0, 0.0, 0.0])
        };
        let MavMessage::ODOMETRY(o) = odometry(&att, Rates::unknown(), 3, 0) else {
            panic!()
        };
        assert!(o.pose_covariance[..15].iter().all(|v| v.is_nan()));
        assert_eq!(
            [
                o.pose_covariance[15],
                o.pose_covariance[18],
                o.pose_covariance[20]
            ],
            [1e-4, 2e-4, 3e-4]
        );
        assert_eq!((o.pose_covariance[16], o.pose_covariance[19]), (0.0, 0.0));
        assert!(o.x.is_nan() && o.velocity_covariance[0].is_nan());
        assert_eq!((o.reset_counter, o.quality), (3, 0));
        assert_eq!(o.estimator_type, MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO);
    }

    #[test]
    fn fifty_hz_of_a_1_khz_stream_is_every_twentieth_sample() {
        let mut d = Decimator::default();
        let sent: Vec<u64> = (0..1000u64)
            .filter(|i| d.due(Rate::Hz(50.0), i * 1_000_000))
            .collect();
        assert_eq!(sent.len(), 50);
        assert!(sent.windows(2).all(|w| w[1] - w[0] == 20), "{sent:?}");
        let mut full = Decimator::default();
        assert!((0..10u64).all(|i| full.due(Rate::Full, i)));
    }

    #[test]
    fn a_gap_restarts_the_grid_instead_of_sending_a_burst() {
        let mut d = Decimator::default();
        let rate = Rate::Hz(10.0);
        assert!(d.due(rate, 0));
        assert!(d.due(rate, 5_000_000_000)); // 5 s later
        assert!(!d.due(rate, 5_001_000_000));
        assert!(d.due(rate, 5_100_000_000));
    }

    #[test]
    fn rates_parse_from_text_and_toml() {
        assert_eq!("full".parse::<Rate>(), Ok(Rate::Full));
        assert_eq!("25".parse::<Rate>(), Ok(Rate::Hz(25.0)));
        assert!("0".parse::<Rate>().is_err() && "fast".parse::<Rate>().is_err());
        #[derive(serde::Deserialize)]
        struct T {
            rate: Rate,
        }
        assert_eq!(
            toml::from_str::<T>("rate = 20").unwrap().rate,
            Rate::Hz(20.0)
        );
        assert_eq!(
            toml::from_str::<T>("rate = \"full\"").unwrap().rate,
            Rate::Full
        );
        assert!(toml::from_str::<T>("rate = -1").is_err());
    }
}
