//! `keel-v1`: the default filter until 2026-12-22 (recorded as `keel`), kept exactly as it was
//! so that the recordings made with it are still reproduced bit for bit (`verify`, `export`).
//! A recording whose `keel` parameters are this filter's is read as `keel-v1`. It is not for
//! new runs: in sustained motion its disturbance measure switches the accelerometer off, and
//! it then drifts on the gyro ([`keel`](crate::keel) fixes that).
//!
//! The [`error_state`](crate::error_state) quaternion core plus what a vehicle needs around it.
//!
//! - **Adaptive accelerometer trust.** The accelerometer is a gravity sensor only on average: the
//!   filter measures how much it departs from its own recent mean (the *disturbance*: vibration,
//!   linear acceleration, impacts; `vibration_mps2` in `/attitude/detail`) and adds that power,
//!   as a correlated noise of time constant `disturbance_time_constant_s`, to the measurement
//!   noise. A vibrating or manoeuvring vehicle leans on its gyro; a quiet one on gravity.
//!   Innovations beyond `acc_gate_sigma` (impacts) are skipped, for at most
//!   `acc_max_rejection_s`, after which the filter trusts the accelerometer again (recovery).
//! - **Bias learning in motion and at rest, with no clip.** The gyro biases are Kalman states
//!   whose initial σ covers turn-on biases of several °/s; gravity observes the two horizontal
//!   axes at any attitude. At rest (gyro and accelerometer steady for `rest_min_s`), the gyro
//!   itself observes all three.
//! - **Initialisation from the first sample**: the inclination from the accelerometer, the
//!   heading from the magnetometer when there is one.
//! - **Magnetometer heading with disturbance rejection** when the samples carry a field: the
//!   field's norm and dip are learnt; a field whose norm or dip departs from them, or whose
//!   heading disagrees with the gyro beyond `mag_gate_sigma`, is not used, for at most
//!   `mag_max_rejection_s`, after which the new field is accepted as the reference.
//!
//! Every parameter has a physical unit and none depends on the sample rate.
//!
//! ```
//! use fuser::keel_v1::{Keel, Params};
//! let filter = Keel::new(Params::default()).unwrap();
//! # let _ = filter;
//! ```

