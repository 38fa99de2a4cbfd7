//! The one harness every filter runs in.
//!
//! A filter is only its state and its steps (an [`Estimator`]); everything around the math
//! lives here once: `dt` from device time (never the host clock), input checks (missing,
//! non-finite or physically absurd values are rejected and counted), clamping of gaps, time that
//! does not advance, divergence detection and reset, a source that starts again (a new session),
//! a device clock that jumps (a new time base), counters, and the mapping of the estimate to an
//! [`Attitude`].
//!
//! Device time is input like any other and is checked: a step forward beyond
//! `[fuser.limits] max_gap_s`, a step back by more than one sample period, or a clock that stands
//! still for longer than `max_gap_s` (counted in sample periods) is a new time base. The filter
//! keeps its attitude and bias and starts timing over from that sample, predicting it over one
//! nominal sample period (the last good step) so that the estimate never freezes; the attitude is
//! flagged `RESET` and the restart counted (`time_jumps`). Without this, one sample stamped near
//! 2⁶³ ns would make every later one "not advancing" for good.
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

use crate::calibration::SensorCalibration;
use crate::params::{positive, ParamError};
use crate::warm::WarmState;
use serde::{Deserialize, Serialize};
use shared::frames::{rpy_from_quat, Quat, STANDARD_GRAVITY_MPS2, V3};
use shared::{Attitude, AttitudeStatus, ImuSample, SampleFlags};

/// One estimator, stepped once per sample: what the runner (the service, the offline tools)
/// drives. The [`Harness`] is its one implementation, around an [`Estimator`].
pub trait Filter: Send {
    /// The filter's configuration name (e.g. `keel`).
    fn name(&self) -> &'static str;
    /// Consumes one sample and returns the estimate after it (`seq` and times copied from the
    /// sample; `t_host_publish_ns` is left 0 for the runner to stamp).
    fn step(&mut self, sample: &ImuSample) -> Attitude;
    /// Forgets everything, as if no sample had been seen.
    fn reset(&mut self);
    /// Counters since creation.
    fn counters(&self) -> FilterCounters;
    /// The state a restart can take over ([`crate::warm`]); `None` for a filter without a
    /// warm start, or before its first sample.
    fn warm_state(&self) -> Option<WarmState> {
        None
    }
    /// Starts from `state` at the first sample (it initialises the attitude; the state
    /// replaces the bias, its covariance, the magnetic reference and the vibration level).
    /// `false` when the filter has no warm start.
    fn set_warm_start(&mut self, _state: WarmState) -> bool {
        false
    }
    /// How a saved bias ages for this filter: its random walk ((rad/s)²/s) and the cold
    /// start's variance ((rad/s)²); `None` without a warm start.
    fn warm_bias_growth(&self) -> Option<(f64, f64)> {
        None
    }
}

/// What a filter has had to do besides filtering.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FilterCounters {
    /// Samples rejected at the door (non-finite or absurd values, no gyro).
    pub rejected: u64,
    /// Resets after divergence.
    pub resets: u64,
    /// Steps whose `dt` exceeded the maximum and was clamped.
    pub gaps: u64,
    /// New sessions of the source after the first (its `seq` went back): each one a restart.
    pub sessions: u64,
    /// New time bases: the device time jumped forward beyond `limits.max_gap_s`, went back by
    /// more than a sample period, or stood still for longer than `max_gap_s`.
    pub time_jumps: u64,
}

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
    fn correct(&mut self, input: &Input, dt_s: f64) -> AttitudeStatus;
    /// The current estimate.
    fn estimate(&self) -> Estimate;
    /// Whether the state is finite and its covariance sane; an unhealthy state is reset.
    fn is_healthy(&self) -> bool;
    /// Back to the state before any sample.
    fn reset(&mut self);
    /// The device clock jumped (a new time base): the attitude, the bias and the covariance
    /// stay; only what measures time between samples starts over. The harness already keeps
    /// the timing (`dt` comes from it), so an estimator whose state holds no absolute time needs
    /// nothing here: the default keeps everything.
    fn restart_time_base(&mut self) {}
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
    /// Largest forward step of the device time that is still a gap in the data, s; a longer one,
    /// a step back by more than a sample period, or a clock standing still for longer, is a new
    /// time base (the filter keeps its attitude and starts timing over). Default 2.
    /// Valid: 0.001 to 86400.
    pub max_gap_s: f64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            max_gyro_radps: 35.0,
            max_acc_mps2: 50.0 * STANDARD_GRAVITY_MPS2,
            max_gap_s: 2.0,
        }
    }
}

