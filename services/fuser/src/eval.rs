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

/// Most cumulative sums a [`RunningStat`] keeps for its halves.
const MAX_CHECKPOINTS: usize = 2048;

/// [`ErrorStats`] of a series seen one error at a time, in constant memory: running sums for
/// the RMSE and the maximum (exact), and cumulative sums every `block` errors for the two
/// halves. Up to 2048 errors the halves are exact; beyond, `block` doubles whenever 2048
/// checkpoints are full, and the halves split at the checkpoint nearest the middle: the first
/// half then holds the first n/2 errors give or take n/4096 (0.025 % of the series).
#[derive(Debug, Clone)]
pub struct RunningStat {
    count: u64,
    sum_sq: f64,
    max_abs: f64,
    block: u64,
    /// `checkpoints[i]`: the sum of squares of the first `(i + 1) * block` errors.
    checkpoints: Vec<f64>,
}

impl Default for RunningStat {
    fn default() -> Self {
        Self {
            count: 0,
            sum_sq: 0.0,
            max_abs: 0.0,
            block: 1,
            checkpoints: Vec::new(),
        }
    }
}

impl RunningStat {
    /// Adds one error, rad (any sign).
    pub fn push(&mut self, e: f64) {
        self.sum_sq += e * e;
        self.max_abs = self.max_abs.max(e.abs());
        self.count += 1;
        if self.count.is_multiple_of(self.block) {
            self.checkpoints.push(self.sum_sq);
            if self.checkpoints.len() >= MAX_CHECKPOINTS {
                self.checkpoints = self
                    .checkpoints
                    .iter()
                    .skip(1)
                    .step_by(2)
                    .copied()
                    .collect();
                self.block *= 2;
            }
        }
    }

    /// The statistics so far, in degrees.
    pub fn stats(&self) -> ErrorStats {
        let rms = |sum: f64, n: u64| {
            if n == 0 {
                0.0
            } else {
                (sum.max(0.0) / n as f64).sqrt().to_degrees()
            }
        };
        let mid = self.count / 2;
        let k = ((mid + self.block / 2) / self.block).min(self.checkpoints.len() as u64);
        let first_n = k * self.block;
        let first_sum = match k {
            0 => 0.0,
            k => self.checkpoints[k as usize - 1],
        };
        ErrorStats {
            rmse_deg: rms(self.sum_sq, self.count),
            max_deg: self.max_abs.to_degrees(),
            first_half_rmse_deg: rms(first_sum, first_n),
            second_half_rmse_deg: rms(self.sum_sq - first_sum, self.count - first_n),
            count: self.count,
        }
    }

    /// Errors seen.
    pub fn count(&self) -> u64 {
        self.count
    }
}

/// [`ErrorSeries`] in constant memory: the errors of one solution, seen one at a time, as
/// [`RunningStat`]s, and (with a window) the statistics per window of device time.
#[derive(Debug, Clone, Default)]
pub struct RunningErrors {
    roll: RunningStat,
    pitch: RunningStat,
    yaw: RunningStat,
    inclination: RunningStat,
    windows: Option<Box<Windows>>,
}

/// The per-window part of [`RunningErrors`].
#[derive(Debug, Clone)]
struct Windows {
    width_ns: f64,
    t0: Option<u64>,
    /// The open window: its index and its errors.
    open: Option<(u64, RunningErrors)>,
    closed: Vec<WindowErrors>,
}

impl RunningErrors {
    /// Errors over the whole series only.
    pub fn new() -> Self {
        Self::default()
    }

    /// Errors over the whole series and per window of `window_s` seconds of device time from
    /// the first error on (a window starts whenever the window index changes, as
    /// [`ErrorSeries::windows`] splits).
    pub fn with_windows(window_s: f64) -> Self {
        Self {
            windows: Some(Box::new(Windows {
                width_ns: (window_s * 1e9).max(1.0),
                t0: None,
                open: None,
                closed: Vec::new(),
            })),
            ..Self::default()
        }
    }