use crate::error_state::{heading_residual, ErrorState, BIAS, HEADING};
use crate::harness::{Estimate, Estimator, Input};
use crate::params::{non_negative, positive, ParamError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use shared::frames::STANDARD_GRAVITY_MPS2;
use shared::AttitudeStatus;

/// Tuning of `keel` (`[fuser.keel]`). The defaults hold for an MTi and for a hobby-grade MEMS
/// IMU alike; `attitude tune` measures the first three on a static recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Gyro white noise (angle random walk), rad/s/√Hz. Default 1e-3 (above most MEMS gyros, to
    /// cover timing and scale errors). Valid: > 0.
    pub gyro_noise_density: f64,
    /// Gyro scale and misalignment error, as a fraction of the rate: uncertainty that grows
    /// with the rotation speed. Default 0.005. Valid: ≥ 0.
    pub gyro_scale_error: f64,
    /// Gyro bias instability, rad/s: how far the bias wanders over `bias_time_constant_s`.
    /// Default 3e-4 (0.017 °/s). Valid: ≥ 0.
    pub gyro_bias_instability: f64,
    /// Time over which the bias wanders by `gyro_bias_instability`, s. Default 100. Valid: > 0.
    pub bias_time_constant_s: f64,
    /// Initial standard deviation of each gyro bias, rad/s. Default 0.1 (5.7 °/s): a turn-on
    /// bias of several °/s is learnt, and none is clipped. Valid: > 0.
    pub initial_bias_sigma: f64,
    /// Accelerometer white noise (velocity random walk), m/s²/√Hz. Default 2e-3. Valid: > 0.
    pub acc_noise_density: f64,
    /// Unmodelled acceleration always present, m/s²/√Hz. Default 0.3. Valid: ≥ 0.
    pub motion_acc_density: f64,
    /// How much of the measured disturbance power counts as accelerometer noise (1 = all of
    /// it). Default 2. Valid: ≥ 0.
    pub disturbance_gain: f64,
    /// Time constant of the accelerometer mean the disturbance is measured against, and of the
    /// disturbance power itself, s. Default 0.5. Valid: > 0.
    pub disturbance_time_constant_s: f64,
    /// How much a lasting departure of |a| from g counts as accelerometer noise (a banked
    /// turn reads g/cos(bank) along the body z, a dash adds its acceleration): the squared
    /// departure of the accelerometer mean's norm, times `disturbance_time_constant_s`, times
    /// this. Default 50. Valid: ≥ 0.
    pub norm_disturbance_gain: f64,
    /// Accelerometer innovations beyond this many standard deviations are skipped (impacts).
    /// Default 6. Valid: > 0.
    pub acc_gate_sigma: f64,
    /// Longest run of skipped accelerometer samples before they are used again, s. Default 2.
    /// Valid: ≥ 0.
    pub acc_max_rejection_s: f64,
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
    /// manoeuvre. Default 0. Valid: ≥ 0.
    pub rest_smoothing_s: f64,
    /// Use the magnetometer for heading when samples carry a field. Default true.
    pub magnetometer: bool,
    /// Heading noise of the magnetometer, rad·√s (rad/√Hz). Default 0.05. Valid: > 0.
    pub mag_noise_density: f64,
    /// A field whose norm departs from the learnt one by more than this fraction is a
    /// disturbance. Default 0.1. Valid: > 0.
    pub mag_norm_tolerance: f64,
    /// A field whose dip departs from the learnt one by more than this is a disturbance, rad.
    /// Default 0.175 (10°). Valid: > 0.
    pub mag_dip_tolerance_rad: f64,
    /// Heading innovations beyond this many standard deviations are a disturbance. Default 5.
    /// Valid: > 0.
    pub mag_gate_sigma: f64,
    /// Longest disturbance before the new field becomes the reference, s. Default 30. Valid: ≥ 0.
    pub mag_max_rejection_s: f64,
    /// Longest prediction step, s. Default 0.1. Valid: > 0.
    pub max_dt_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            gyro_noise_density: 1e-3,
            gyro_scale_error: 0.005,
            gyro_bias_instability: 3e-4,
            bias_time_constant_s: 100.0,
            initial_bias_sigma: 0.1,
            acc_noise_density: 2e-3,
            motion_acc_density: 0.3,
            disturbance_gain: 2.0,
            disturbance_time_constant_s: 0.5,
            norm_disturbance_gain: 50.0,
            acc_gate_sigma: 6.0,
            acc_max_rejection_s: 2.0,
            rest_gyro_threshold_radps: 0.035,
            rest_acc_threshold_mps2: 0.5,
            rest_min_s: 1.5,
            rest_time_constant_s: 0.5,
            rest_bias_sigma: 1e-2,
            rest_smoothing_s: 0.0,
            magnetometer: true,
            mag_noise_density: 0.05,
            mag_norm_tolerance: 0.1,
            mag_dip_tolerance_rad: 10f64.to_radians(),
            mag_gate_sigma: 5.0,
            mag_max_rejection_s: 30.0,
            max_dt_s: 0.1,
        }
    }
}

impl Params {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("keel-v1.gyro_noise_density", self.gyro_noise_density)?;
        non_negative("keel-v1.gyro_scale_error", self.gyro_scale_error)?;
        non_negative("keel-v1.gyro_bias_instability", self.gyro_bias_instability)?;
        positive("keel-v1.bias_time_constant_s", self.bias_time_constant_s)?;
        positive("keel-v1.initial_bias_sigma", self.initial_bias_sigma)?;
        positive("keel-v1.acc_noise_density", self.acc_noise_density)?;
        non_negative("keel-v1.motion_acc_density", self.motion_acc_density)?;
        non_negative("keel-v1.disturbance_gain", self.disturbance_gain)?;
        positive(
            "keel-v1.disturbance_time_constant_s",
            self.disturbance_time_constant_s,
        )?;
        non_negative("keel-v1.norm_disturbance_gain", self.norm_disturbance_gain)?;
        positive("keel-v1.acc_gate_sigma", self.acc_gate_sigma)?;
        non_negative("keel-v1.acc_max_rejection_s", self.acc_max_rejection_s)?;
        non_negative(
            "keel-v1.rest_gyro_threshold_radps",
            self.rest_gyro_threshold_radps,
        )?;
        non_negative(
            "keel-v1.rest_acc_threshold_mps2",
            self.rest_acc_threshold_mps2,
        )?;
        positive("keel-v1.rest_min_s", self.rest_min_s)?;
        positive("keel-v1.rest_time_constant_s", self.rest_time_constant_s)?;
        non_negative("keel-v1.rest_bias_sigma", self.rest_bias_sigma)?;
        non_negative("keel-v1.rest_smoothing_s", self.rest_smoothing_s)?;
        positive("keel-v1.mag_noise_density", self.mag_noise_density)?;
        positive("keel-v1.mag_norm_tolerance", self.mag_norm_tolerance)?;
        positive("keel-v1.mag_dip_tolerance_rad", self.mag_dip_tolerance_rad)?;
        positive("keel-v1.mag_gate_sigma", self.mag_gate_sigma)?;
        non_negative("keel-v1.mag_max_rejection_s", self.mag_max_rejection_s)?;
        positive("keel-v1.max_dt_s", self.max_dt_s)
    }
}