/// Range of `limits.max_gap_s`, s: below a millisecond every sample at a few hundred hertz would
/// be a new time base; above a day the nanoseconds are still exact in `u64`.
pub const MAX_GAP_RANGE_S: (f64, f64) = (0.001, 86_400.0);

impl InputLimits {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("limits.max_gyro_radps", self.max_gyro_radps)?;
        positive("limits.max_acc_mps2", self.max_acc_mps2)?;
        let (lo, hi) = MAX_GAP_RANGE_S;
        if !(self.max_gap_s >= lo && self.max_gap_s <= hi) {
            return Err(ParamError {
                key: "limits.max_gap_s",
                value: self.max_gap_s,
                requirement: "must be from 0.001 to 86400 (s)",
            });
        }
        Ok(())
    }

    /// `max_gap_s` in ns (exact: validated to at most a day).
    fn max_gap_ns(&self) -> u64 {
        (self.max_gap_s.clamp(MAX_GAP_RANGE_S.0, MAX_GAP_RANGE_S.1) * 1e9) as u64
    }
}

/// How one sample's device time relates to the time base.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    /// Time advanced by this much (s, clamped to the estimator's longest step when `gap`).
    Advance { dt_s: f64, gap: bool },
    /// The same time, or back by at most a sample period: a repeat. Predicted over `dt_s`: 0,
    /// or the nominal period once the clock has stood still for longer than the bound.
    NotAdvancing { dt_s: f64 },
    /// A new time base: predicted over the nominal period, s (0 before one is known).
    NewTimeBase { dt_s: f64 },
}

/// The device clock as the harness follows it.
#[derive(Debug, Clone, Copy, Default)]
struct Clock {
    /// Device time of the last sample the time base moved to.
    last_ns: Option<u64>,
    /// The last step that was neither a gap nor a jump, ns: the sample period, as far as known.
    period_ns: Option<u64>,
    /// Samples in a row whose time did not advance.
    standing: u64,
    /// The clock stood still for longer than the bound: until it advances again, each sample is
    /// taken as one nominal period after the one before.
    free_running: bool,
}

impl Clock {
    /// Classifies `t_ns` and moves the time base; `max_dt_s` is the estimator's longest step.
    fn step(&mut self, t_ns: u64, max_gap_ns: u64, max_dt_s: f64) -> Step {
        let Some(last) = self.last_ns else {
            self.last_ns = Some(t_ns);
            return Step::Advance {
                dt_s: 0.0,
                gap: false,
            };
        };
        let period = self.period_ns.unwrap_or(0);
        let nominal_s = period as f64 * 1e-9;
        if t_ns > last && t_ns - last <= max_gap_ns {
            let step_ns = t_ns - last;
            self.last_ns = Some(t_ns);
            self.standing = 0;
            self.free_running = false;
            let dt_s = step_ns as f64 * 1e-9;
            if dt_s > max_dt_s {
                return Step::Advance {
                    dt_s: max_dt_s,
                    gap: true,
                };
            }
            self.period_ns = Some(step_ns);
            return Step::Advance { dt_s, gap: false };
        }
        let repeat = t_ns <= last && last - t_ns <= period;
        if repeat && self.free_running {
            self.last_ns = Some(t_ns);
            return Step::NotAdvancing { dt_s: nominal_s };
        }
        if repeat {
            self.standing += 1;
            // Standing still for longer than the bound is a broken clock, not a repeat.
            if self.standing.saturating_mul(period.max(1)) <= max_gap_ns {
                return Step::NotAdvancing { dt_s: 0.0 };
            }
            self.free_running = true;
        }
        self.last_ns = Some(t_ns);
        self.standing = 0;
        Step::NewTimeBase { dt_s: nominal_s }
    }
}

/// How an estimator's warm state goes out and in (for those that have one: `keel`), as plain
/// functions so that the estimator's own code needs no hook for it.
#[derive(Debug)]
pub struct WarmOps<E> {
    /// The state a restart can take over.
    pub export: fn(&E) -> WarmState,
    /// Takes a saved state over, right after the first sample initialised the estimator.
    pub import: fn(&mut E, &WarmState),
    /// The bias's random walk ((rad/s)²/s) and the cold start's bias variance ((rad/s)²).
    pub growth: fn(&E) -> (f64, f64),
}

