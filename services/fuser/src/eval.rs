//! Attitude errors against a reference orientation, in degrees for people.
//!
//! Roll and pitch errors are wrapped differences of the Z-Y′-X″ angles; the inclination error is
//! the angle between the true and the estimated vertical (meaningful at any yaw); yaw is reported
//! too but is only meaningful where the estimator observes heading.

use serde::Serialize;
use shared::frames::{inclination_between, rpy_from_quat, wrap_pi, Quat, V3};

/// RMSE and maximum of one error series, plus the RMSE of each half (a drift check).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square, degrees.
    pub rmse_deg: f64,
    /// Largest absolute error, degrees.
    pub max_deg: f64,
    /// RMSE of the first half of the series, degrees.
    pub first_half_rmse_deg: f64,
    /// RMSE of the second half, degrees.
    pub second_half_rmse_deg: f64,
    /// Number of errors.
    pub count: u64,
}

impl ErrorStats {
    /// Statistics of `errors_rad` (any sign).
    pub fn from_rad(errors_rad: &[f64]) -> Self {
        let rms = |v: &[f64]| {
            if v.is_empty() {
                0.0
            } else {
                (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
            }
        };
        let half = errors_rad.len() / 2;
        Self {
            rmse_deg: rms(errors_rad).to_degrees(),
            max_deg: errors_rad
                .iter()
                .fold(0.0f64, |m, e| m.max(e.abs()))
                .to_degrees(),
            first_half_rmse_deg: rms(&errors_rad[..half]).to_degrees(),
            second_half_rmse_deg: rms(&errors_rad[half..]).to_degrees(),
            count: errors_rad.len() as u64,
        }
    }
}

/// Errors of one solution.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AttitudeErrors {
    /// Roll error.
    pub roll: ErrorStats,
    /// Pitch error.
    pub pitch: ErrorStats,
    /// Yaw error (only meaningful where heading is observed).
    pub yaw: ErrorStats,
    /// Angle between true and estimated vertical.
    pub inclination: ErrorStats,
}

/// Errors of one solution over one window of time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WindowErrors {
    /// Start of the window, s of device time since the first error.
    pub start_s: f64,
    /// The errors in it.
    pub errors: AttitudeErrors,
}

/// Accumulates per-sample errors of one solution against the reference.
#[derive(Debug, Clone, Default)]
pub struct ErrorSeries {
    t_device_ns: Vec<u64>,
    roll: Vec<f64>,
    pitch: Vec<f64>,
    yaw: Vec<f64>,
    inclination: Vec<f64>,
}

impl ErrorSeries {
    /// Adds the error at device time `t_device_ns` of estimate `est_rpy` (rad) against reference
    /// `reference_q`.
    pub fn push_rpy(&mut self, t_device_ns: u64, est_rpy: V3, reference_q: Quat) {
        self.t_device_ns.push(t_device_ns);
        let truth = rpy_from_quat(reference_q);
        self.roll.push(wrap_pi(est_rpy[0] - truth[0]));
        self.pitch.push(wrap_pi(est_rpy[1] - truth[1]));
        self.yaw.push(wrap_pi(est_rpy[2] - truth[2]));
        self.inclination.push(inclination_between(
            shared::frames::quat_from_rpy(est_rpy),
            reference_q,
        ));
    }

    /// The statistics so far.
    pub fn stats(&self) -> AttitudeErrors {
        AttitudeErrors {
            roll: ErrorStats::from_rad(&self.roll),
            pitch: ErrorStats::from_rad(&self.pitch),
            yaw: ErrorStats::from_rad(&self.yaw),
            inclination: ErrorStats::from_rad(&self.inclination),
        }
    }

    /// Statistics per window of `window_s` seconds of device time (windows without errors are
    /// left out), from the first error on.
    pub fn windows(&self, window_s: f64) -> Vec<WindowErrors> {
        let Some(&t0) = self.t_device_ns.first() else {
            return Vec::new();
        };
        let width_ns = (window_s * 1e9).max(1.0);
        let index_of = |t: u64| (t.saturating_sub(t0) as f64 / width_ns).floor() as u64;
        let mut out = Vec::new();
        let mut start = 0;
        while start < self.len() {
            let w = index_of(self.t_device_ns[start]);
            let mut end = start + 1;
            while end < self.len() && index_of(self.t_device_ns[end]) == w {
                end += 1;
            }
            out.push(WindowErrors {
                start_s: w as f64 * width_ns * 1e-9,
                errors: AttitudeErrors {
                    roll: ErrorStats::from_rad(&self.roll[start..end]),
                    pitch: ErrorStats::from_rad(&self.pitch[start..end]),
                    yaw: ErrorStats::from_rad(&self.yaw[start..end]),
                    inclination: ErrorStats::from_rad(&self.inclination[start..end]),
                },
            });
            start = end;
        }
        out
    }

    /// Device times of the errors, ns.
    pub fn times_ns(&self) -> &[u64] {
        &self.t_device_ns
    }

    /// The signed roll errors, rad (estimate − reference, wrapped).
    pub fn roll_rad(&self) -> &[f64] {
        &self.roll
    }

    /// The signed pitch errors, rad.
    pub fn pitch_rad(&self) -> &[f64] {
        &self.pitch
    }

    /// The signed yaw errors, rad.
    pub fn yaw_rad(&self) -> &[f64] {
        &self.yaw
    }

    /// The inclination errors, rad (≥ 0).
    pub fn inclination_rad(&self) -> &[f64] {
        &self.inclination
    }

    /// Number of errors accumulated.
    pub fn len(&self) -> usize {
        self.roll.len()
    }

    /// Whether nothing was accumulated.
    pub fn is_empty(&self) -> bool {
        self.roll.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmse_of_a_constant_error_is_that_error() {
        let s = ErrorStats::from_rad(&[0.01; 10]);
        assert!((s.rmse_deg - 0.01f64.to_degrees()).abs() < 1e-12);
        assert!((s.first_half_rmse_deg - s.second_half_rmse_deg).abs() < 1e-12);
    }

    #[test]
    fn yaw_error_wraps_across_plus_minus_180() {
        let mut e = ErrorSeries::default();
        e.push_rpy(
            0,
            [0.0, 0.0, 3.1],
            shared::frames::quat_from_rpy([0.0, 0.0, -3.1]),
        );
        let yaw = e.stats().yaw.rmse_deg;
        assert!(
            (yaw - (2.0 * std::f64::consts::PI - 6.2).to_degrees()).abs() < 1e-9,
            "{yaw}"
        );
    }

    #[test]
    fn windows_split_by_device_time_and_skip_empty_ones() {
        let mut e = ErrorSeries::default();
        let level = shared::frames::quat_from_rpy([0.0; 3]);
        // 1 s of 0.01 rad roll error, nothing for 1 s, then 1 s of 0.02 rad.
        for k in 0..10u64 {
            e.push_rpy(5_000_000_000 + k * 100_000_000, [0.01, 0.0, 0.0], level);
        }
        for k in 0..10u64 {
            e.push_rpy(7_000_000_000 + k * 100_000_000, [0.02, 0.0, 0.0], level);
        }
        let w = e.windows(1.0);
        assert_eq!(w.len(), 2, "{w:?}");
        assert_eq!((w[0].start_s, w[1].start_s), (0.0, 2.0));
        assert_eq!(w[1].errors.roll.count, 10);
        assert!((w[1].errors.roll.rmse_deg - 0.02f64.to_degrees()).abs() < 1e-9);
        assert_eq!(e.times_ns().len(), 20);
    }
}
