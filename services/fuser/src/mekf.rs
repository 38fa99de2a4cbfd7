//! `mekf`: the plain multiplicative quaternion Kalman filter.
//!
//! The [`error_state`](crate::error_state) core with fixed trust in the accelerometer: gyro
//! strapdown with bias states, the full non-linear gravity observation on every sample whose |a|
//! is near g. No gimbal lock and right at any attitude, but it believes the accelerometer
//! whatever the vehicle does; `keel` is this filter plus everything a vehicle needs.
//!
//! Laid out as every filter here is: [`Params`] (tuning, physical units), [`Coeffs`] (derived
//! once), [`State`], and the steps [`predict`] and [`update_acc`] as functions of the three.
//!
//! ```
//! use fuser::mekf::{predict, update_acc, Coeffs, Params, State};
//! let p = Params::default();
//! let c = Coeffs::new(&p);
//! let x = State::unknown(p.initial_bias_sigma);
//! let x = predict(&p, &c, &x, [0.0, 0.0, 0.1], 0.01);
//! let (x, status) = update_acc(&p, &c, &x, [0.0, 0.0, 9.80665], 0.01);
//! assert!(status.is_empty());
//! assert!(x.quat().iter().all(|v| v.is_finite()));
//! ```

use crate::error_state::ErrorState;
use crate::harness::{Estimate, Estimator, Input};
use crate::params::{non_negative, positive, ParamError};
use serde::{Deserialize, Serialize};
use shared::frames::{STANDARD_GRAVITY_MPS2, V3};
use shared::AttitudeStatus;

/// Tuning of `mekf` (`[fuser.mekf]`). Noise parameters are densities, so the same values hold at
/// any sample rate; `attitude tune` measures the first three on a static recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Gyro white noise (angle random walk), rad/s/√Hz. Default 1e-3. Valid: > 0.
    pub gyro_noise_density: f64,
    /// Gyro bias instability, rad/s: how far the bias wanders over `bias_time_constant_s`.
    /// Default 3e-4 (0.017 °/s). Valid: ≥ 0.
    pub gyro_bias_instability: f64,
    /// Accelerometer white noise (velocity random walk), m/s²/√Hz. Default 2e-3. Valid: > 0.
    pub acc_noise_density: f64,
    /// Unmodelled acceleration (motion, vibration) treated as accelerometer noise, m/s²/√Hz.
    /// Default 0.5. Valid: ≥ 0.
    pub motion_acc_density: f64,
    /// Time over which the bias wanders by `gyro_bias_instability`, s. Default 100. Valid: > 0.
    pub bias_time_constant_s: f64,
    /// Initial standard deviation of each gyro bias, rad/s. Default 0.1 (5.7 °/s). Valid: > 0.
    pub initial_bias_sigma: f64,
    /// Accelerometer updates are skipped when |a| is outside `g·(1 ± this)`. Default 0.5.
    /// Valid: ≥ 0.
    pub acc_gate_fraction: f64,
    /// Longest prediction step, s. Default 0.1. Valid: > 0.
    pub max_dt_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            gyro_noise_density: 1e-3,
            gyro_bias_instability: 3e-4,
            acc_noise_density: 2e-3,
            motion_acc_density: 0.5,
            bias_time_constant_s: 100.0,
            initial_bias_sigma: 0.1,
            acc_gate_fraction: 0.5,
            max_dt_s: 0.1,
        }
    }
}

impl Params {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("mekf.gyro_noise_density", self.gyro_noise_density)?;
        non_negative("mekf.gyro_bias_instability", self.gyro_bias_instability)?;
        positive("mekf.acc_noise_density", self.acc_noise_density)?;
        non_negative("mekf.motion_acc_density", self.motion_acc_density)?;
        positive("mekf.bias_time_constant_s", self.bias_time_constant_s)?;
        positive("mekf.initial_bias_sigma", self.initial_bias_sigma)?;
        non_negative("mekf.acc_gate_fraction", self.acc_gate_fraction)?;
        positive("mekf.max_dt_s", self.max_dt_s)
    }
}

/// Values derived once from [`Params`], never written by a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coeffs {
    /// Gyro noise PSD, rad²/s.
    pub gyro_var_rate: f64,
    /// Bias random walk, (rad/s)²/s.
    pub bias_var_rate: f64,
    /// Accelerometer noise PSD, the sensor's and the unmodelled motion's, (m/s²)²/Hz.
    pub acc_psd: f64,
    /// |a|² bounds of the gate, (m/s²)².
    pub acc_norm2_bounds: (f64, f64),
}