/// Values derived once from [`Params`], never written by an update.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coeffs {
    /// Gyro noise PSD, rad²/s.
    gyro_var_rate: f64,
    /// Bias random walk, (rad/s)²/s.
    bias_var_rate: f64,
    /// Accelerometer noise PSD always present, (m/s²)²/Hz.
    acc_psd: f64,
    /// PSD per unit of measured disturbance power, s.
    disturbance_psd_per_power: f64,
    /// PSD per squared departure of |a| from g, s.
    norm_psd_per_power: f64,
    /// Squared gates.
    acc_gate2: f64,
    mag_gate2: f64,
    /// PSD of what a rest phase may hide, (rad/s)²·s.
    rest_bias_psd: f64,
    /// Magnetometer heading PSD, rad²·s.
    mag_psd: f64,
}

impl Coeffs {
    fn new(p: &Params) -> Self {
        Self {
            gyro_var_rate: p.gyro_noise_density.powi(2),
            bias_var_rate: p.gyro_bias_instability.powi(2) / p.bias_time_constant_s,
            acc_psd: p.acc_noise_density.powi(2) + p.motion_acc_density.powi(2),
            disturbance_psd_per_power: p.disturbance_gain * p.disturbance_time_constant_s,
            norm_psd_per_power: p.norm_disturbance_gain * p.disturbance_time_constant_s,
            acc_gate2: p.acc_gate_sigma.powi(2),
            mag_gate2: p.mag_gate_sigma.powi(2),
            rest_bias_psd: p.rest_bias_sigma.powi(2) * p.rest_time_constant_s,
            mag_psd: p.mag_noise_density.powi(2),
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

/// The low-pass gains for one step length: computed again only when `dt` changes (it rarely
/// does), since three `exp` calls would be a fifth of a step's cost.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Gains {
    dt: f64,
    disturbance: f64,
    rest: f64,
    rest_smooth: f64,
    /// Of the learnt magnetic reference (ten times the longest rejection).
    mag_reference: f64,
}

impl Gains {
    fn for_step(&mut self, p: &Params, dt: f64) -> Self {
        if dt != self.dt {
            *self = Self {
                dt,
                disturbance: lowpass_gain(dt, p.disturbance_time_constant_s),
                rest: lowpass_gain(dt, p.rest_time_constant_s),
                rest_smooth: if p.rest_smoothing_s > 0.0 {
                    lowpass_gain(dt, p.rest_smoothing_s)
                } else {
                    1.0
                },
                mag_reference: lowpass_gain(
                    dt,
                    REFERENCE_MEMORY_PER_REJECTION * p.mag_max_rejection_s.max(MIN_REJECTION_S),
                ),
            };
        }
        *self
    }
}

const NO_GAINS: Gains = Gains {
    dt: 0.0,
    disturbance: 0.0,
    rest: 0.0,
    rest_smooth: 0.0,
    mag_reference: 0.0,
};

/// How much longer than the longest rejection the learnt magnetic reference remembers: a
/// reference that followed every field within a rejection's time would follow the disturbance.
const REFERENCE_MEMORY_PER_REJECTION: f64 = 10.0;
/// The rejection time that memory is reckoned from when `mag_max_rejection_s` is shorter, s:
/// with no rejection at all the reference must still not follow each sample.
const MIN_REJECTION_S: f64 = 1.0;
/// `ACC_DISTURBED` while the disturbance's PSD exceeds the sensor's own noise PSD this many
/// times: below it the departure is the noise, estimated noisily.
const DISTURBED_PSD_FACTOR: f64 = 10.0;
/// How many standard deviations of the bias a rest phase's mean rate may be away from the bias
/// estimate: beyond that the steadiness is a steady turn, not rest.
const REST_BIAS_SIGMAS: f64 = 3.0;
/// The step the first field's variance is reckoned over when it has none (the first sample),
/// s: a millisecond, not zero, which would make the variance infinite.
const FIRST_FIELD_MIN_DT_S: f64 = 1e-3;

/// The learnt magnetic reference: norm and dip of the undisturbed field.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MagReference {
    norm: f64,
    dip_rad: f64,
}

/// Everything `keel` keeps besides the error-state core.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Monitors {
    /// Accelerometer mean, m/s².
    acc_mean: Vector3<f64>,
    /// Power of the accelerometer's departure from its mean, (m/s²)².
    disturbance_power: f64,
    /// Seconds of accelerometer samples skipped in a row.
    acc_rejected_s: f64,
    /// Rest test: the signals with vibration filtered out, and their means.
    rest_gyro_smooth: Vector3<f64>,
    rest_acc_smooth: Vector3<f64>,
    rest_gyro_mean: Vector3<f64>,
    rest_acc_mean: Vector3<f64>,
    /// Variance of the gyro about its mean, (rad/s)² per axis.
    rest_gyro_var: f64,
    /// Seconds the rest test has held.
    rest_s: f64,
    mag_reference: Option<MagReference>,
    /// Seconds of magnetometer samples rejected in a row.
    mag_rejected_s: f64,
    /// Mean heading residual, rad: a disturbance shows in it long before a single sample, whose
    /// noise is large, stands out.
    mag_residual_mean: f64,
}

