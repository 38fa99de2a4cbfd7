//! `keel`: the default filter. The [`error_state`](crate::error_state) quaternion core plus what
//! a vehicle needs around it.
//!
//! - **The accelerometer, always, averaged in the world frame.** Over any window of a few
//!   seconds the mean specific force of a vehicle whose velocity stays bounded is gravity:
//!   vibration, a hand's motion and a hover's wobble average out, and rotation does not smear
//!   the average because every sample is first turned into the estimate's world frame by the
//!   gyro-propagated attitude ([`lowpass`]: second order; the average is turned with every
//!   correction, so it lives in an almost-inertial frame). The tilt is that average's, at every
//!   sample: no disturbance ever switches it off. Its time constant is chosen per sample,
//!   √(R/Q): the accelerometer's disturbance power (white, and below `LOW_FREQUENCY_S`, where a
//!   vehicle's own motion has most of it) against the gyro's error growth, between
//!   `acc_time_constant_s` and `acc_time_constant_max_s`; down to `acc_time_constant_min_s`
//!   while the accelerometer is *clean* (only its own noise, by its norm and its departure),
//!   which the first sample departing beyond that noise ends. `vibration_mps2` and
//!   `ACC_DISTURBED` describe the data (the departure of the world-frame specific force from
//!   its average); they decide nothing.
//! - **Bias learning in motion and at rest, with no clip.** The gyro biases are Kalman states
//!   whose initial σ covers turn-on biases of several °/s. In motion, the corrections the
//!   averaged gravity keeps asking for are the drift that a bias error causes, seen through the
//!   attitude's (averaged) rotation: an observation of the two horizontal axes of the bias in
//!   the world frame (not while the body-frame mean specific force is above g: in a turn the
//!   average's direction is off by the centripetal force). At rest
//!   ([`rest`]: gyro and accelerometer steady for `rest_min_s`), the gyro itself observes all
//!   three axes.
//! - **Initialisation from the mean of the first samples**: until it has seen the time
//!   constant in use (2 s, less on clean data) the average is the plain mean of what has been
//!   seen, so a first sample far off (vibration present from the start) weighs no more than the
//!   others.
//! - **Magnetometer heading with disturbance rejection** ([`heading`]) when the samples carry a
//!   field.
//!
//! Every parameter has a physical unit and none depends on the sample rate. The filter is laid
//! out as VQF is: [`Params`], the coefficients derived from them once (`Coeffs`) and per step
//! length (`StepCoeffs`), the state, and the steps; each detector is its own small type with
//! its own tests: [`vibration`] (the accelerometer's disturbance), [`clean`] (only its noise),
//! [`turn`] (a sustained acceleration or a turn), [`rest`], [`heading`] (the magnetometer's
//! disturbances).
//!
//! ```
//! use fuser::keel::{Keel, Params};
//! let filter = Keel::new(Params::default()).unwrap();
//! # let _ = filter;
//! ```

pub mod clean;
pub mod heading;
pub mod lowpass;
pub mod rest;
pub mod steady;
pub mod turn;
pub mod vibration;
pub mod warm;

use crate::error_state::{tilt_residual, ErrorState, BIAS};
use crate::harness::{Estimate, Estimator, Input};
use crate::params::{non_negative, positive, ParamError};
use clean::{CleanDetector, ACC_AXES};
use heading::{
    HeadingGains, HeadingMonitor, HeadingTolerances, MIN_REJECTION_FOR_MEMORY_S,
    REFERENCE_MEMORY_PER_REJECTION,
};
use lowpass::{LowPass, LowPassCoeffs};
use nalgebra::{Matrix2x3, Matrix3, SVector, Vector2, Vector3};
use rest::{RestDetector, RestGains, RestThresholds};
use serde::{Deserialize, Serialize};
use shared::frames::STANDARD_GRAVITY_MPS2;
use shared::AttitudeStatus;
use steady::SteadyVertical;
use turn::TurnDetector;
use vibration::{Vibration, LOW_FREQUENCY_S};