impl<E> Clone for WarmOps<E> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<E> Copy for WarmOps<E> {}

/// An [`Estimator`] inside the checks and bookkeeping every filter shares.
#[derive(Debug, Clone)]
pub struct Harness<E> {
    estimator: E,
    limits: InputLimits,
    initialised: bool,
    clock: Clock,
    last_seq: Option<u64>,
    counters: FilterCounters,
    /// Applied to every accepted sample before the estimator sees it.
    calibration: SensorCalibration,
    /// Whether `calibration` changes the magnetometer, or the accelerometer and gyro (an
    /// identity is not applied at all, so the raw bits reach the estimator).
    calibrate_mag: bool,
    calibrate_imu: bool,
    warm_ops: Option<WarmOps<E>>,
    /// A warm state to take at the first initialisation.
    warm_pending: Option<WarmState>,
}

impl<E: Estimator> Harness<E> {
    /// Wraps a freshly built estimator.
    pub fn new(estimator: E, limits: InputLimits) -> Self {
        Self {
            estimator,
            limits,
            initialised: false,
            clock: Clock::default(),
            last_seq: None,
            counters: FilterCounters::default(),
            calibration: SensorCalibration::default(),
            calibrate_mag: false,
            calibrate_imu: false,
            warm_ops: None,
            warm_pending: None,
        }
    }

    /// The same with `calibration` applied to every sample (validated by the caller).
    pub fn with_calibration(mut self, calibration: SensorCalibration) -> Self {
        self.calibrate_mag = !calibration.mag_is_identity();
        self.calibrate_imu = !calibration.imu_is_identity();
        self.calibration = calibration;
        self
    }

    /// The same with a warm start (see [`crate::warm`]).
    pub fn with_warm_start(mut self, ops: WarmOps<E>) -> Self {
        self.warm_ops = Some(ops);
        self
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
        let c = &self.calibration;
        Some(if self.calibrate_imu || self.calibrate_mag {
            // The checks above are on the raw values (physical limits of the sensor); the
            // calibrated ones are what the estimator works with.
            Input {
                gyro_radps: if self.calibrate_imu {
                    c.gyro(sample.gyro_radps)
                } else {
                    sample.gyro_radps
                },
                acc_mps2: if self.calibrate_imu {
                    acc.map(|a| c.acc(a))
                } else {
                    acc
                },
                mag: if self.calibrate_mag {
                    mag.map(|m| c.mag(m))
                } else {
                    mag
                },
            }
        } else {
            Input {
                gyro_radps: sample.gyro_radps,
                acc_mps2: acc,
                mag,
            }
        })
    }

    fn output(&self, sample: &ImuSample, status: AttitudeStatus) -> Attitude {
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
        let mut status = AttitudeStatus::empty();
        if new_session {
            self.estimator.reset();
            self.initialised = false;
            self.clock = Clock::default();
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
            if let (Some(w), Some(ops)) = (self.warm_pending.take(), self.warm_ops) {
                (ops.import)(&mut self.estimator, &w);
            }
            self.initialised = true;
            self.clock = Clock::default();
            self.clock.step(
                sample.t_device_ns,
                self.limits.max_gap_ns(),
                self.estimator.max_dt_s(),
            );
            status |= AttitudeStatus::INITIALISED;
        } else {
            let step = self.clock.step(
                sample.t_device_ns,
                self.limits.max_gap_ns(),
                self.estimator.max_dt_s(),
            );
            match step {
                Step::NotAdvancing { dt_s } => {
                    status |= AttitudeStatus::TIME_NOT_ADVANCING;
                    dt = dt_s;
                }
                Step::Advance { dt_s, gap } => {
                    if gap {
                        status |= AttitudeStatus::GAP;
                        self.counters.gaps += 1;
                    }
                    dt = dt_s;
                }
                Step::NewTimeBase { dt_s } => {
                    self.estimator.restart_time_base();
                    self.counters.time_jumps += 1;
                    status |= AttitudeStatus::RESET;
                    dt = dt_s;
                }
            }
            if dt > 0.0 {
                self.estimator.predict(input.gyro_radps, dt);
            }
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
        self.clock = Clock::default();
        self.last_seq = None;
    }

    fn counters(&self) -> FilterCounters {
        self.counters
    }

    fn warm_state(&self) -> Option<WarmState> {
        let ops = self.warm_ops?;
        self.initialised.then(|| (ops.export)(&self.estimator))
    }

    fn set_warm_start(&mut self, state: WarmState) -> bool {
        if self.warm_ops.is_none() {
            return false;
        }
        self.warm_pending = Some(state);
        true
    }

    fn warm_bias_growth(&self) -> Option<(f64, f64)> {
        self.warm_ops.map(|ops| (ops.growth)(&self.estimator))
    }
}

#[cfg(test)]
mod tests {
    use crate::filter::{Filter, FilterConfig, FilterKind};
    use proptest::prelude::*;
    use shared::{AttitudeStatus, ImuSample, SampleFlags};

