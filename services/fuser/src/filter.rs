//! The `Filter` trait the runner drives, and the filters behind it.
//!
//! A filter turns each [`ImuSample`] into one [`Attitude`]: it takes `dt` from `t_device_ns`
//! (never the host clock, so a replay is deterministic), rejects non-finite input at the door,
//! and resets and flags a diverged state; it never panics and never emits NaN.
//!
//! ```
//! use fuser::filter::{Filter, FilterConfig};
//! use shared::{ImuSample, SampleFlags};
//! let mut f = FilterConfig::default().build().unwrap();
//! let mut s = ImuSample::default();
//! s.acc_mps2 = [0.0, 0.0, 9.80665];
//! s.flags = SampleFlags::ACC | SampleFlags::GYRO;
//! let a = f.step(&s);
//! assert!(a.rpy_rad.iter().all(|v| v.abs() < 1e-12));
//! ```

use crate::paper;
use serde::{Deserialize, Serialize};
use shared::frames::{body_to_paper, paper_euler_to_rpy, paper_to_body, quat_from_rpy, wrap_pi};
use shared::{Attitude, AttitudeStatus, ImuSample, SampleFlags};

/// One estimator, stepped once per sample.
pub trait Filter: Send {
    /// The filter's configuration name (e.g. `paper`).
    fn name(&self) -> &'static str;
    /// Consumes one sample and returns the estimate after it (`seq` and times copied from the
    /// sample; `t_host_publish_ns` is left 0 for the runner to stamp).
    fn step(&mut self, sample: &ImuSample) -> Attitude;
    /// Forgets everything, as if no sample had been seen.
    fn reset(&mut self);
    /// Counters since creation.
    fn counters(&self) -> FilterCounters;
}

/// What a filter has had to do besides filtering.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FilterCounters {
    /// Samples rejected at the door (non-finite values, no gyro).
    pub rejected: u64,
    /// Resets after divergence.
    pub resets: u64,
    /// Steps whose `dt` exceeded the maximum and was clamped.
    pub gaps: u64,
}

/// Which filter to run, with its parameters (`[fuser]` in the TOML file: `filter = "paper"`
/// and a `[fuser.paper]` table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Filter name: `paper` (the only one so far).
    pub filter: FilterKind,
    /// Parameters of the `paper` filter.
    pub paper: paper::Params,
}

/// The filters there are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// The paper's 6-state Euler-angle Kalman filter, as written.
    #[default]
    Paper,
}

impl FilterKind {
    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            FilterKind::Paper => "paper",
        }
    }

    /// Whether the filter has a heading reference (a magnetometer): only then is its yaw an
    /// estimate rather than an integral of the gyro that drifts.
    pub fn observes_heading(self) -> bool {
        match self {
            FilterKind::Paper => false,
        }
    }
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            filter: FilterKind::Paper,
            paper: paper::Params::default(),
        }
    }
}

impl FilterConfig {
    /// Validates the parameters and builds the filter.
    pub fn build(&self) -> Result<Box<dyn Filter>, String> {
        match self.filter {
            FilterKind::Paper => Ok(Box::new(PaperFilter::new(self.paper)?)),
        }
    }
}

/// The paper's filter behind the [`Filter`] trait: timing, input checks, divergence handling and
/// the mapping to and from the paper's axes.
#[derive(Debug, Clone)]
pub struct PaperFilter {
    params: paper::Params,
    coeffs: paper::Coeffs,
    state: paper::State,
    last_t_device_ns: Option<u64>,
    counters: FilterCounters,
}

impl PaperFilter {
    /// A filter in its initial state.
    pub fn new(params: paper::Params) -> Result<Self, String> {
        params.validate()?;
        Ok(Self {
            coeffs: paper::Coeffs::new(&params),
            state: paper::State::initial(&params),
            params,
            last_t_device_ns: None,
            counters: FilterCounters::default(),
        })
    }

    /// The current state (paper axes).
    pub fn state(&self) -> &paper::State {
        &self.state
    }

    /// Replaces the state (hand-over between runs).
    pub fn set_state(&mut self, state: paper::State, last_t_device_ns: Option<u64>) {
        self.state = state;
        self.last_t_device_ns = last_t_device_ns;
    }