/// Tuning of `keel` (`[fuser.keel]`). The defaults hold for an MTi and for a hobby-grade MEMS
/// IMU alike; `attitude tune` measures the noise terms on a static recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Gyro white noise (angle random walk), rad/s/√Hz. Default 1e-3 (above most MEMS gyros, to
    /// cover timing and scale errors). Valid: > 0.
    pub gyro_noise_density: f64,
    /// Gyro scale and misalignment error, as a fraction of the rate: uncertainty that grows
    /// with the rotation speed (and so shortens the accelerometer average). Default 0.02 (a
    /// MEMS gyro's sensitivity tolerance is 1–3 %). Valid: ≥ 0.
    pub gyro_scale_error: f64,
    /// Gyro bias instability, rad/s: how far the bias wanders over `bias_time_constant_s`.
    /// Default 1e-3 (0.057 °/s: a MEMS gyro's bias drifts with its temperature, and a filter
    /// that thinks it knows the bias too well stops following it). Valid: ≥ 0.
    pub gyro_bias_instability: f64,
    /// Time over which the bias wanders by `gyro_bias_instability`, s. Default 100. Valid: > 0.
    pub bias_time_constant_s: f64,
    /// Bias instability assumed, in addition, about the two horizontal axes (the bias that
    /// tilts the estimate, which the averaged gravity observes at every sample), rad/s over
    /// `bias_time_constant_s`, while the vertical stays put in the body (a hover, a cruise;
    /// [`steady`]). Default 0.01 (0.57 °/s): a bias that drifts by tenths of a degree per
    /// second within tens of seconds (a gyro warming up in flight) is followed instead of
    /// being averaged into the tilt (10-minute vibrating hover: 2.0° → 1.4°). The vertical
    /// part, which only the magnetometer observes, keeps `gyro_bias_instability`, and so does
    /// a sensor whose vertical moves about in it: there a bias that follows fast follows the
    /// field's disturbances and the hand's accelerations (BROAD fast combined trial: heading
    /// 2.8° → 5.7° with the faster drift on every axis, 4.9° on the horizontal ones at every
    /// attitude). 0 turns it off. Valid: ≥ 0.
    pub tilt_bias_instability: f64,
    /// Initial standard deviation of each gyro bias, rad/s. Default 0.1 (5.7 °/s): a turn-on
    /// bias of several °/s is learnt, and none is clipped. Valid: > 0.
    pub initial_bias_sigma: f64,
    /// Accelerometer white noise (velocity random walk), m/s²/√Hz. Default 2e-3. Valid: > 0.
    pub acc_noise_density: f64,
    /// Shortest time constant of the world-frame average of the accelerometer that gives the
    /// tilt while the accelerometer shows more than its own noise, s. Longer stops more of a
    /// vehicle's own acceleration, shorter follows the gyro's errors (bias, scale at high
    /// rates) sooner: the filter chooses between this and `acc_time_constant_max_s` at every
    /// sample, as the ratio of the two says (the accelerometer's disturbance power against
    /// the gyro's error growth, from the bias σ, the rate and `gyro_scale_error`). Also the
    /// longest warm-up. Default 2. Valid: > 0.
    pub acc_time_constant_s: f64,
    /// Shortest time constant of all, s, taken only while the accelerometer shows nothing but
    /// its own white noise (`acc_noise_density`; a vehicle at rest, a sensor turned in place):
    /// then nothing but noise needs averaging out, and the two sensors' noise alone decide.
    /// The first sample that departs from the average by more than that noise allows ends it
    /// at once. Default 0.05. Valid: > 0, ≤ `acc_time_constant_s`.
    pub acc_time_constant_min_s: f64,
    /// Longest time constant of that average, s; also the one it takes while its norm departs
    /// from g by more than 5 % (a sustained acceleration: a banked turn reads g/cos(bank), a
    /// dash adds its own). Default 6. Valid: ≥ `acc_time_constant_s`.
    pub acc_time_constant_max_s: f64,
    /// Noise density of the bias that the tilt corrections reveal in motion, rad/s·√s: the
    /// corrections are the averaged gravity's turns, and carry what of the vehicle's own
    /// acceleration the average lets through. Lower learns faster and trusts motion more.
    /// Default 0.01 (0.57 °/s·√s). Valid: > 0.
    pub motion_bias_noise_density: f64,
    /// Time constant of the vibration measure (the power of the world-frame specific force's
    /// departure from its average), s. Default 0.5. Valid: > 0.
    pub vibration_time_constant_s: f64,
    /// `ACC_DISTURBED` is set while the vibration measure exceeds this, m/s² RMS, or the
    /// average's norm departs from g by more than a tenth. It only describes the data.
    /// Default 2. Valid: ≥ 0.
    pub disturbed_threshold_mps2: f64,
    /// Rest: largest deviation of the gyro from its mean, rad/s. Default 0.035 (2 °/s).
    /// Valid: ≥ 0.
    pub rest_gyro_threshold_radps: f64,
    /// Rest: largest deviation of the accelerometer from its mean, m/s². Default 0.5. Valid: ≥ 0.
    pub rest_acc_threshold_mps2: f64,
    /// Rest must last this long before the gyro is taken as the bias, s. Default 1.5.
    /// Valid: > 0.
    pub rest_min_s: f64,
    /// Time constant of the means the rest test compares against, s. Default 0.5. Valid: > 0.
    pub rest_time_constant_s: f64,
    /// What a rest phase may hide of a real rotation (the slow start of a motion, a creep), as
    /// an error of the bias it observes, rad/s; correlated over `rest_time_constant_s`.
    /// Default 0.01 (0.57 °/s: a rest phase is evidence, not proof). Valid: ≥ 0.
    pub rest_bias_sigma: f64,
    /// Smoothing of the signals before the rest test, s (0 = none): above 0, rotor vibration
    /// on a vehicle standing still averages out, but so does the unsteadiness of a slow
    /// manoeuvre. Default 0.1 (rotor harmonics are tens of hertz). Valid: ≥ 0.
    pub rest_smoothing_s: f64,
    /// Use the magnetometer for heading when samples carry a field. Default true.
    pub magnetometer: bool,
    /// Heading noise of the magnetometer, rad·√s (rad/√Hz): what the field's direction
    /// says of the heading beyond the sensor's own noise (soft iron, the motors, steel
    /// nearby), so well above a data sheet's figure; the gyro carries the heading in between.
    /// Default 0.5. Valid: > 0.
    pub mag_noise_density: f64,
    /// Noise of the field's heading sample by sample (the sensor's own), rad·√s: the
    /// disturbance gate compares the mean heading innovation with it. Default 0.05.
    /// Valid: > 0.
    pub mag_sensor_noise_density: f64,
    /// A field whose norm departs from the learnt one by more than this fraction is a
    /// disturbance. Default 0.1. Valid: > 0.
    pub mag_norm_tolerance: f64,
    /// A field whose dip departs from the learnt one by more than this is a disturbance, rad.
    /// Default 0.175 (10°). Valid: > 0.
    pub mag_dip_tolerance_rad: f64,
    /// Heading innovations (their mean over `mag_residual_time_constant_s`) beyond this many
    /// standard deviations are a disturbance. Default 5. Valid: > 0.
    pub mag_gate_sigma: f64,
    /// Time constant of that mean heading innovation, s. Default 0.5. Valid: > 0.
    pub mag_residual_time_constant_s: f64,
    /// Longest disturbance before the new field becomes the reference, s. Default 30. Valid: ≥ 0.
    pub mag_max_rejection_s: f64,
    /// Longest prediction step, s. Default 0.1. Valid: > 0.
    pub max_dt_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            gyro_noise_density: 1e-3,
            gyro_scale_error: 0.02,
            gyro_bias_instability: 1e-3,
            bias_time_constant_s: 100.0,
            tilt_bias_instability: 1e-2,
            initial_bias_sigma: 0.1,
            acc_noise_density: 2e-3,
            acc_time_constant_s: 2.0,
            acc_time_constant_min_s: 0.05,
            acc_time_constant_max_s: 6.0,
            motion_bias_noise_density: 0.01,
            vibration_time_constant_s: 0.5,
            disturbed_threshold_mps2: 2.0,
            rest_gyro_threshold_radps: 0.035,
            rest_acc_threshold_mps2: 0.5,
            rest_min_s: 1.5,
            rest_time_constant_s: 0.5,
            rest_bias_sigma: 1e-2,
            rest_smoothing_s: 0.1,
            magnetometer: true,
            mag_noise_density: 0.5,
            mag_sensor_noise_density: 0.05,
            mag_norm_tolerance: 0.1,
            mag_dip_tolerance_rad: 10f64.to_radians(),
            mag_gate_sigma: 5.0,
            mag_residual_time_constant_s: 0.5,
            mag_max_rejection_s: 30.0,
            max_dt_s: 0.1,
        }
    }
}