    #[test]
    fn a_calibration_gives_the_estimates_of_the_samples_calibrated_beforehand() {
        // GIVEN a calibration of every sensor, and samples with a field.
        let cal = crate::calibration::SensorCalibration {
            mag_offset: [0.3, -0.2, 0.1],
            mag_soft_iron: [[1.1, 0.05, 0.0], [0.05, 0.9, 0.0], [0.0, 0.0, 1.0]],
            acc_bias: [0.1, -0.1, 0.05],
            acc_matrix: [[1.01, 0.0, 0.0], [0.0, 0.99, 0.002], [0.0, 0.0, 1.0]],
            gyro_bias: [0.01, 0.0, -0.02],
        };
        let raw: Vec<ImuSample> = (0..400)
            .map(|k| {
                let mut s = turning(k, k * PERIOD_NS);
                s.mag_au = [0.4, 0.2 + k as f64 * 1e-4, -0.8];
                s.flags |= SampleFlags::MAG;
                s
            })
            .collect();
        let calibrated: Vec<ImuSample> = raw
            .iter()
            .map(|s| ImuSample {
                gyro_radps: cal.gyro(s.gyro_radps),
                acc_mps2: cal.acc(s.acc_mps2),
                mag_au: cal.mag(s.mag_au),
                ..*s
            })
            .collect();
        for filter in FilterKind::ALL {
            let with = FilterConfig {
                filter,
                calibration: cal,
                ..FilterConfig::default()
            };
            let without = FilterConfig {
                filter,
                ..FilterConfig::default()
            };
            let (mut a, mut b) = (with.build().unwrap(), without.build().unwrap());
            for (r, c) in raw.iter().zip(&calibrated) {
                // THEN bit for bit the same estimates.
                assert_eq!(a.step(r), b.step(c), "{}", filter.name());
            }
        }
    }

    #[test]
    fn an_identity_calibration_passes_the_raw_bits_through() {
        let mut s = turning(0, 0);
        s.gyro_radps = [-0.0, 0.0, -0.0];
        let cfg = FilterConfig::default();
        let mut f = cfg.build().unwrap();
        let mut g =
            crate::harness::Harness::new(crate::keel::Keel::new(cfg.keel).unwrap(), cfg.limits);
        assert_eq!(f.step(&s), g.step(&s));
    }

    /// A sample `k` periods of 10 ms into a turn about the vertical at `YAW_RATE_RADPS`, level,
    /// stamped `t_ns` by the device.
    fn turning(k: u64, t_ns: u64) -> ImuSample {
        ImuSample {
            seq: k,
            t_device_ns: t_ns,
            gyro_radps: [0.0, 0.0, YAW_RATE_RADPS],
            acc_mps2: [0.0, 0.0, 9.80665],
            flags: SampleFlags::ACC | SampleFlags::GYRO,
            ..ImuSample::default()
        }
    }

    const YAW_RATE_RADPS: f64 = 0.5;
    const PERIOD_NS: u64 = 10_000_000;

    fn filters(max_gap_s: f64) -> Vec<Box<dyn Filter>> {
        FilterKind::ALL
            .into_iter()
            .map(|filter| {
                let mut cfg = FilterConfig {
                    filter,
                    ..FilterConfig::default()
                };
                cfg.limits.max_gap_s = max_gap_s;
                cfg.build().unwrap()
            })
            .collect()
    }

