//! The paper's filter, equations (1)–(13) as written (Rao, Liu, Chen 2015; `PAPER.md`).
//!
//! State `x = [θ, φ, γ, b1, b2, b3]` in the paper's axes (x forward, y up, z right): pitch
//! (nose up), yaw, roll (right side down) in rad, and the three gyro biases in rad/s.
//! Prediction integrates `D(x)·(ω − b)` over `dt` with `A = [[I, −dt·D], [0, I]]` (eq. 8–9);
//! the accelerometer update uses the small-angle observation `Z = [a_x, a_z] = H·x`,
//! `H = [[g,0,0,0,0,0],[0,0,−g,0,0,0]]` (eq. 11–13). The paper leaves Q and R open; here
//! `Q = B·σ²_gyro·Bᵀ + diag(0, 0, 0, σ²_bias·dt)` and `R = σ²_acc·I₂`.
//!
//! ```
//! use fuser::paper::{Params, Coeffs, State, predict, update_acc};
//! let p = Params::default();
//! let c = Coeffs::new(&p);
//! let x = State::initial(&p);
//! let x = predict(&p, &c, &x, [0.0, 0.0, 0.0], 0.01);
//! let (x, _innovation) = update_acc(&p, &c, &x, [0.0, 9.80665, 0.0]);
//! assert!(x.angles()[0].abs() < 1e-12);
//! ```

use crate::harness::{Estimate, Estimator, Input};
use crate::params::{non_negative, positive, ParamError};
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};
use shared::frames::{
    body_to_paper, paper_euler_to_rpy, paper_to_body, quat_from_rpy, wrap_pi, STANDARD_GRAVITY_MPS2,
};
use shared::AttitudeStatus;

type M6 = SMatrix<f64, 6, 6>;
type V6 = SVector<f64, 6>;

/// Tuning of the paper filter. Noise levels are variances, as the paper gives them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Gyro white-noise variance per axis, (rad/s)². Default 0.0005 (the paper's simulations).
    /// Valid: > 0.
    pub gyro_noise_var: f64,
    /// Accelerometer white-noise variance per axis, (m/s²)². Default 0.01 (the paper's
    /// simulation 2; use 0.0005 for a vibration-free IMU). Valid: > 0.
    pub acc_noise_var: f64,
    /// Bias random-walk variance rate, (rad/s)²/s: how fast the bias may drift. Default 1e-8.
    /// Valid: ≥ 0.
    pub bias_walk_var: f64,
    /// Initial variance of each angle, rad². Default 0.0005 (the paper's P(0)).
    pub initial_angle_var: f64,
    /// Initial variance of each bias, (rad/s)². Default 0.0005 (the paper's P(0)).
    pub initial_bias_var: f64,
    /// Gravity magnitude used by H, m/s². Default standard gravity, 9.80665.
    pub gravity_mps2: f64,
    /// Longest prediction step, s: a longer `dt` (a gap in the data) is clamped to it and flagged.
    /// Default 0.1.
    pub max_dt_s: f64,
    /// Smallest |cos θ| used in D, so that D stays finite at pitch ±90° (gimbal lock). Default
    /// 1e-3.
    pub min_cos_pitch: f64,
    /// Accelerometer updates are skipped when |a| is outside `gravity · (1 ± this)`, e.g. in free
    /// fall. Default 0.5. Set ≥ 1 to always update, as the paper does.
    pub acc_gate_fraction: f64,
    /// An angle variance above this (rad²), or any non-finite value, counts as divergence: the
    /// state is reset and flagged. Default 10.
    pub divergence_var: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            gyro_noise_var: 0.0005,
            acc_noise_var: 0.01,
            bias_walk_var: 1e-8,
            initial_angle_var: 0.0005,
            initial_bias_var: 0.0005,
            gravity_mps2: STANDARD_GRAVITY_MPS2,
            max_dt_s: 0.1,
            min_cos_pitch: 1e-3,
            acc_gate_fraction: 0.5,
            divergence_var: 10.0,
        }
    }
}

impl Params {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("paper.gyro_noise_var", self.gyro_noise_var)?;
        positive("paper.acc_noise_var", self.acc_noise_var)?;
        positive("paper.initial_angle_var", self.initial_angle_var)?;
        positive("paper.initial_bias_var", self.initial_bias_var)?;
        positive("paper.gravity_mps2", self.gravity_mps2)?;
        positive("paper.max_dt_s", self.max_dt_s)?;
        positive("paper.min_cos_pitch", self.min_cos_pitch)?;
        positive("paper.divergence_var", self.divergence_var)?;
        non_negative("paper.bias_walk_var", self.bias_walk_var)?;
        non_negative("paper.acc_gate_fraction", self.acc_gate_fraction)
    }
}