impl Params {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("keel.gyro_noise_density", self.gyro_noise_density)?;
        non_negative("keel.gyro_scale_error", self.gyro_scale_error)?;
        non_negative("keel.gyro_bias_instability", self.gyro_bias_instability)?;
        positive("keel.bias_time_constant_s", self.bias_time_constant_s)?;
        non_negative("keel.tilt_bias_instability", self.tilt_bias_instability)?;
        positive("keel.initial_bias_sigma", self.initial_bias_sigma)?;
        positive("keel.acc_noise_density", self.acc_noise_density)?;
        positive("keel.acc_time_constant_s", self.acc_time_constant_s)?;
        positive("keel.acc_time_constant_max_s", self.acc_time_constant_max_s)?;
        positive("keel.acc_time_constant_min_s", self.acc_time_constant_min_s)?;
        if self.acc_time_constant_min_s > self.acc_time_constant_s {
            return Err(ParamError {
                key: "keel.acc_time_constant_min_s",
                value: self.acc_time_constant_min_s,
                requirement: "must be ≤ keel.acc_time_constant_s",
            });
        }
        if self.acc_time_constant_max_s < self.acc_time_constant_s {
            return Err(ParamError {
                key: "keel.acc_time_constant_max_s",
                value: self.acc_time_constant_max_s,
                requirement: "must be ≥ keel.acc_time_constant_s",
            });
        }
        positive(
            "keel.motion_bias_noise_density",
            self.motion_bias_noise_density,
        )?;
        positive(
            "keel.vibration_time_constant_s",
            self.vibration_time_constant_s,
        )?;
        non_negative(
            "keel.disturbed_threshold_mps2",
            self.disturbed_threshold_mps2,
        )?;
        non_negative(
            "keel.rest_gyro_threshold_radps",
            self.rest_gyro_threshold_radps,
        )?;
        non_negative("keel.rest_acc_threshold_mps2", self.rest_acc_threshold_mps2)?;
        positive("keel.rest_min_s", self.rest_min_s)?;
        positive("keel.rest_time_constant_s", self.rest_time_constant_s)?;
        non_negative("keel.rest_bias_sigma", self.rest_bias_sigma)?;
        non_negative("keel.rest_smoothing_s", self.rest_smoothing_s)?;
        positive("keel.mag_noise_density", self.mag_noise_density)?;
        positive(
            "keel.mag_sensor_noise_density",
            self.mag_sensor_noise_density,
        )?;
        positive("keel.mag_norm_tolerance", self.mag_norm_tolerance)?;
        positive("keel.mag_dip_tolerance_rad", self.mag_dip_tolerance_rad)?;
        positive("keel.mag_gate_sigma", self.mag_gate_sigma)?;
        positive(
            "keel.mag_residual_time_constant_s",
            self.mag_residual_time_constant_s,
        )?;
        non_negative("keel.mag_max_rejection_s", self.mag_max_rejection_s)?;
        positive("keel.max_dt_s", self.max_dt_s)
    }
}

/// The variance of a second-order Butterworth average of white samples of variance `D` taken
/// every `dt`, per `D·dt/τ`: its noise bandwidth is π/(2√2) times its cut-off √2/(2πτ).
const AVERAGE_VARIANCE_PER_POWER: f64 = 0.5;

/// How many standard deviations of the bias a rest phase's mean rate may be away from the
/// bias estimate: beyond that the steadiness is a steady turn, not rest.
const REST_BIAS_SIGMAS: f64 = 3.0;

/// The average's time constants are steps of 2^(1/8) (9 %) from the shortest, so that their
/// coefficients are computed once per step length, not at every sample.
const TAU_LEVELS_PER_DOUBLING: f64 = 8.0;
/// At most this many levels (a ratio of 2^(63/8) ≈ 235 between the shortest and longest).
const TAU_LEVELS: usize = 64;
/// How long a gyro scale error's drift lasts before the rotation changes, s: it turns the
/// rate-dependent error into a drift the tilt must follow.
const SCALE_ERROR_DRIFT_S: f64 = 1.0;
/// How long a bias error's drift is integrated before it shows, s (the same reasoning).
const BIAS_ERROR_DRIFT_S: f64 = 1.0;
/// Time constant over which the average's time constant follows a shorter target, s.
const TAU_SMOOTHING_S: f64 = 2.0;
/// ... and a longer one, s.
const TAU_LENGTHENING_S: f64 = 1.0;
/// ... and a shorter one while the accelerometer is clean, s: the power that says so is
/// itself an average over `vibration_time_constant_s`, and only noise remains to weigh.
const TAU_SHORTENING_CLEAN_S: f64 = 0.25;
/// Time constant of the rotation-rate power the time constant is chosen on, s.
const RATE_POWER_TIME_CONSTANT_S: f64 = 1.0;
/// A step length within this fraction of the last one reuses its coefficients: device clocks
/// stamp in ticks, so a nominal rate alternates between two neighbouring steps.
const DT_REUSE_FRACTION: f64 = 1e-3;

/// The largest departure from the average a sample is taken in with, in g (see its use).
const IMPACT_DEPARTURE_G: f64 = 3.0;

/// Values derived once from [`Params`], never written by an update.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coeffs {
    /// Gyro noise PSD, rad²/s.
    gyro_var_rate: f64,
    /// Bias random walk, (rad/s)²/s.
    bias_var_rate: f64,
    /// The horizontal axes' further random walk, (rad/s)²/s.
    tilt_bias_var_rate: f64,
    /// Accelerometer noise PSD, (m/s²)²/Hz.
    acc_psd: f64,
    /// PSD of what a rest phase may hide, (rad/s)²·s.
    rest_bias_psd: f64,
    /// PSD of the bias observation in motion, (rad/s)²·s.
    motion_bias_psd: f64,
    rest: RestThresholds,
    heading: HeadingTolerances,
    /// Number of time-constant levels.
    tau_levels: usize,
    /// `acc_time_constant_min_s`², s².
    tau_min_squared: f64,
    /// The level of `acc_time_constant_s`, the shortest while the accelerometer shows more
    /// than its noise (a fraction of a level).
    disturbed_floor_level: f64,
    /// The power of the accelerometer's own noise (m/s², squared, summed over the axes) at a
    /// step of one second: divide by `dt` for a sample's.
    noise_power_s: f64,
    /// The time constant of each level, s.
    taus: [f64; TAU_LEVELS],
}