    fn output(&self, sample: &ImuSample, status: u32) -> Attitude {
        let [th, ph, ga] = self.state.angles();
        let rpy_raw = paper_euler_to_rpy([th, ph, ga]);
        let rpy = [wrap_pi(rpy_raw[0]), rpy_raw[1], wrap_pi(rpy_raw[2])];
        let mut covariance_diag = [0.0; 6];
        for (i, c) in covariance_diag.iter_mut().enumerate() {
            *c = self.state.p[(i, i)];
        }
        Attitude {
            seq: sample.seq,
            t_device_ns: sample.t_device_ns,
            t_host_read_ns: sample.t_host_ns,
            t_host_publish_ns: 0,
            q: quat_from_rpy(rpy),
            rpy_rad: rpy,
            gyro_bias_radps: paper_to_body(self.state.bias()),
            covariance_diag,
            status,
            reserved: 0,
        }
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Filter for PaperFilter {
    fn name(&self) -> &'static str {
        "paper"
    }

    fn step(&mut self, sample: &ImuSample) -> Attitude {
        let acc_ok = sample.has(SampleFlags::ACC) && finite(&sample.acc_mps2);
        let gyro_ok = sample.has(SampleFlags::GYRO) && finite(&sample.gyro_radps);
        let acc_bad = sample.has(SampleFlags::ACC) && !acc_ok;
        if !gyro_ok || acc_bad {
            self.counters.rejected += 1;
            return self.output(sample, AttitudeStatus::REJECTED_INPUT);
        }
        let mut status = 0;
        match self.last_t_device_ns {
            None => status |= AttitudeStatus::INITIALISED,
            Some(last) if sample.t_device_ns <= last => {
                status |= AttitudeStatus::TIME_NOT_ADVANCING
            }
            Some(last) => {
                let mut dt = (sample.t_device_ns - last) as f64 * 1e-9;
                if dt > self.params.max_dt_s {
                    dt = self.params.max_dt_s;
                    status |= AttitudeStatus::GAP;
                    self.counters.gaps += 1;
                }
                let gyro = body_to_paper(sample.gyro_radps);
                self.state = paper::predict(&self.params, &self.coeffs, &self.state, gyro, dt);
            }
        }
        if status & AttitudeStatus::TIME_NOT_ADVANCING == 0 {
            self.last_t_device_ns = Some(sample.t_device_ns);
        }
        let acc = sample.acc_mps2;
        let norm2 = acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2];
        let (lo, hi) = self.coeffs.acc_norm2_bounds;
        if acc_ok && norm2 >= lo && norm2 <= hi && norm2 > 0.0 {
            let (next, innovation) =
                paper::update_acc(&self.params, &self.coeffs, &self.state, body_to_paper(acc));
            self.state = next;
            if innovation.is_none() {
                status |= AttitudeStatus::NO_ACC_UPDATE;
            }
        } else {
            status |= AttitudeStatus::NO_ACC_UPDATE;
        }
        if !self.state.is_healthy(&self.params) {
            self.state = paper::State::initial(&self.params);
            self.counters.resets += 1;
            status |= AttitudeStatus::RESET;
        }
        self.output(sample, status)
    }

    fn reset(&mut self) {
        self.state = paper::State::initial(&self.params);
        self.last_t_device_ns = None;
    }

    fn counters(&self) -> FilterCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level_sample(seq: u64, t_ns: u64) -> ImuSample {
        ImuSample {
            seq,
            t_device_ns: t_ns,
            acc_mps2: [0.0, 0.0, 9.80665],
            flags: SampleFlags::ACC | SampleFlags::GYRO,
            ..ImuSample::default()
        }
    }

    #[test]
    fn rejects_nan_gyro_and_counts_it() {
        let mut f = FilterConfig::default().build().unwrap();
        let mut s = level_sample(0, 0);
        s.gyro_radps[1] = f64::NAN;
        let a = f.step(&s);
        assert_ne!(a.status & AttitudeStatus::REJECTED_INPUT, 0);
        assert!(a.q.iter().all(|v| v.is_finite()));
        assert_eq!(f.counters().rejected, 1);
    }

    #[test]
    fn rejects_infinite_acc_and_keeps_the_state() {
        let mut f = FilterConfig::default().build().unwrap();
        let before = f.step(&level_sample(0, 0));
        let mut s = level_sample(1, 10_000_000);
        s.acc_mps2[0] = f64::INFINITY;
        let after = f.step(&s);
        assert_eq!(before.q, after.q);
        assert_eq!(f.counters().rejected, 1);
    }

    #[test]
    fn a_long_gap_is_clamped_and_flagged_not_integrated() {
        let mut f = FilterConfig::default().build().unwrap();
        let mut s = level_sample(0, 0);
        s.gyro_radps = [0.0, 0.0, 1.0];
        f.step(&s);
        s.seq = 1;
        s.t_device_ns = 3_600_000_000_000; // an hour later
        let a = f.step(&s);
        assert_ne!(a.status & AttitudeStatus::GAP, 0);
        // At most max_dt_s of 1 rad/s was integrated into yaw.
        assert!(a.rpy_rad[2].abs() <= 0.1 + 1e-9, "yaw {}", a.rpy_rad[2]);
        assert_eq!(f.counters().gaps, 1);
    }

    #[test]
    fn time_going_backwards_does_not_predict() {
        let mut f = FilterConfig::default().build().unwrap();
        let mut s = level_sample(0, 1_000_000_000);
        s.gyro_radps = [0.0, 0.0, 1.0];
        f.step(&s);
        s.t_device_ns = 500_000_000;
        let a = f.step(&s);
        assert_ne!(a.status & AttitudeStatus::TIME_NOT_ADVANCING, 0);
        assert_eq!(a.rpy_rad[2], 0.0);
    }

    #[test]
    fn no_nan_when_pitched_to_90_degrees_and_rotating() {
        let mut f = FilterConfig::default().build().unwrap();
        for k in 0..5000u64 {
            // Nose straight up (MTi pitch −90°): gravity along +x; rotating about every axis.
            let s = ImuSample {
                seq: k,
                t_device_ns: k * 10_000_000,
                acc_mps2: [9.80665, 0.0, 0.0],
                gyro_radps: [0.3, -0.2, 0.5],
                flags: SampleFlags::ACC | SampleFlags::GYRO,
                ..ImuSample::default()
            };
            let a = f.step(&s);
            assert!(
                a.q.iter()
                    .chain(&a.rpy_rad)
                    .chain(&a.covariance_diag)
                    .all(|v| v.is_finite()),
                "step {k}: {a:?}"
            );
            assert!(a.gyro_bias_radps.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn free_fall_skips_the_accelerometer_update() {
        let mut f = FilterConfig::default().build().unwrap();
        let mut s = level_sample(0, 0);
        s.acc_mps2 = [0.0; 3];
        let a = f.step(&s);
        assert_ne!(a.status & AttitudeStatus::NO_ACC_UPDATE, 0);
        assert!(a.q.iter().all(|v| v.is_finite()));
    }
}