/// Values derived once from [`Params`], never written by an update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coeffs {
    /// `R = σ²_acc·I₂`.
    pub r: Matrix2<f64>,
    /// Accelerometer gate bounds on |a|², (m/s²)².
    pub acc_norm2_bounds: (f64, f64),
}

impl Coeffs {
    /// Derives the coefficients.
    pub fn new(p: &Params) -> Self {
        let lo = (p.gravity_mps2 * (1.0 - p.acc_gate_fraction)).max(0.0);
        let hi = p.gravity_mps2 * (1.0 + p.acc_gate_fraction);
        Self {
            r: Matrix2::identity() * p.acc_noise_var,
            acc_norm2_bounds: (lo * lo, hi * hi),
        }
    }
}

/// Everything that changes per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// `[θ, φ, γ, b1, b2, b3]`: rad, then rad/s, paper axes.
    pub x: V6,
    /// State covariance, in the units of `x` squared.
    pub p: M6,
}

impl State {
    /// The paper's start: x(0) = 0, P(0) = diag(initial variances).
    pub fn initial(p: &Params) -> Self {
        let mut cov = M6::zeros();
        for i in 0..3 {
            cov[(i, i)] = p.initial_angle_var;
            cov[(i + 3, i + 3)] = p.initial_bias_var;
        }
        Self {
            x: V6::zeros(),
            p: cov,
        }
    }

    /// `[θ, φ, γ]`, rad.
    pub fn angles(&self) -> [f64; 3] {
        [self.x[0], self.x[1], self.x[2]]
    }

    /// `[b1, b2, b3]`, rad/s, paper axes.
    pub fn bias(&self) -> [f64; 3] {
        [self.x[3], self.x[4], self.x[5]]
    }

    /// Whether the state is finite with a sane covariance.
    pub fn is_healthy(&self, p: &Params) -> bool {
        self.x.iter().all(|v| v.is_finite())
            && self.p.iter().all(|v| v.is_finite())
            && (0..6).all(|i| self.p[(i, i)] >= 0.0)
            && (0..3).all(|i| self.p[(i, i)] <= p.divergence_var)
    }
}

/// The matrix D of eq. 7 (Euler rates from body rates), with |cos θ| kept ≥ `min_cos`.
pub fn d_matrix(theta: f64, gamma: f64, min_cos: f64) -> Matrix3<f64> {
    let (st, ct) = theta.sin_cos();
    let ct = if ct.abs() < min_cos {
        min_cos.copysign(ct)
    } else {
        ct
    };
    let tt = st / ct;
    let (sg, cg) = gamma.sin_cos();
    Matrix3::new(0.0, sg, cg, 0.0, cg / ct, -sg / ct, 1.0, -tt * cg, tt * sg)
}

/// The matrix M of eq. 4 (body rates from Euler rates `[θ̇, φ̇, γ̇]`).
pub fn m_matrix(theta: f64, gamma: f64) -> Matrix3<f64> {
    let (st, ct) = theta.sin_cos();
    let (sg, cg) = gamma.sin_cos();
    Matrix3::new(0.0, st, 1.0, sg, ct * cg, 0.0, cg, -ct * sg, 0.0)
}

/// Gyro prediction over `dt_s` seconds (from `t_device_ns`, never the host clock), eq. 8–9,
/// with D evaluated at the previous estimate. `gyro_radps` is in the paper's axes.
pub fn predict(p: &Params, _c: &Coeffs, s: &State, gyro_radps: [f64; 3], dt_s: f64) -> State {
    let d = d_matrix(s.x[0], s.x[2], p.min_cos_pitch);
    let w = nalgebra::Vector3::from(gyro_radps);
    let b = nalgebra::Vector3::new(s.x[3], s.x[4], s.x[5]);
    let rates = d * (w - b);
    let mut x = s.x;
    for i in 0..3 {
        x[i] += dt_s * rates[i];
    }
    // P⁻ = A·P·Aᵀ + Q with A = [[I, −dt·D], [0, I]], Q = B·σ²·Bᵀ + bias walk, B = [dt·D; 0];
    // written in blocks (A is sparse) to keep the step well under a microsecond.
    let dd = d * (-dt_s);
    let p00 = s.p.fixed_view::<3, 3>(0, 0).into_owned();
    let p01 = s.p.fixed_view::<3, 3>(0, 3).into_owned();
    let p11 = s.p.fixed_view::<3, 3>(3, 3).into_owned();
    let p01_new = p01 + dd * p11;
    let q_angles = (d * d.transpose()) * (dt_s * dt_s * p.gyro_noise_var);
    let p00_new =
        p00 + dd * p01.transpose() + p01 * dd.transpose() + dd * p11 * dd.transpose() + q_angles;
    let p11_new = p11 + Matrix3::identity() * (p.bias_walk_var * dt_s);
    let mut cov = M6::zeros();
    cov.fixed_view_mut::<3, 3>(0, 0).copy_from(&p00_new);
    cov.fixed_view_mut::<3, 3>(0, 3).copy_from(&p01_new);
    cov.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&p01_new.transpose());
    cov.fixed_view_mut::<3, 3>(3, 3).copy_from(&p11_new);
    State {
        x,
        p: symmetric(cov),
    }
}