impl Coeffs {
    fn new(p: &Params) -> Self {
        Self {
            gyro_var_rate: p.gyro_noise_density.powi(2),
            bias_var_rate: p.gyro_bias_instability.powi(2) / p.bias_time_constant_s,
            tilt_bias_var_rate: p.tilt_bias_instability.powi(2) / p.bias_time_constant_s,
            acc_psd: p.acc_noise_density.powi(2),
            rest_bias_psd: p.rest_bias_sigma.powi(2) * p.rest_time_constant_s,
            motion_bias_psd: p.motion_bias_noise_density.powi(2),
            rest: RestThresholds {
                gyro_radps: p.rest_gyro_threshold_radps,
                acc_mps2: p.rest_acc_threshold_mps2,
                min_s: p.rest_min_s,
            },
            tau_levels: level_of(p, p.acc_time_constant_max_s).ceil() as usize + 1,
            disturbed_floor_level: level_of(p, p.acc_time_constant_s),
            tau_min_squared: p.acc_time_constant_min_s.powi(2),
            noise_power_s: ACC_AXES * p.acc_noise_density.powi(2),
            taus: std::array::from_fn(|level| tau_of_level(p, level)),
            heading: HeadingTolerances {
                norm_fraction: p.mag_norm_tolerance,
                dip_rad: p.mag_dip_tolerance_rad,
                gate2: p.mag_gate_sigma.powi(2),
                max_rejection_s: p.mag_max_rejection_s,
                psd: p.mag_noise_density.powi(2),
                sensor_psd: p.mag_sensor_noise_density.powi(2),
                residual_time_constant_s: p.mag_residual_time_constant_s,
            },
        }
    }
}

/// First-order low-pass step gain for a time constant `tau` over `dt`.
fn lowpass_gain(dt: f64, tau: f64) -> f64 {
    if dt <= 0.0 {
        0.0
    } else {
        1.0 - (-dt / tau).exp()
    }
}

/// What depends on the step length: computed again only when `dt` changes (it rarely does),
/// since the `exp` and `tan` calls would be a good part of a step's cost.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Gains {
    dt: f64,
    rate_power: f64,
    tau_level: f64,
    tau_level_up: f64,
    tau_level_clean: f64,
    body_mean: f64,
    slow: f64,
    vibration: f64,
    rest: RestGains,
    heading: HeadingGains,
    /// Noise of one step's bias observation in motion, (rad/s)².
    motion_bias_var: f64,
}

impl Gains {
    /// The gains for a step of `dt`, and the average's coefficients for it in `average`
    /// (kept apart: a copy of them at every sample would cost more than using them).
    fn for_step(
        &mut self,
        p: &Params,
        c: &Coeffs,
        dt: f64,
        average: &mut [LowPassCoeffs; TAU_LEVELS],
    ) -> Self {
        if (dt - self.dt).abs() > DT_REUSE_FRACTION * dt {
            *average = std::array::from_fn(|level| {
                if level < c.tau_levels {
                    LowPassCoeffs::new(c.taus[level], dt)
                } else {
                    LowPassCoeffs::PASS_THROUGH
                }
            });
            *self = Self {
                dt,
                rate_power: lowpass_gain(dt, RATE_POWER_TIME_CONSTANT_S),
                tau_level: lowpass_gain(dt, TAU_SMOOTHING_S),
                tau_level_up: lowpass_gain(dt, TAU_LENGTHENING_S),
                tau_level_clean: lowpass_gain(dt, TAU_SHORTENING_CLEAN_S),
                slow: lowpass_gain(dt, LOW_FREQUENCY_S),
                body_mean: lowpass_gain(dt, p.acc_time_constant_s),
                vibration: lowpass_gain(dt, p.vibration_time_constant_s),
                rest: RestGains {
                    mean: lowpass_gain(dt, p.rest_time_constant_s),
                    smooth: if p.rest_smoothing_s > 0.0 {
                        lowpass_gain(dt, p.rest_smoothing_s)
                    } else {
                        1.0
                    },
                },
                heading: HeadingGains {
                    residual: lowpass_gain(dt, p.mag_residual_time_constant_s),
                    reference: lowpass_gain(
                        dt,
                        REFERENCE_MEMORY_PER_REJECTION
                            * p.mag_max_rejection_s.max(MIN_REJECTION_FOR_MEMORY_S),
                    ),
                },
                motion_bias_var: if dt > 0.0 {
                    c.motion_bias_psd / dt
                } else {
                    f64::INFINITY
                },
            };
        }
        *self
    }
}

const NO_GAINS: Gains = Gains {
    dt: -1.0,
    rate_power: 0.0,
    tau_level: 0.0,
    tau_level_up: 0.0,
    tau_level_clean: 0.0,
    slow: 0.0,
    body_mean: 0.0,
    vibration: 0.0,
    rest: RestGains {
        mean: 0.0,
        smooth: 0.0,
    },
    heading: HeadingGains {
        residual: 0.0,
        reference: 0.0,
    },
    motion_bias_var: f64::INFINITY,
};

/// The time constant of a level, s.
fn tau_of_level(p: &Params, level: usize) -> f64 {
    (p.acc_time_constant_min_s * (level as f64 / TAU_LEVELS_PER_DOUBLING).exp2())
        .min(p.acc_time_constant_max_s)
}

/// The level (fractional) of a time constant `tau` s, within the levels there are.
fn level_of(p: &Params, tau: f64) -> f64 {
    ((tau / p.acc_time_constant_min_s).log2() * TAU_LEVELS_PER_DOUBLING)
        .clamp(0.0, (TAU_LEVELS - 1) as f64)
}

/// The accelerometer side of `keel`: the averaged gravity and what the bias observation in
/// motion needs beside it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Averages {
    /// World-frame specific force (in the estimate's world frame), m/s².
    gravity: LowPass<3>,
    /// What the bias observation in motion needs, averaged alike, in one filter: the first
    /// two rows of the attitude's rotation matrix (body → world; the corrections reveal the
    /// bias through them), then the world-frame bias estimate R·b (x, y), rad/s.
    bias_view: LowPass<8>,
    /// Power of the bias-corrected rotation rate, (rad/s)².
    rate_power: f64,
    /// The level the time constant is heading for, smoothed (a fraction of a level); the
    /// level in use is the nearest one.
    tau_level_smooth: f64,
    /// Seconds the averages have run since their warm-up.
    running_s: f64,
}

impl Averages {
    /// Averages that have seen nothing, starting at the time-constant level `level`.
    fn new(level: f64) -> Self {
        Self {
            gravity: LowPass::new(),
            bias_view: LowPass::new(),
            rate_power: 0.0,
            tau_level_smooth: level,
            running_s: 0.0,
        }
    }
}