impl Monitors {
    fn new(acc: Option<[f64; 3]>, gyro: [f64; 3]) -> Self {
        let acc = acc.map(Vector3::from).unwrap_or_else(Vector3::zeros);
        Self {
            acc_mean: acc,
            disturbance_power: 0.0,
            acc_rejected_s: 0.0,
            rest_gyro_smooth: Vector3::from(gyro),
            rest_acc_smooth: acc,
            rest_gyro_mean: Vector3::from(gyro),
            rest_acc_mean: acc,
            rest_gyro_var: 0.0,
            rest_s: 0.0,
            mag_reference: None,
            mag_rejected_s: 0.0,
            mag_residual_mean: 0.0,
        }
    }
}

/// The default filter.
#[derive(Debug, Clone)]
pub struct Keel {
    params: Params,
    coeffs: Coeffs,
    state: ErrorState,
    monitors: Monitors,
    gains: Gains,
}

impl Keel {
    /// The filter before its first sample.
    pub fn new(params: Params) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            coeffs: Coeffs::new(&params),
            state: ErrorState::unknown(params.initial_bias_sigma),
            monitors: Monitors::new(None, [0.0; 3]),
            gains: NO_GAINS,
            params,
        })
    }

    /// The error-state core (for inspection).
    pub fn state(&self) -> &ErrorState {
        &self.state
    }

    /// The accelerometer disturbance, m/s² RMS.
    pub fn vibration_mps2(&self) -> f64 {
        self.monitors.disturbance_power.sqrt()
    }

    fn correct_acc(&mut self, acc: [f64; 3], dt: f64, gains: Gains) -> AttitudeStatus {
        let m = &mut self.monitors;
        let a = Vector3::from(acc);
        let k = gains.disturbance;
        m.acc_mean += (a - m.acc_mean) * k;
        let departure = (a - m.acc_mean).norm_squared();
        m.disturbance_power += (departure - m.disturbance_power) * k;
        let norm2 = a.norm_squared();
        if !(norm2 > 0.0 && dt > 0.0) {
            return AttitudeStatus::NO_ACC_UPDATE;
        }
        let Some(inn) = self.state.tilt_innovation(acc) else {
            return AttitudeStatus::NO_ACC_UPDATE;
        };
        let norm_departure = m.acc_mean.norm() - STANDARD_GRAVITY_MPS2;
        let disturbance_psd = self.coeffs.disturbance_psd_per_power * m.disturbance_power
            + self.coeffs.norm_psd_per_power * norm_departure * norm_departure;
        let psd = self.coeffs.acc_psd + disturbance_psd;
        let r = psd / dt / norm2;
        let mut status = AttitudeStatus::empty();
        if disturbance_psd > DISTURBED_PSD_FACTOR * self.coeffs.acc_psd {
            status |= AttitudeStatus::ACC_DISTURBED;
        }
        let Some(s_inv) = inn.inverse_covariance(r) else {
            return status | AttitudeStatus::NO_ACC_UPDATE;
        };
        if inn.nis(&s_inv) > self.coeffs.acc_gate2
            && m.acc_rejected_s < self.params.acc_max_rejection_s
        {
            m.acc_rejected_s += dt;
            return status | AttitudeStatus::NO_ACC_UPDATE | AttitudeStatus::ACC_DISTURBED;
        }
        m.acc_rejected_s = 0.0;
        self.state.apply_tilt_with(&inn, &s_inv);
        status
    }

    fn correct_rest(
        &mut self,
        gyro: [f64; 3],
        acc: Option<[f64; 3]>,
        dt: f64,
        gains: Gains,
    ) -> AttitudeStatus {
        let p = &self.params;
        let m = &mut self.monitors;
        let Some(acc) = acc else {
            m.rest_s = 0.0;
            return AttitudeStatus::empty();
        };
        // The test compares the signals (smoothed over `rest_smoothing_s`, if asked) with their
        // means.
        let (k, k_smooth) = (gains.rest, gains.rest_smooth);
        let (w, a) = (Vector3::from(gyro), Vector3::from(acc));
        m.rest_gyro_smooth += (w - m.rest_gyro_smooth) * k_smooth;
        m.rest_acc_smooth += (a - m.rest_acc_smooth) * k_smooth;
        m.rest_gyro_mean += (m.rest_gyro_smooth - m.rest_gyro_mean) * k;
        m.rest_acc_mean += (m.rest_acc_smooth - m.rest_acc_mean) * k;
        // The bias observation's noise is the raw gyro's spread, vibration included.
        m.rest_gyro_var += ((w - m.rest_gyro_mean).norm_squared() / 3.0 - m.rest_gyro_var) * k;
        let steady = (m.rest_gyro_smooth - m.rest_gyro_mean).norm_squared()
            <= p.rest_gyro_threshold_radps.powi(2)
            && (m.rest_acc_smooth - m.rest_acc_mean).norm_squared()
                <= p.rest_acc_threshold_mps2.powi(2);
        // Steady is not enough: a steady spin about the vertical is steady too. The mean rate
        // must also be one the bias could explain, within three of its standard deviations.
        let steady = steady
            && (0..3).all(|i| {
                let sigma = self.state.p[(BIAS + i, BIAS + i)].max(0.0).sqrt();
                (m.rest_gyro_mean[i] - self.state.bias[i]).abs()
                    <= p.rest_gyro_threshold_radps + REST_BIAS_SIGMAS * sigma
            });
        m.rest_s = if steady { m.rest_s + dt } else { 0.0 };
        if m.rest_s < p.rest_min_s || dt <= 0.0 {
            return AttitudeStatus::empty();
        }
        let r = (self.coeffs.gyro_var_rate + self.coeffs.rest_bias_psd) / dt + m.rest_gyro_var;
        self.state.apply_bias_observation(gyro, r);
        AttitudeStatus::AT_REST
    }

    fn correct_mag(&mut self, mag: [f64; 3], dt: f64, gains: Gains) -> AttitudeStatus {
        let m_world = self.state.to_world(mag);
        let norm = m_world.norm();
        if norm.is_nan() || norm <= 0.0 {
            return AttitudeStatus::empty();
        }
        let dip = (m_world.z / norm).clamp(-1.0, 1.0).asin();
        let Some(residual) = heading_residual(&self.state.q, mag) else {
            return AttitudeStatus::empty();
        };
        let p = self.params;
        let mon = &mut self.monitors;
        let Some(reference) = mon.mag_reference else {
            // The first field: it defines north.
            self.state.rotate_heading(residual);
            let r = self.coeffs.mag_psd / dt.max(FIRST_FIELD_MIN_DT_S);
            self.state.p[(HEADING, HEADING)] = r;
            mon.mag_reference = Some(MagReference { norm, dip_rad: dip });
            return AttitudeStatus::HEADING_OBSERVED;
        };
        if dt <= 0.0 {
            return AttitudeStatus::HEADING_OBSERVED;
        }
        let r = self.coeffs.mag_psd / dt;
        mon.mag_residual_mean += (residual - mon.mag_residual_mean) * gains.disturbance;
        // The mean's variance: the heading's own, plus the noise averaged over the mean's time
        // constant.
        let mean_var = self.state.p[(HEADING, HEADING)]
            + self.coeffs.mag_psd / (2.0 * p.disturbance_time_constant_s);
        let disturbed = (norm / reference.norm - 1.0).abs() > p.mag_norm_tolerance
            || (dip - reference.dip_rad).abs() > p.mag_dip_tolerance_rad
            || mon.mag_residual_mean.powi(2) > self.coeffs.mag_gate2 * mean_var;
        if disturbed && mon.mag_rejected_s < p.mag_max_rejection_s {
            mon.mag_rejected_s += dt;
            return AttitudeStatus::HEADING_OBSERVED | AttitudeStatus::MAG_DISTURBED;
        }
        if disturbed {
            // Disturbed for too long: the field has changed for good. Take it as it is now, with
            // a heading uncertainty that lets the filter follow it.
            mon.mag_reference = Some(MagReference { norm, dip_rad: dip });
            let p22 = &mut self.state.p[(HEADING, HEADING)];
            *p22 = p22.max(mon.mag_residual_mean.powi(2));
        } else {
            let k = gains.mag_reference;
            mon.mag_reference = Some(MagReference {
                norm: reference.norm + (norm - reference.norm) * k,
                dip_rad: reference.dip_rad + (dip - reference.dip_rad) * k,
            });
        }
        mon.mag_rejected_s = 0.0;
        self.state.apply_heading(residual, r);
        AttitudeStatus::HEADING_OBSERVED
    }
}