    /// The yaw turned through, unwrapped, over the attitudes.
    fn yaw_turned(attitudes: &[shared::Attitude]) -> f64 {
        attitudes
            .windows(2)
            .map(|w| shared::frames::wrap_pi(w[1].rpy_rad[2] - w[0].rpy_rad[2]))
            .sum()
    }

    #[test]
    fn one_sample_from_the_far_future_is_two_new_time_bases_and_the_estimate_keeps_moving() {
        for mut f in filters(2.0) {
            let attitudes: Vec<_> = (0..500u64)
                .map(|k| {
                    let t = if k == 200 {
                        i64::MAX as u64
                    } else {
                        k * PERIOD_NS
                    };
                    f.step(&turning(k, t))
                })
                .collect();
            let name = f.name();
            assert!(
                attitudes[200].status.contains(AttitudeStatus::RESET),
                "{name}"
            );
            assert!(
                attitudes[201].status.contains(AttitudeStatus::RESET),
                "{name}"
            );
            assert!(attitudes[202..].iter().all(|a| !a
                .status
                .intersects(AttitudeStatus::TIME_NOT_ADVANCING | AttitudeStatus::RESET)));
            assert_eq!(f.counters().time_jumps, 2, "{name}");
            assert_eq!(
                (f.counters().resets, f.counters().sessions),
                (0, 0),
                "{name}"
            );
            // Each of the two restarts was predicted over one period: the turn is all there.
            let truth = 499.0 * PERIOD_NS as f64 * 1e-9 * YAW_RATE_RADPS;
            let turned = yaw_turned(&attitudes);
            assert!((turned - truth).abs() < 1e-6, "{name}: {turned} vs {truth}");
        }
    }

    #[test]
    fn a_new_time_base_keeps_the_attitude_instead_of_starting_from_level() {
        let roll = 0.4_f64;
        for mut f in filters(2.0) {
            let tilted = |k: u64, t: u64| ImuSample {
                gyro_radps: [0.0; 3],
                acc_mps2: [0.0, 9.80665 * roll.sin(), 9.80665 * roll.cos()],
                ..turning(k, t)
            };
            let mut before = f.step(&tilted(0, 0));
            for k in 1..300 {
                before = f.step(&tilted(k, k * PERIOD_NS));
            }
            // A clock restarting from zero (an autopilot that rebooted, seq going on).
            let after = f.step(&tilted(300, 0));
            assert!(after.status.contains(AttitudeStatus::RESET), "{}", f.name());
            assert!(
                !after.status.contains(AttitudeStatus::INITIALISED),
                "{}",
                f.name()
            );
            let moved = shared::frames::inclination_between(before.q, after.q);
            assert!(moved < 1e-3, "{}: moved {moved} rad", f.name());
            assert!((after.rpy_rad[0].abs() - roll).abs() < 0.05, "{}", f.name());
        }
    }

    #[test]
    fn a_jump_within_the_bound_is_a_gap_and_beyond_it_a_new_time_base() {
        for mut f in filters(2.0) {
            f.step(&turning(0, 0));
            let gap = f.step(&turning(1, 1_900_000_000));
            assert!(gap.status.contains(AttitudeStatus::GAP));
            assert!(!gap.status.contains(AttitudeStatus::RESET));
            let jump = f.step(&turning(2, 1_900_000_000 + 2_100_000_000));
            assert!(jump.status.contains(AttitudeStatus::RESET));
            assert_eq!((f.counters().gaps, f.counters().time_jumps), (1, 1));
        }
    }

    #[test]
    fn a_clock_that_stands_still_for_longer_than_the_bound_is_taken_to_run_at_its_period() {
        for mut f in filters(0.5) {
            let attitudes: Vec<_> = (0..300u64)
                .map(|k| f.step(&turning(k, k.min(100) * PERIOD_NS)))
                .collect();
            let name = f.name();
            // Repeats for 0.5 s worth of periods (no prediction), then one new time base.
            let frozen = attitudes[101..]
                .iter()
                .take_while(|a| !a.status.contains(AttitudeStatus::RESET))
                .count();
            assert_eq!(frozen, 50, "{name}");
            assert_eq!(f.counters().time_jumps, 1, "{name}");
            let later = &attitudes[152..];
            assert!((yaw_turned(later) - (later.len() - 1) as f64 * 0.005).abs() < 1e-6);
        }
    }