/// Everything of `keel` that changes per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    /// The error-state core: orientation, gyro bias, their covariance.
    core: ErrorState,
    averages: Averages,
    /// The accelerometer's departure from the average ([`vibration`]).
    vibration: Vibration,
    /// Whether the accelerometer shows only its noise ([`clean`]).
    clean: CleanDetector,
    /// A sustained acceleration or a turn ([`turn`]).
    turn: TurnDetector,
    /// Rest ([`rest`]); `None` until a sample with an accelerometer.
    rest: Option<RestDetector>,
    /// The magnetometer's heading and its disturbances ([`heading`]).
    heading: HeadingMonitor,
    /// Whether the vertical stays put in the body ([`steady`]).
    steady: SteadyVertical,
}

impl State {
    /// The state around `core` before the averages and the detectors have seen a sample,
    /// the time constant starting at the level `level`.
    fn new(core: ErrorState, level: f64) -> Self {
        Self {
            core,
            averages: Averages::new(level),
            vibration: Vibration::default(),
            clean: CleanDetector::default(),
            turn: TurnDetector::default(),
            rest: None,
            heading: HeadingMonitor::default(),
            steady: SteadyVertical::default(),
        }
    }
}

/// What depends on the step length besides the parameters, computed again only when it
/// changes: the gains, and the average's coefficients per time-constant level (kept apart
/// from the gains: a copy of them at every sample would cost more than using them).
#[derive(Debug, Clone)]
struct StepCoeffs {
    gains: Gains,
    average: Box<[LowPassCoeffs; TAU_LEVELS]>,
}

impl StepCoeffs {
    fn new() -> Self {
        Self {
            gains: NO_GAINS,
            average: Box::new([LowPassCoeffs::PASS_THROUGH; TAU_LEVELS]),
        }
    }

    /// The gains for a step of `dt`, the average's coefficients updated with them.
    #[inline]
    fn for_step(&mut self, p: &Params, c: &Coeffs, dt: f64) -> Gains {
        self.gains.for_step(p, c, dt, &mut self.average)
    }
}

/// The default filter, laid out as every filter here is: its [`Params`], the coefficients
/// derived from them once and those derived per step length, its state, and the steps (the
/// gyro's prediction, the accelerometer's tilt, the magnetometer's heading).
#[derive(Debug, Clone)]
pub struct Keel {
    params: Params,
    coeffs: Coeffs,
    step_coeffs: StepCoeffs,
    state: State,
}

impl Keel {
    /// The filter before its first sample.
    pub fn new(params: Params) -> Result<Self, ParamError> {
        params.validate()?;
        let coeffs = Coeffs::new(&params);
        Ok(Self {
            coeffs,
            step_coeffs: StepCoeffs::new(),
            state: State::new(
                ErrorState::unknown(params.initial_bias_sigma),
                coeffs.disturbed_floor_level,
            ),
            params,
        })
    }

    /// The error-state core (for inspection).
    pub fn state(&self) -> &ErrorState {
        &self.state.core
    }

    /// The accelerometer disturbance, m/s² RMS.
    pub fn vibration_mps2(&self) -> f64 {
        self.state.vibration.rms_mps2()
    }

    /// Whether the rest test holds; steps the detector.
    fn at_rest(&mut self, gyro: Vector3<f64>, acc: Vector3<f64>, dt: f64, gains: &Gains) -> bool {
        let rest = self
            .state
            .rest
            .get_or_insert_with(|| RestDetector::new(gyro, acc));
        let state = &self.state.core;
        let th = self.params.rest_gyro_threshold_radps;
        rest.step(gyro, acc, dt, gains.rest, &self.coeffs.rest, |mean| {
            (0..3).all(|i| {
                let sigma = state.p[(BIAS + i, BIAS + i)].max(0.0).sqrt();
                (mean[i] - state.bias[i]).abs() <= th + REST_BIAS_SIGMAS * sigma
            })
        })
    }

