//! The one harness every filter runs in.
//!
//! A filter is only its state and its steps (an [`Estimator`]); everything around the math
//! lives here once: `dt` from device time (never the host clock), input checks (missing,
//! non-finite or physically absurd values are rejected and counted), clamping of gaps, time that
//! does not advance, divergence detection and reset, a source that starts again (a new session),
//! counters, and the mapping of the estimate to an [`Attitude`].
//!
//! A new session is recognised from the samples alone (`seq` going back), not from the IPC
//! around them, so the offline tools that re-run a recording (`fuse`, `verify`) restart exactly
//! where the live fuser did.
//!
//! ```
//! use fuser::filter::{Filter, FilterConfig, FilterKind};
//! use shared::{ImuSample, SampleFlags};
//! let mut f = FilterConfig { filter: FilterKind::Mekf, ..Default::default() }.build().unwrap();
//! let mut s = ImuSample::default();
//! s.acc_mps2 = [0.0, 0.0, 9.80665];
//! s.flags = SampleFlags::ACC | SampleFlags::GYRO;
//! let a = f.step(&s);
//! assert!(a.rpy_rad.iter().all(|v| v.abs() < 1e-12));
//! ```

use crate::filter::{Filter, FilterCounters};
use serde::{Deserialize, Serialize};
use shared::frames::{rpy_from_quat, Quat, V3};
use shared::{Attitude, AttitudeStatus, ImuSample, SampleFlags};

/// The sensor values of one sample that passed the harness's checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Angular rate, rad/s, body frame.
    pub gyro_radps: V3,
    /// Specific force, m/s², body frame, when the sample has one.
    pub acc_mps2: Option<V3>,
    /// Magnetic field (any unit), body frame, when the sample has one.
    pub mag: Option<V3>,
}

/// What an estimator reports after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Orientation (w, x, y, z), body → ENU, unit norm.
    pub q: Quat,
    /// Roll, pitch, yaw (Z-Y′-X″), rad.
    pub rpy_rad: V3,
    /// Gyro bias, rad/s, body frame.
    pub gyro_bias_radps: V3,
    /// Variances of the attitude error about the world x, y, z axes (rad²), then of the gyro
    /// bias along body x, y, z ((rad/s)²): the one meaning of `Attitude::covariance_diag`.
    pub covariance_diag: [f64; 6],
    /// The estimator's accelerometer vibration measure, m/s² RMS (0 when it has none).
    pub vibration_mps2: f32,
}

impl Estimate {
    /// An estimate whose angles are those of `q`.
    pub fn from_quat(q: Quat, gyro_bias_radps: V3, covariance_diag: [f64; 6]) -> Self {
        Self {
            q,
            rpy_rad: rpy_from_quat(q),
            gyro_bias_radps,
            covariance_diag,
            vibration_mps2: 0.0,
        }
    }
}

/// A filter's math: its state and its steps. The [`Harness`] calls, per accepted sample,
/// [`initialise`](Estimator::initialise) on the first one (and after a reset), else
/// [`predict`](Estimator::predict) with the gyro over `dt`, then
/// [`correct`](Estimator::correct) with the other sensors.
pub trait Estimator: Send + 'static {
    /// The filter's configuration name.
    fn name(&self) -> &'static str;
    /// Longest prediction step, s: a longer `dt` (a gap in the data) is clamped to it and flagged.
    fn max_dt_s(&self) -> f64;
    /// Starts from the first sample (e.g. the inclination from the accelerometer).
    fn initialise(&mut self, input: &Input);
    /// Gyro prediction over `dt_s` seconds of device time.
    fn predict(&mut self, gyro_radps: V3, dt_s: f64);
    /// Corrections from the sample's accelerometer and magnetometer. `dt_s` is the step just
    /// predicted (0 on the first sample). Returns [`AttitudeStatus`] bits (e.g. `NO_ACC_UPDATE`).
    fn correct(&mut self, input: &Input, dt_s: f64) -> u32;
    /// The current estimate.
    fn estimate(&self) -> Estimate;
    /// Whether the state is finite and its covariance sane; an unhealthy state is reset.
    fn is_healthy(&self) -> bool;
    /// Back to the state before any sample.
    fn reset(&mut self);
}

