//! `mekf`: the plain multiplicative quaternion Kalman filter.
//!
//! The [`error_state`](crate::error_state) core with fixed trust in the accelerometer: gyro
//! strapdown with bias states, the full non-linear gravity observation on every sample whose |a|
//! is near g. No gimbal lock and right at any attitude, but it believes the accelerometer
//! whatever the vehicle does; `keel` is this filter plus everything a vehicle needs.
//!
//! ```
//! use fuser::mekf::{Mekf, Params};
//! let filter = Mekf::new(Params::default()).unwrap();
//! # let _ = filter;
//! ```

use crate::error_state::ErrorState;
use crate::harness::{Estimate, Estimator, Input};
use crate::params::{non_negative, positive, ParamError};
use serde::{Deserialize, Serialize};
use shared::frames::STANDARD_GRAVITY_MPS2;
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

/// The filter's state and its derived coefficients.
#[derive(Debug, Clone)]
pub struct Mekf {
    params: Params,
    /// Gyro noise PSD, rad²/s.
    gyro_var_rate: f64,
    /// Bias random walk, (rad/s)²/s.
    bias_var_rate: f64,
    /// Accelerometer noise PSD, (m/s²)²/Hz.
    acc_psd: f64,
    /// |a|² bounds of the gate, (m/s²)².
    acc_norm2_bounds: (f64, f64),
    state: ErrorState,
}

impl Mekf {
    /// The filter before its first sample.
    pub fn new(params: Params) -> Result<Self, ParamError> {
        params.validate()?;
        let lo = (STANDARD_GRAVITY_MPS2 * (1.0 - params.acc_gate_fraction)).max(0.0);
        let hi = STANDARD_GRAVITY_MPS2 * (1.0 + params.acc_gate_fraction);
        Ok(Self {
            gyro_var_rate: params.gyro_noise_density.powi(2),
            bias_var_rate: params.gyro_bias_instability.powi(2) / params.bias_time_constant_s,
            acc_psd: params.acc_noise_density.powi(2) + params.motion_acc_density.powi(2),
            acc_norm2_bounds: (lo * lo, hi * hi),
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
        self.state
            .predict(gyro_radps, dt_s, self.gyro_var_rate, self.bias_var_rate);
    }

    fn correct(&mut self, input: &Input, dt_s: f64) -> u32 {
        let Some(acc) = input.acc_mps2 else {
            return AttitudeStatus::NO_ACC_UPDATE;
        };
        let norm2 = acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2];
        let (lo, hi) = self.acc_norm2_bounds;
        if !(norm2 >= lo && norm2 <= hi && norm2 > 0.0 && dt_s > 0.0) {
            return AttitudeStatus::NO_ACC_UPDATE;
        }
        let Some(inn) = self.state.tilt_innovation(acc) else {
            return AttitudeStatus::NO_ACC_UPDATE;
        };
        // A density over a step of dt is a variance of density²/dt; as an angle, over |a|².
        let r = self.acc_psd / dt_s / norm2;
        if self.state.apply_tilt(&inn, r) {
            0
        } else {
            AttitudeStatus::NO_ACC_UPDATE
        }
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