    fn correct_tilt(
        &mut self,
        gyro: [f64; 3],
        acc: [f64; 3],
        dt: f64,
        gains: &Gains,
    ) -> AttitudeStatus {
        let (w, a) = (Vector3::from(gyro), Vector3::from(acc));
        let level =
            (self.state.averages.tau_level_smooth.round() as usize).min(self.coeffs.tau_levels - 1);
        let tau = self.coeffs.taus[level];
        // The warm-up lasts the time constant in use when it ends: on clean data the level
        // comes down from the disturbed floor within a second, else it lasts that floor.
        let warm_up_s = tau;
        let average = self.step_coeffs.average[level];
        let average = &average;
        let noise_power = if dt > 0.0 {
            self.coeffs.noise_power_s / dt
        } else {
            f64::INFINITY
        };
        let state = &mut self.state;
        let avg = &mut state.averages;
        // The attitude's rotation, once per sample: the tilt correction below turns it by a
        // fraction of a milliradian, far less than the averages it feeds can tell.
        let r = state.core.q.to_rotation_matrix().into_inner();
        let f_world = r * a;
        // An impact (tens of g for milliseconds) would throw the average further in one sample
        // than a second of hand motion: what departs from the average by more than
        // IMPACT_DEPARTURE_G is taken in at that distance; while the accelerometer is clean,
        // by more than its noise allows, and that ends the clean state at once.
        let mut disturbance_began = false;
        let input = if avg.gravity.is_running() {
            let previous = avg.gravity.output();
            let departure = f_world - previous;
            let n2 = departure.norm_squared();
            let limit2 = match state.clean.disturbance_limit2(n2, noise_power) {
                Some(clean_limit2) => {
                    disturbance_began = true;
                    clean_limit2
                }
                None => (IMPACT_DEPARTURE_G * STANDARD_GRAVITY_MPS2).powi(2),
            };
            if n2 > limit2 {
                previous + departure * (limit2 / n2).sqrt()
            } else {
                f_world
            }
        } else {
            f_world
        };
        let mean = avg.gravity.step(input, average, dt, warm_up_s);
        state
            .vibration
            .step(f_world - mean, gains.slow, gains.vibration);
        let vibration_power = state.vibration.power();
        let mean_norm = mean.norm();
        let a_norm = a.norm();
        let motion = state.turn.step(a, gains.body_mean, mean_norm);
        state
            .clean
            .observe_norm(a_norm - mean_norm, gains.vibration);
        let mut status = AttitudeStatus::empty();
        if state
            .vibration
            .disturbed(self.params.disturbed_threshold_mps2, mean_norm)
        {
            status |= AttitudeStatus::ACC_DISTURBED;
        }
        let at_rest = self.at_rest(w, a, dt, gains);
        let Some(residual) = tilt_residual(&mean) else {
            return status | AttitudeStatus::NO_ACC_UPDATE;
        };
        // The tilt's variance: the average's noise, and the drift that the horizontal bias's
        // uncertainty causes over the time the average looks back.
        let power = self.state.vibration.psd(dt, self.coeffs.acc_psd);
        let bias_var = self.horizontal_bias_var(&r);
        let tilt_var = AVERAGE_VARIANCE_PER_POWER * power / (tau * mean_norm * mean_norm)
            + bias_var * tau * tau;
        let state = &mut self.state;
        state.core.set_tilt(residual, tilt_var);

        let b = state.core.bias;
        let (rx, ry) = (r.row(0), r.row(1));
        let avg = &mut state.averages;
        let view = avg.bias_view.step(
            SVector::<f64, 8>::from([
                rx[0],
                rx[1],
                rx[2],
                ry[0],
                ry[1],
                ry[2],
                rx.dot(&b.transpose()),
                ry.dot(&b.transpose()),
            ]),
            average,
            dt,
            warm_up_s,
        );
        let rate = (w - state.core.bias).norm_squared();
        avg.rate_power += (rate - avg.rate_power) * gains.rate_power;
        if avg.gravity.is_running() {
            avg.running_s += dt;
        }
        // The corrections tell the bias only once the averages have run for a time constant:
        // before, their output still carries the warm-up's plain mean.
        let settled = avg.running_s >= tau;
        // The time constant follows its target over seconds, not sample by sample: the
        // disturbance power it is chosen on is itself noisy.
        let clean = state.clean.decide(
            disturbance_began,
            vibration_power,
            noise_power,
            motion.sustained,
        );
        let target = self.tau_level_for(power, mean_norm, bias_var, clean, motion.sustained);
        let avg = &mut self.state.averages;
        if disturbance_began {
            avg.tau_level_smooth = avg.tau_level_smooth.max(self.coeffs.disturbed_floor_level);
        }
        // Quick to look back longer (a disturbance has begun), slow to shorten again.
        let gain = if target > avg.tau_level_smooth {
            gains.tau_level_up
        } else if clean {
            gains.tau_level_clean
        } else {
            gains.tau_level
        };
        avg.tau_level_smooth += (target - avg.tau_level_smooth) * gain;
        if at_rest {
            // The observation is the rest test's mean rate, not the last sample: when a motion
            // starts, the test sees it only after a moment, and the mean has by then taken in
            // far less of it than the sample.
            let (mean, spread) = self
                .state
                .rest
                .as_ref()
                .map(|r| (r.gyro_mean(), r.gyro_var()))
                .unwrap_or((w, 0.0));
            let noise = (self.coeffs.gyro_var_rate + self.coeffs.rest_bias_psd) / dt + spread;
            self.state.core.apply_bias_observation(mean.into(), noise);
            status |= AttitudeStatus::AT_REST;
        } else if dt > 0.0 && settled && gains.motion_bias_var.is_finite() && !motion.turning {
            // (Not while the average is more than gravity: in a banked turn or a dash its
            // direction is off by the vehicle's own acceleration, and its corrections would
            // be learnt as a bias that then tilts the estimate after the turn.)
            // A bias error b̃ turns the estimate by −R·b̃ per second, and the average asks for
            // that turn back: −residual/dt + R·b̂ ≈ R·b, both averaged as the tilt is.
            let y = -residual / dt + Vector2::new(view[6], view[7]);
            let h = Matrix2x3::new(view[0], view[1], view[2], view[3], view[4], view[5]);
            self.state
                .core
                .apply_bias_rows(y, &h, gains.motion_bias_var);
        }
        status
    }
}

impl Keel {
    /// The variance of the bias about a horizontal world axis (their mean), (rad/s)²: the
    /// part of the bias that tilts the estimate.
    fn horizontal_bias_var(&self, r: &Matrix3<f64>) -> f64 {
        let p_bb = self
            .state
            .core
            .p
            .fixed_view::<3, 3>(BIAS, BIAS)
            .into_owned();
        // The first two diagonal entries of R·P·Rᵀ, without the rest of it.
        let (x, y) = (r.row(0).transpose(), r.row(1).transpose());
        0.5 * (x.dot(&(p_bb * x)) + y.dot(&(p_bb * y)))
    }

    /// The time-constant level for the next sample: the time constant of the complementary
    /// filter that weighs the accelerometer's disturbance PSD (`power`, (m/s²)²/Hz, seen
    /// against |g|) against the gyro's error growth (noise, scale error at the current rate,
    /// bias σ), √(R/Q), within the configured range.
    fn tau_level_for(
        &self,
        power: f64,
        gravity_norm: f64,
        bias_var: f64,
        clean: bool,
        sustained: bool,
    ) -> f64 {
        let r = power / (gravity_norm * gravity_norm);
        let q = self.coeffs.gyro_var_rate
            + self.params.gyro_scale_error.powi(2)
                * self.state.averages.rate_power
                * SCALE_ERROR_DRIFT_S
            + bias_var * BIAS_ERROR_DRIFT_S;
        let floor = if clean {
            0.0
        } else {
            self.coeffs.disturbed_floor_level
        };
        let top = (self.coeffs.tau_levels - 1) as f64;
        if sustained {
            return top;
        }
        // τ = √(r/q), as a level: 8·log2(τ/τ_min) = 4·log2(r/(q·τ_min²)).
        let ratio = r / (q * self.coeffs.tau_min_squared);
        if !(ratio.is_finite() && ratio > 0.0) {
            return floor;
        }
        (0.5 * TAU_LEVELS_PER_DOUBLING * fast_log2(ratio)).clamp(floor, top)
    }
}

/// log2 of a positive, finite `x`, to within 2e-5 (a ten-thousandth of a time-constant
/// level, which is smoothed over seconds and then rounded): the exponent, and a series for the
/// mantissa m ∈ [1, 2), ln m = 2·atanh((m − 1)/(m + 1)), taken to t⁷ (t ≤ 1/3). libm's `log2`
/// was 3 % of a step.
fn fast_log2(x: f64) -> f64 {
    const MANTISSA: u64 = (1 << 52) - 1;
    let bits = x.to_bits();
    let exponent = ((bits >> 52) & 0x7ff) as f64 - 1023.0;
    let m = f64::from_bits((bits & MANTISSA) | 1f64.to_bits());
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    exponent + t * (2.0 / std::f64::consts::LN_2) * (1.0 + t2 * (1.0 / 3.0 + t2 * (0.2 + t2 / 7.0)))
}