    /// Adds the error at device time `t_device_ns` of estimate `est_rpy` (rad) against
    /// reference `reference_q`, as [`ErrorSeries::push_rpy`].
    pub fn push_rpy(&mut self, t_device_ns: u64, est_rpy: V3, reference_q: Quat) {
        let truth = rpy_from_quat(reference_q);
        let e = [
            wrap_pi(est_rpy[0] - truth[0]),
            wrap_pi(est_rpy[1] - truth[1]),
            wrap_pi(est_rpy[2] - truth[2]),
            inclination_between(shared::frames::quat_from_rpy(est_rpy), reference_q),
        ];
        self.push_errors(t_device_ns, e);
    }

    fn push_errors(&mut self, t_device_ns: u64, e: [f64; 4]) {
        self.roll.push(e[0]);
        self.pitch.push(e[1]);
        self.yaw.push(e[2]);
        self.inclination.push(e[3]);
        if let Some(w) = self.windows.as_mut() {
            let t0 = *w.t0.get_or_insert(t_device_ns);
            let index = (t_device_ns.saturating_sub(t0) as f64 / w.width_ns).floor() as u64;
            if w.open.as_ref().is_some_and(|(i, _)| *i != index) {
                if let Some((i, errors)) = w.open.take() {
                    w.closed.push(WindowErrors {
                        start_s: i as f64 * w.width_ns * 1e-9,
                        errors: errors.stats(),
                    });
                }
            }
            w.open
                .get_or_insert_with(|| (index, RunningErrors::new()))
                .1
                .push_errors(t_device_ns, e);
        }
    }

    /// The statistics so far.
    pub fn stats(&self) -> AttitudeErrors {
        AttitudeErrors {
            roll: self.roll.stats(),
            pitch: self.pitch.stats(),
            yaw: self.yaw.stats(),
            inclination: self.inclination.stats(),
        }
    }

    /// The statistics per window (empty without windows).
    pub fn windows(&self) -> Vec<WindowErrors> {
        let Some(w) = self.windows.as_ref() else {
            return Vec::new();
        };
        let mut out = w.closed.clone();
        if let Some((i, errors)) = &w.open {
            out.push(WindowErrors {
                start_s: *i as f64 * w.width_ns * 1e-9,
                errors: errors.stats(),
            });
        }
        out
    }

    /// Errors seen.
    pub fn len(&self) -> usize {
        self.roll.count() as usize
    }

    /// Whether nothing was seen.
    pub fn is_empty(&self) -> bool {
        self.roll.count() == 0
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

    #[test]
    fn running_errors_give_the_series_statistics_exactly_while_short_and_closely_when_long() {
        for n in [0usize, 1, 7, 2047, 2048, 100_000] {
            let mut series = ErrorSeries::default();
            let mut running = RunningErrors::with_windows(0.5);
            for i in 0..n {
                let t = i as u64 * 1_000_000;
                let rpy = [
                    0.01 * (i as f64 * 0.37).sin(),
                    0.002 * i as f64 / n as f64,
                    0.0,
                ];
                let q = shared::frames::quat_from_rpy([0.0, 0.0, 0.001]);
                series.push_rpy(t, rpy, q);
                running.push_rpy(t, rpy, q);
            }
            let (a, b) = (series.stats(), running.stats());
            let close = |x: f64, y: f64, tol: f64| (x - y).abs() <= tol * x.abs().max(1e-12);
            for (x, y) in [
                (a.roll, b.roll),
                (a.pitch, b.pitch),
                (a.inclination, b.inclination),
            ] {
                assert_eq!(x.count, y.count);
                assert_eq!(x.max_deg, y.max_deg);
                assert!(close(x.rmse_deg, y.rmse_deg, 1e-9), "{n}: {x:?} {y:?}");
                let tol = if n <= 2048 { 1e-9 } else { 1e-3 };
                assert!(
                    close(x.first_half_rmse_deg, y.first_half_rmse_deg, tol),
                    "{n}: {x:?} {y:?}"
                );
                assert!(
                    close(x.second_half_rmse_deg, y.second_half_rmse_deg, tol),
                    "{n}: {x:?} {y:?}"
                );
            }
            let (wa, wb) = (series.windows(0.5), running.windows());
            assert_eq!(wa.len(), wb.len());
            for (x, y) in wa.iter().zip(&wb) {
                assert_eq!(x.start_s, y.start_s);
                assert!(close(x.errors.roll.rmse_deg, y.errors.roll.rmse_deg, 1e-9));
            }
        }
    }
}