impl Estimator for Keel {
    fn name(&self) -> &'static str {
        "keel-v1"
    }

    fn max_dt_s(&self) -> f64 {
        self.params.max_dt_s
    }

    fn initialise(&mut self, input: &Input) {
        self.state = ErrorState::from_first_sample(input.acc_mps2, self.params.initial_bias_sigma);
        self.monitors = Monitors::new(input.acc_mps2, input.gyro_radps);
    }

    fn predict(&mut self, gyro_radps: [f64; 3], dt_s: f64) {
        let rate = Vector3::from(gyro_radps) - self.state.bias;
        let scale_var = (self.params.gyro_scale_error * rate.norm()).powi(2);
        // A scale error is a rate error that lasts: per step it adds (s·|ω|·dt)², as a white
        // density it would vanish at high rates.
        let gyro_var_rate = self.coeffs.gyro_var_rate + scale_var * dt_s;
        self.state
            .predict(gyro_radps, dt_s, gyro_var_rate, self.coeffs.bias_var_rate);
    }

    fn correct(&mut self, input: &Input, dt_s: f64) -> AttitudeStatus {
        let gains = self.gains.for_step(&self.params, dt_s);
        let mut status = match input.acc_mps2 {
            Some(acc) => self.correct_acc(acc, dt_s, gains),
            None => AttitudeStatus::NO_ACC_UPDATE,
        };
        status |= self.correct_rest(input.gyro_radps, input.acc_mps2, dt_s, gains);
        if let (Some(mag), true) = (input.mag, self.params.magnetometer) {
            status |= self.correct_mag(mag, dt_s, gains);
        }
        status
    }

    fn estimate(&self) -> Estimate {
        let mut e = self.state.estimate();
        e.vibration_mps2 = self.vibration_mps2() as f32;
        e
    }

    fn is_healthy(&self) -> bool {
        self.state.is_sane()
    }

    fn reset(&mut self) {
        self.state = ErrorState::unknown(self.params.initial_bias_sigma);
        self.monitors = Monitors::new(None, [0.0; 3]);
    }
}