impl Estimator for Keel {
    fn name(&self) -> &'static str {
        "keel"
    }

    fn max_dt_s(&self) -> f64 {
        self.params.max_dt_s
    }

    fn initialise(&mut self, input: &Input) {
        self.state = State::new(
            ErrorState::from_first_sample(input.acc_mps2, self.params.initial_bias_sigma),
            self.coeffs.disturbed_floor_level,
        );
    }

    #[inline]
    fn predict(&mut self, gyro_radps: [f64; 3], dt_s: f64) {
        let rate = Vector3::from(gyro_radps) - self.state.core.bias;
        let scale_var = (self.params.gyro_scale_error * rate.norm()).powi(2);
        // A scale error is a rate error that lasts: per step it adds (s·|ω|·dt)², as a white
        // density it would vanish at high rates.
        let gyro_var_rate = self.coeffs.gyro_var_rate + scale_var * dt_s;
        self.state
            .core
            .predict(gyro_radps, dt_s, gyro_var_rate, self.coeffs.bias_var_rate);
        if self.coeffs.tilt_bias_var_rate > 0.0 && dt_s > 0.0 {
            // (I − u·uᵀ)·q·dt, u the vertical in the body frame: the horizontal plane's share,
            // while the vertical stays put.
            let core = &mut self.state.core;
            // Rᵀ·e_z from the quaternion: the third row of its rotation matrix.
            let (w, x, y, z) = (core.q.w, core.q.i, core.q.j, core.q.k);
            let up = Vector3::new(
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            );
            let q = self.coeffs.tilt_bias_var_rate * dt_s * self.state.steady.step(up, dt_s);
            if q > 0.0 {
                for i in 0..3 {
                    for j in i..3 {
                        let v = core.p[(BIAS + i, BIAS + j)] - up[i] * up[j] * q
                            + if i == j { q } else { 0.0 };
                        core.p[(BIAS + i, BIAS + j)] = v;
                        core.p[(BIAS + j, BIAS + i)] = v;
                    }
                }
            }
        }
    }

    fn correct(&mut self, input: &Input, dt_s: f64) -> AttitudeStatus {
        let gains = self.step_coeffs.for_step(&self.params, &self.coeffs, dt_s);
        let before = self.state.core.q;
        let mut status = match input.acc_mps2 {
            Some(acc) => self.correct_tilt(input.gyro_radps, acc, dt_s, &gains),
            None => {
                if let Some(rest) = &mut self.state.rest {
                    rest.interrupt();
                }
                AttitudeStatus::NO_ACC_UPDATE
            }
        };
        if let (Some(mag), true) = (input.mag, self.params.magnetometer) {
            status |= self.state.heading.correct(
                &mut self.state.core,
                mag,
                dt_s,
                gains.heading,
                &self.coeffs.heading,
            );
        }
        // The average lives in the estimate's world frame: every correction turns that frame,
        // and the average with it.
        let turn = self.state.core.q * before.inverse();
        self.state.averages.gravity.rotate(&turn);
        status
    }

    fn estimate(&self) -> Estimate {
        let mut e = self.state.core.estimate();
        e.vibration_mps2 = self.vibration_mps2() as f32;
        e
    }

    fn is_healthy(&self) -> bool {
        self.state.core.is_sane()
    }

    fn reset(&mut self) {
        self.state = State::new(
            ErrorState::unknown(self.params.initial_bias_sigma),
            self.coeffs.disturbed_floor_level,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::Filter;
    use crate::harness::{Harness, InputLimits};
    use crate::mekf::Mekf;
    use nalgebra::UnitQuaternion;
    use shared::frames::{inclination_between, rpy_from_quat, wrap_pi};
    use shared::{Attitude, ImuSample, SampleFlags};

    const RATE_HZ: f64 = 200.0;

    fn keel() -> Harness<Keel> {
        Harness::new(
            Keel::new(Params::default()).unwrap(),
            InputLimits::default(),
        )
    }

    /// A sample of a motion given by its truth `q` (body → ENU), body rate and world-frame
    /// linear acceleration.
    fn sample(
        k: u64,
        q: UnitQuaternion<f64>,
        rate: Vector3<f64>,
        lin_acc: Vector3<f64>,
    ) -> ImuSample {
        let f = q.inverse() * (lin_acc + Vector3::new(0.0, 0.0, STANDARD_GRAVITY_MPS2));
        let c = q.coords;
        ImuSample {
            seq: k,
            t_device_ns: (k as f64 * 1e9 / RATE_HZ) as u64,
            gyro_radps: rate.into(),
            acc_mps2: f.into(),
            reference_q: [c[3], c[0], c[1], c[2]],
            flags: SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE,
            ..ImuSample::default()
        }
    }

    fn inclination_deg(a: &Attitude, s: &ImuSample) -> f64 {
        inclination_between(a.q, s.reference_q).to_degrees()
    }

    #[test]
    fn a_turn_on_bias_of_several_degrees_per_second_is_learnt_at_rest_on_every_axis() {
        // GIVEN a sensor at rest, tilted, with a gyro bias of (3, −4, 5) °/s (beyond VQF's clip).
        let bias = Vector3::new(3.0, -4.0, 5.0) * std::f64::consts::PI / 180.0;
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let mut f = keel();
        let mut last = Attitude::default();
        // WHEN it has seen 20 s of samples
        for k in 0..(20.0 * RATE_HZ) as u64 {
            last = f.step(&sample(k, q, bias, Vector3::zeros()));
        }
        // THEN every axis of the bias is known to 0.05 °/s and the inclination is right.
        for i in 0..3 {
            let err = (last.gyro_bias_radps[i] - bias[i]).to_degrees().abs();
            assert!(err < 0.05, "axis {i}: {err} °/s off ({last:?})");
        }
        assert!(last.status.contains(AttitudeStatus::AT_REST));
        let up = inclination_between(last.q, sample(0, q, bias, Vector3::zeros()).reference_q);
        assert!(up.to_degrees() < 0.1, "{}°", up.to_degrees());
    }

    #[test]
    fn fast_log2_is_within_2e_5_of_log2() {
        let mut x = 1e-300;
        while x < 1e300 {
            for f in [1.0, 1.1, 1.5, 1.9, 1.999] {
                let v = x * f;
                assert!((fast_log2(v) - v.log2()).abs() < 2e-5, "{v}");
            }
            x *= 7.3;
        }
    }

    #[test]
    fn starts_from_the_first_accelerometer_sample_even_upside_down() {
        let q = UnitQuaternion::from_euler_angles(3.0, 0.4, -2.0);
        let s = sample(0, q, Vector3::zeros(), Vector3::zeros());
        let a = keel().step(&s);
        assert!(inclination_deg(&a, &s) < 1e-6);
        assert!(a.status.contains(AttitudeStatus::INITIALISED));
    }

    /// A coordinated turn at 12 m/s: 5 s level, a 3 s roll into `bank` rad (positive: right
    /// side down, a right turn), then `seconds` in the turn. Returns the worst inclination error
    /// in the turn, degrees.
    fn banked_turn(f: &mut dyn Filter, bank: f64, seconds: f64) -> f64 {
        let speed = 12.0;
        let (level, roll_in) = (5.0, 3.0);
        let mut worst: f64 = 0.0;
        let mut yaw = 0.0;
        for k in 0..((level + roll_in + seconds) * RATE_HZ) as u64 {
            let t = k as f64 / RATE_HZ;
            // Bank and its rate: a smooth step from 0 to `bank` over the roll-in.
            let x = ((t - level) / roll_in).clamp(0.0, 1.0);
            let phi = bank * x * x * (3.0 - 2.0 * x);
            let phi_rate = bank * 6.0 * x * (1.0 - x) / roll_in;
            // Coordinated: the lift (body z) balances gravity and the centripetal force.
            let yaw_rate = -STANDARD_GRAVITY_MPS2 * phi.tan() / speed;
            let q = UnitQuaternion::from_euler_angles(phi, 0.0, yaw);
            let rate = Vector3::new(phi_rate, 0.0, 0.0)
                + UnitQuaternion::from_euler_angles(phi, 0.0, 0.0).inverse()
                    * Vector3::new(0.0, 0.0, yaw_rate);
            // Towards the centre of the turn, on the right of the velocity.
            let centre = Vector3::new(yaw.sin(), -yaw.cos(), 0.0) * (yaw_rate.abs() * speed);
            let s = sample(k, q, rate, centre);
            let a = f.step(&s);
            if t >= level + roll_in {
                worst = worst.max(inclination_deg(&a, &s));
            }
            yaw += yaw_rate / RATE_HZ;
        }
        worst
    }

    #[test]
    fn a_sustained_banked_turn_tilts_keel_far_less_than_a_filter_that_trusts_gravity() {
        // GIVEN a 45° coordinated turn lasting 10 s: the accelerometer reads 1.41 g along the
        // body z, exactly as a level vehicle at rest would, only stronger.
        let bank = 45f64.to_radians();
        let mut k = keel();
        let mut m = Harness::new(
            Mekf::new(Default::default()).unwrap(),
            InputLimits::default(),
        );
        let (keel_worst, mekf_worst) = (
            banked_turn(&mut k, bank, 10.0),
            banked_turn(&mut m, bank, 10.0),
        );
        // THEN keel, which sees |a| ≠ g and so averages over its longest time constant, is
        // pulled less than half the bank angle, and clearly less than the fixed-trust filter.
        // (No filter that takes the accelerometer for gravity on average can do much better
        // over a turn longer than its average: that needs a model of the vehicle.)
        assert!(keel_worst < 22.5, "keel {keel_worst}°, mekf {mekf_worst}°");
        assert!(
            keel_worst < 0.75 * mekf_worst,
            "keel {keel_worst}°, mekf {mekf_worst}°"
        );
    }

    #[test]
    fn rotor_vibration_raises_the_vibration_measure_and_does_not_tilt_the_estimate() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.0);
        let mut f = keel();
        let mut quiet = 0.0f32;
        for k in 0..(20.0 * RATE_HZ) as u64 {
            let t = k as f64 / RATE_HZ;
            let mut s = sample(k, q, Vector3::zeros(), Vector3::zeros());
            if t >= 10.0 {
                // 87 Hz at 200 Hz: aliased to 87 Hz; 4 m/s² on every axis.
                let v = 4.0 * (std::f64::consts::TAU * 87.0 * t).sin();
                for (i, a) in s.acc_mps2.iter_mut().enumerate() {
                    *a += v * (1.0 + 0.3 * i as f64);
                }
            }
            let a = f.step(&s);
            if (k as f64) == 10.0 * RATE_HZ - 1.0 {
                quiet = a.vibration_mps2;
            }
            if t > 12.0 {
                assert!(a.vibration_mps2 > 10.0 * quiet.max(0.01), "{a:?}");
                assert!(
                    inclination_deg(&a, &s) < 0.5,
                    "{}°",
                    inclination_deg(&a, &s)
                );
            }
        }
    }

    #[test]
    fn the_magnetometer_gives_the_heading_and_a_disturbance_is_rejected() {
        // GIVEN a field of 1 a.u. dipping 60° towards north, and a vehicle yawed by 2 rad.
        let north = Vector3::new(0.0, 0.5, -0.866);
        let q = UnitQuaternion::from_euler_angles(0.2, -0.1, 2.0);
        let mut f = keel();
        for k in 0..(30.0 * RATE_HZ) as u64 {
            let t = k as f64 / RATE_HZ;
            let mut s = sample(k, q, Vector3::zeros(), Vector3::zeros());
            // From 15 s to 20 s a steel beam adds a field that turns the horizontal one by 90°.
            let steel = if (15.0..20.0).contains(&t) {
                Vector3::new(0.6, -0.5, 0.0)
            } else {
                Vector3::zeros()
            };
            s.mag_au = (q.inverse() * (north + steel)).into();
            s.flags |= SampleFlags::MAG;
            let a = f.step(&s);
            let yaw_err = wrap_pi(rpy_from_quat(a.q)[2] - 2.0).to_degrees().abs();
            assert!(a.status.contains(AttitudeStatus::HEADING_OBSERVED));
            if t > 1.0 {
                // THEN the heading is the truth's, and a 90° disturbance turns it by no more
                // than a couple of degrees before it is recognised.
                assert!(yaw_err < 2.0, "t {t}: heading {yaw_err}° off");
            }
            if (15.5..20.0).contains(&t) {
                assert!(a.status.contains(AttitudeStatus::MAG_DISTURBED), "t {t}");
            }
        }
    }
}