/// Physical limits of a sample: beyond them a value is a fault, not a measurement, and the sample
/// is rejected and counted (`[fuser.limits]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputLimits {
    /// Largest plausible angular rate per axis, rad/s. Default 35 (2000 °/s is 34.9). Valid: > 0.
    pub max_gyro_radps: f64,
    /// Largest plausible specific force per axis, m/s². Default 490 (50 g). Valid: > 0.
    pub max_acc_mps2: f64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            max_gyro_radps: 35.0,
            max_acc_mps2: 50.0 * 9.80665,
        }
    }
}

impl InputLimits {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), crate::filter::ParamError> {
        crate::filter::positive("limits.max_gyro_radps", self.max_gyro_radps)?;
        crate::filter::positive("limits.max_acc_mps2", self.max_acc_mps2)
    }
}

/// An [`Estimator`] inside the checks and bookkeeping every filter shares.
#[derive(Debug, Clone)]
pub struct Harness<E> {
    estimator: E,
    limits: InputLimits,
    initialised: bool,
    last_t_device_ns: Option<u64>,
    last_seq: Option<u64>,
    counters: FilterCounters,
}

impl<E: Estimator> Harness<E> {
    /// Wraps a freshly built estimator.
    pub fn new(estimator: E, limits: InputLimits) -> Self {
        Self {
            estimator,
            limits,
            initialised: false,
            last_t_device_ns: None,
            last_seq: None,
            counters: FilterCounters::default(),
        }
    }

    /// The estimator inside (its state, for inspection and hand-over).
    pub fn estimator(&self) -> &E {
        &self.estimator
    }

    /// The estimator inside, mutably (hand-over between runs).
    pub fn estimator_mut(&mut self) -> &mut E {
        &mut self.estimator
    }

    /// The sample's values when they pass the checks, else `None`.
    fn accept(&self, sample: &ImuSample) -> Option<Input> {
        let within = |v: &V3, limit: f64| v.iter().all(|x| x.is_finite() && x.abs() <= limit);
        if !sample.has(SampleFlags::GYRO) || !within(&sample.gyro_radps, self.limits.max_gyro_radps)
        {
            return None;
        }
        let acc = if sample.has(SampleFlags::ACC) {
            if !within(&sample.acc_mps2, self.limits.max_acc_mps2) {
                return None;
            }
            Some(sample.acc_mps2)
        } else {
            None
        };
        // A bad magnetometer value only loses the heading reference for this sample.
        let mag = (sample.has(SampleFlags::MAG) && within(&sample.mag_au, f64::MAX))
            .then_some(sample.mag_au);
        Some(Input {
            gyro_radps: sample.gyro_radps,
            acc_mps2: acc,
            mag,
        })
    }

    fn output(&self, sample: &ImuSample, status: u32) -> Attitude {
        let e = self.estimator.estimate();
        Attitude {
            seq: sample.seq,
            t_device_ns: sample.t_device_ns,
            t_host_read_ns: sample.t_host_ns,
            t_host_publish_ns: 0,
            q: e.q,
            rpy_rad: e.rpy_rad,
            gyro_bias_radps: e.gyro_bias_radps,
            covariance_diag: e.covariance_diag,
            status,
            vibration_mps2: e.vibration_mps2,
        }
    }
}