    /// What can happen to a device clock at one sample.
    #[derive(Debug, Clone)]
    enum Fault {
        /// This one sample has this time.
        BadRow(u64),
        /// The clock is offset by this much from here on (wrapping: ±2⁶³ included).
        Jump(u64),
        /// The clock stands still for this many samples.
        Stuck(u64),
        /// The sample is delivered twice.
        Repeat,
    }

    fn fault() -> impl Strategy<Value = Fault> {
        let far = prop_oneof![
            Just(u64::MAX),
            Just(i64::MAX as u64),
            Just(1u64 << 63),
            Just(0u64),
            any::<u64>(),
            (0u64..10_000_000_000),
        ];
        prop_oneof![
            far.clone().prop_map(Fault::BadRow),
            far.prop_map(Fault::Jump),
            (1u64..200).prop_map(Fault::Stuck),
            Just(Fault::Repeat),
        ]
    }

    /// Device times for `n` samples of a true 100 Hz clock with `faults` at sample indices.
    fn device_times(n: u64, faults: &[(u64, Fault)]) -> Vec<u64> {
        let mut offset = 0u64;
        let mut stuck_until = 0;
        let mut stuck_at = 0;
        let mut out = Vec::new();
        for k in 0..n {
            let mut t = (k * PERIOD_NS).wrapping_add(offset);
            let mut bad_row = None;
            for (at, f) in faults.iter().filter(|(at, _)| *at == k) {
                let _ = at;
                match f {
                    Fault::BadRow(v) => bad_row = Some(*v),
                    Fault::Jump(by) => {
                        offset = offset.wrapping_add(*by);
                        t = (k * PERIOD_NS).wrapping_add(offset);
                    }
                    Fault::Stuck(len) => {
                        stuck_until = k + len;
                        stuck_at = t;
                    }
                    Fault::Repeat => {
                        if let Some(&last) = out.last() {
                            bad_row = Some(last);
                        }
                    }
                }
            }
            if k < stuck_until {
                t = stuck_at;
            }
            out.push(bad_row.unwrap_or(t));
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Whatever the device clock does, the estimate never stands still for longer than
        /// `max_gap_s` of true time, and every sample gives a finite, unit attitude.
        #[test]
        fn no_sequence_of_device_times_freezes_the_estimate_for_longer_than_the_bound(
            faults in proptest::collection::vec((2u64..400, fault()), 0..12),
            max_gap_s in 0.05f64..1.0,
        ) {
            let times = device_times(400, &faults);
            let bound = (max_gap_s * 1e9 / PERIOD_NS as f64).ceil() as usize + 1;
            for mut f in filters(max_gap_s) {
                let attitudes: Vec<_> = times
                    .iter()
                    .enumerate()
                    .map(|(k, &t)| f.step(&turning(k as u64, t)))
                    .collect();
                let mut still = 0usize;
                for (k, w) in attitudes.windows(2).enumerate() {
                    prop_assert!(w[1].q.iter().all(|v| v.is_finite()));
                    let turned = shared::frames::wrap_pi(w[1].rpy_rad[2] - w[0].rpy_rad[2]);
                    still = if turned.abs() < 1e-9 { still + 1 } else { 0 };
                    prop_assert!(still <= bound, "{}: frozen {} samples at {}: {:?}",
                        f.name(), still, k + 1, &times[k.saturating_sub(still + 2)..=k + 1]);
                }
            }
        }

        /// Device times of any value in any order: no panic, always a finite attitude.
        #[test]
        fn any_device_times_give_finite_attitudes(times in proptest::collection::vec(any::<u64>(), 1..60)) {
            for mut f in filters(2.0) {
                for (k, &t) in times.iter().enumerate() {
                    let a = f.step(&turning(k as u64, t));
                    prop_assert!(a.q.iter().chain(&a.rpy_rad).all(|v| v.is_finite()));
                }
            }
        }
    }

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
                    assert!(a.status.contains(AttitudeStatus::NEW_SESSION), "{filter:?}");
                    assert!(a.status.contains(AttitudeStatus::INITIALISED), "{filter:?}");
                }
                assert!(
                    !a.status.contains(AttitudeStatus::TIME_NOT_ADVANCING),
                    "{filter:?} sample {i}"
                );
                assert_eq!(
                    a.status.difference(AttitudeStatus::NEW_SESSION),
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