/// The accelerometer update's innovation `Z − H·x` (m/s²) and its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// `[a_x − g·θ, a_z + g·γ]`, m/s².
    pub residual: [f64; 2],
    /// Innovation covariance `H·P·Hᵀ + R`, (m/s²)².
    pub covariance: Matrix2<f64>,
}

/// Accelerometer correction, eq. 10–13. `acc_mps2` is the specific force in the paper's axes.
/// Returns the state unchanged (and `None`) when the innovation covariance is singular.
pub fn update_acc(
    p: &Params,
    c: &Coeffs,
    s: &State,
    acc_mps2: [f64; 3],
) -> (State, Option<Innovation>) {
    let g = p.gravity_mps2;
    let z = Vector2::new(acc_mps2[0], acc_mps2[2]);
    let hx = Vector2::new(g * s.x[0], -g * s.x[2]);
    let y = z - hx;
    // H has two non-zero entries: P·Hᵀ is two scaled columns of P.
    let mut pht = SMatrix::<f64, 6, 2>::zeros();
    for i in 0..6 {
        pht[(i, 0)] = g * s.p[(i, 0)];
        pht[(i, 1)] = -g * s.p[(i, 2)];
    }
    let hpht = Matrix2::new(
        g * pht[(0, 0)],
        g * pht[(0, 1)],
        -g * pht[(2, 0)],
        -g * pht[(2, 1)],
    );
    let sm = hpht + c.r;
    let Some(s_inv) = sm.try_inverse() else {
        return (*s, None);
    };
    let k = pht * s_inv;
    let x = s.x + k * y;
    // Joseph form keeps P symmetric positive semi-definite: (I−KH)·P·(I−KH)ᵀ + K·R·Kᵀ.
    let mut i_kh = M6::identity();
    for i in 0..6 {
        i_kh[(i, 0)] -= k[(i, 0)] * g;
        i_kh[(i, 2)] += k[(i, 1)] * g;
    }
    let cov = i_kh * s.p * i_kh.transpose() + k * c.r * k.transpose();
    (
        State {
            x,
            p: symmetric(cov),
        },
        Some(Innovation {
            residual: [y[0], y[1]],
            covariance: sm,
        }),
    )
}

/// The paper's filter as an [`Estimator`]: the mapping to and from the paper's axes, and its
/// accelerometer gate on |a|.
#[derive(Debug, Clone)]
pub struct PaperEstimator {
    params: Params,
    coeffs: Coeffs,
    state: State,
}

impl PaperEstimator {
    /// The filter in its initial state.
    pub fn new(params: Params) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            coeffs: Coeffs::new(&params),
            state: State::initial(&params),
            params,
        })
    }

    /// The current state (paper axes).
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Replaces the state (hand-over between runs).
    pub fn set_state(&mut self, state: State) {
        self.state = state;
    }
}

impl Estimator for PaperEstimator {
    fn name(&self) -> &'static str {
        "paper"
    }

    fn max_dt_s(&self) -> f64 {
        self.params.max_dt_s
    }

    /// The paper starts from x(0) = 0 whatever the first sample says.
    fn initialise(&mut self, _input: &Input) {}

    fn predict(&mut self, gyro_radps: [f64; 3], dt_s: f64) {
        let gyro = body_to_paper(gyro_radps);
        self.state = predict(&self.params, &self.coeffs, &self.state, gyro, dt_s);
    }

    fn correct(&mut self, input: &Input, _dt_s: f64) -> AttitudeStatus {
        let Some(acc) = input.acc_mps2 else {
            return AttitudeStatus::NO_ACC_UPDATE;
        };
        let norm2 = acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2];
        let (lo, hi) = self.coeffs.acc_norm2_bounds;
        if !(norm2 >= lo && norm2 <= hi && norm2 > 0.0) {
            return AttitudeStatus::NO_ACC_UPDATE;
        }
        let (next, innovation) =
            update_acc(&self.params, &self.coeffs, &self.state, body_to_paper(acc));
        self.state = next;
        if innovation.is_none() {
            AttitudeStatus::NO_ACC_UPDATE
        } else {
            AttitudeStatus::empty()
        }
    }

    fn estimate(&self) -> Estimate {
        let [th, ph, ga] = self.state.angles();
        let rpy_raw = paper_euler_to_rpy([th, ph, ga]);
        let rpy = [wrap_pi(rpy_raw[0]), rpy_raw[1], wrap_pi(rpy_raw[2])];
        let var = |i: usize| self.state.p[(i, i)];
        // Near level, roll γ turns about world x, pitch θ about world y and yaw φ about world z;
        // the biases map to the body frame as the vectors do (variances lose the sign).
        let bias_var = paper_to_body([var(3), var(4), var(5)]).map(f64::abs);
        Estimate {
            q: quat_from_rpy(rpy),
            rpy_rad: rpy,
            gyro_bias_radps: paper_to_body(self.state.bias()),
            covariance_diag: [
                var(2),
                var(0),
                var(1),
                bias_var[0],
                bias_var[1],
                bias_var[2],
            ],
            vibration_mps2: 0.0,
        }
    }

    fn is_healthy(&self) -> bool {
        self.state.is_healthy(&self.params)
    }

    fn reset(&mut self) {
        self.state = State::initial(&self.params);
    }
}