impl Coeffs {
    /// Derives the coefficients.
    pub fn new(p: &Params) -> Self {
        let lo = (STANDARD_GRAVITY_MPS2 * (1.0 - p.acc_gate_fraction)).max(0.0);
        let hi = STANDARD_GRAVITY_MPS2 * (1.0 + p.acc_gate_fraction);
        Self {
            gyro_var_rate: p.gyro_noise_density.powi(2),
            bias_var_rate: p.gyro_bias_instability.powi(2) / p.bias_time_constant_s,
            acc_psd: p.acc_noise_density.powi(2) + p.motion_acc_density.powi(2),
            acc_norm2_bounds: (lo * lo, hi * hi),
        }
    }
}

/// Everything that changes per sample: the error-state core (orientation, gyro bias and their
/// covariance).
pub type State = ErrorState;

/// Gyro prediction over `dt_s` seconds (from `t_device_ns`, never the host clock).
pub fn predict(_p: &Params, c: &Coeffs, x: &State, gyro_radps: V3, dt_s: f64) -> State {
    let mut next = *x;
    next.predict(gyro_radps, dt_s, c.gyro_var_rate, c.bias_var_rate);
    next
}

/// Accelerometer correction `dt_s` after the last sample, gated on |a|: the state after it and
/// [`AttitudeStatus`] bits (`NO_ACC_UPDATE` when the sample was not used).
pub fn update_acc(
    _p: &Params,
    c: &Coeffs,
    x: &State,
    acc_mps2: V3,
    dt_s: f64,
) -> (State, AttitudeStatus) {
    let norm2 = acc_mps2[0] * acc_mps2[0] + acc_mps2[1] * acc_mps2[1] + acc_mps2[2] * acc_mps2[2];
    let (lo, hi) = c.acc_norm2_bounds;
    if !(norm2 >= lo && norm2 <= hi && norm2 > 0.0 && dt_s > 0.0) {
        return (*x, AttitudeStatus::NO_ACC_UPDATE);
    }
    let Some(inn) = x.tilt_innovation(acc_mps2) else {
        return (*x, AttitudeStatus::NO_ACC_UPDATE);
    };
    // A density over a step of dt is a variance of density²/dt; as an angle, over |a|².
    let r = c.acc_psd / dt_s / norm2;
    let mut next = *x;
    if next.apply_tilt(&inn, r) {
        (next, AttitudeStatus::empty())
    } else {
        (*x, AttitudeStatus::NO_ACC_UPDATE)
    }
}

/// The filter: its parameters, their coefficients and the state, stepped by [`predict`] and
/// [`update_acc`].
#[derive(Debug, Clone)]
pub struct Mekf {
    params: Params,
    coeffs: Coeffs,
    state: State,
}

impl Mekf {
    /// The filter before its first sample.
    pub fn new(params: Params) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            coeffs: Coeffs::new(&params),
            state: ErrorState::unknown(params.initial_bias_sigma),
            params,
        })
    }

    /// The error-state core (for inspection).
    pub fn state(&self) -> &ErrorState {
        &self.state
    }
}

impl Estimator for Mekf {
    fn name(&self) -> &'static str {
        "mekf"
    }

    fn max_dt_s(&self) -> f64 {
        self.params.max_dt_s
    }

    fn initialise(&mut self, input: &Input) {
        self.state = ErrorState::from_first_sample(input.acc_mps2, self.params.initial_bias_sigma);
    }

    fn predict(&mut self, gyro_radps: [f64; 3], dt_s: f64) {
        self.state = predict(&self.params, &self.coeffs, &self.state, gyro_radps, dt_s);
    }

    fn correct(&mut self, input: &Input, dt_s: f64) -> AttitudeStatus {
        let Some(acc) = input.acc_mps2 else {
            return AttitudeStatus::NO_ACC_UPDATE;
        };
        let (next, status) = update_acc(&self.params, &self.coeffs, &self.state, acc, dt_s);
        self.state = next;
        status
    }

    fn estimate(&self) -> Estimate {
        self.state.estimate()
    }

    fn is_healthy(&self) -> bool {
        self.state.is_sane()
    }

    fn reset(&mut self) {
        self.state = ErrorState::unknown(self.params.initial_bias_sigma);
    }
}