impl<E: Estimator> Filter for Harness<E> {
    fn name(&self) -> &'static str {
        self.estimator.name()
    }

    fn step(&mut self, sample: &ImuSample) -> Attitude {
        // A restarted source counts from 0 again and its device clock from its own start: the
        // old state (and above all the old device time) says nothing about the new samples.
        let new_session = self.last_seq.is_some_and(|last| sample.seq < last);
        self.last_seq = Some(sample.seq);
        let mut status = 0;
        if new_session {
            self.estimator.reset();
            self.initialised = false;
            self.last_t_device_ns = None;
            self.counters.sessions += 1;
            status |= AttitudeStatus::NEW_SESSION;
        }
        let Some(input) = self.accept(sample) else {
            self.counters.rejected += 1;
            return self.output(sample, status | AttitudeStatus::REJECTED_INPUT);
        };
        let mut dt = 0.0;
        if !self.initialised {
            self.estimator.initialise(&input);
            self.initialised = true;
            status |= AttitudeStatus::INITIALISED;
        } else {
            match self.last_t_device_ns {
                Some(last) if sample.t_device_ns <= last => {
                    status |= AttitudeStatus::TIME_NOT_ADVANCING
                }
                Some(last) => {
                    dt = (sample.t_device_ns - last) as f64 * 1e-9;
                    let max_dt = self.estimator.max_dt_s();
                    if dt > max_dt {
                        dt = max_dt;
                        status |= AttitudeStatus::GAP;
                        self.counters.gaps += 1;
                    }
                    self.estimator.predict(input.gyro_radps, dt);
                }
                None => {}
            }
        }
        if status & AttitudeStatus::TIME_NOT_ADVANCING == 0 {
            self.last_t_device_ns = Some(sample.t_device_ns);
        }
        status |= self.estimator.correct(&input, dt);
        if !self.estimator.is_healthy() {
            self.estimator.reset();
            self.estimator.initialise(&input);
            self.counters.resets += 1;
            status |= AttitudeStatus::RESET;
        }
        self.output(sample, status)
    }

    fn reset(&mut self) {
        self.estimator.reset();
        self.initialised = false;
        self.last_t_device_ns = None;
        self.last_seq = None;
    }

    fn counters(&self) -> FilterCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use crate::filter::{FilterConfig, FilterKind};
    use shared::{AttitudeStatus, ImuSample, SampleFlags};

    /// `n` samples at 100 Hz from `seq` 0 and device time 0, tilted by `roll` (rad).
    fn session(n: u64, roll: f64) -> Vec<ImuSample> {
        (0..n)
            .map(|i| ImuSample {
                seq: i,
                t_device_ns: i * 10_000_000,
                gyro_radps: [0.001, -0.002, 0.0005],
                acc_mps2: [0.0, 9.80665 * roll.sin(), 9.80665 * roll.cos()],
                flags: SampleFlags::ACC | SampleFlags::GYRO,
                ..ImuSample::default()
            })
            .collect()
    }

    #[test]
    fn a_source_that_starts_again_is_a_new_session_fused_as_if_from_scratch() {
        for filter in [FilterKind::Keel, FilterKind::Mekf, FilterKind::Paper] {
            let cfg = FilterConfig {
                filter,
                ..FilterConfig::default()
            };
            let mut continued = cfg.build().unwrap();
            for s in session(500, 0.0) {
                continued.step(&s);
            }
            let mut fresh = cfg.build().unwrap();
            let second = session(300, 0.3);
            for (i, s) in second.iter().enumerate() {
                let a = continued.step(s);
                let b = fresh.step(s);
                if i == 0 {
                    assert_ne!(a.status & AttitudeStatus::NEW_SESSION, 0, "{filter:?}");
                    assert_ne!(a.status & AttitudeStatus::INITIALISED, 0, "{filter:?}");
                }
                assert_eq!(
                    a.status & AttitudeStatus::TIME_NOT_ADVANCING,
                    0,
                    "{filter:?} sample {i}"
                );
                assert_eq!(
                    a.status & !AttitudeStatus::NEW_SESSION,
                    b.status,
                    "{filter:?} sample {i}"
                );
                assert_eq!(a.q, b.q, "{filter:?} sample {i}");
            }
            assert_eq!(continued.counters().sessions, 1, "{filter:?}");
            assert_eq!(fresh.counters().sessions, 0, "{filter:?}");
        }
    }
}