fn symmetric(m: M6) -> M6 {
    (m + m.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d_is_the_inverse_of_m_away_from_gimbal_lock() {
        for &(th, ga) in &[(0.0, 0.0), (0.3, -0.2), (-1.2, 2.0), (1.5, 0.7)] {
            let prod = d_matrix(th, ga, 1e-9) * m_matrix(th, ga);
            assert!((prod - Matrix3::identity()).abs().max() < 1e-9, "{prod}");
        }
    }

    #[test]
    fn d_stays_finite_at_pitch_plus_minus_90_degrees() {
        for th in [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2] {
            assert!(d_matrix(th, 0.3, 1e-3).iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn block_prediction_equals_the_dense_a_p_at_plus_q() {
        let p = Params::default();
        let c = Coeffs::new(&p);
        let mut s = State::initial(&p);
        s.x = V6::new(0.2, -0.4, 0.1, 0.01, -0.02, 0.005);
        for i in 0..6 {
            for j in 0..6 {
                s.p[(i, j)] += 1e-5 * ((i * 7 + j * 3) % 5) as f64;
            }
        }
        s.p = symmetric(s.p);
        let dt = 0.01;
        let out = predict(&p, &c, &s, [0.1, 0.2, -0.3], dt);
        let d = d_matrix(s.x[0], s.x[2], p.min_cos_pitch);
        let mut a = M6::identity();
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(d * -dt));
        let mut b = SMatrix::<f64, 6, 3>::zeros();
        b.fixed_view_mut::<3, 3>(0, 0).copy_from(&(d * dt));
        let mut q = b * b.transpose() * p.gyro_noise_var;
        for i in 3..6 {
            q[(i, i)] += p.bias_walk_var * dt;
        }
        let dense = a * s.p * a.transpose() + q;
        assert!((out.p - dense).abs().max() < 1e-15);
        let u = nalgebra::Vector3::new(0.1, 0.2, -0.3);
        let mut bu = SMatrix::<f64, 6, 1>::zeros();
        bu.fixed_view_mut::<3, 1>(0, 0).copy_from(&(d * dt * u));
        let x_dense = a * s.x + bu;
        assert!((out.x - x_dense).abs().max() < 1e-15);
    }

    #[test]
    fn update_with_the_levelled_gravity_keeps_a_level_state_level() {
        let p = Params::default();
        let c = Coeffs::new(&p);
        let (s, inn) = update_acc(&p, &c, &State::initial(&p), [0.0, p.gravity_mps2, 0.0]);
        assert_eq!(inn.map(|i| i.residual), Some([0.0, 0.0]));
        assert!(s.x.iter().all(|v| *v == 0.0));
        assert!(s.p[(0, 0)] < p.initial_angle_var);
    }

    #[test]
    fn update_pulls_pitch_towards_the_accelerometer_tilt() {
        let p = Params::default();
        let c = Coeffs::new(&p);
        let th = 0.1f64;
        let acc = [p.gravity_mps2 * th.sin(), p.gravity_mps2 * th.cos(), 0.0];
        let mut s = State::initial(&p);
        for _ in 0..200 {
            s = predict(&p, &c, &s, [0.0; 3], 0.01);
            s = update_acc(&p, &c, &s, acc).0;
        }
        assert!((s.x[0] - th.sin()).abs() < 2e-3, "θ = {}", s.x[0]);
    }

    #[test]
    fn params_out_of_range_are_named() {
        let p = Params {
            acc_noise_var: -1.0,
            ..Params::default()
        };
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("acc_noise_var"));
    }
}
