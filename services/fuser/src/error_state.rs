//! The multiplicative (error-state) quaternion Kalman filter core that `mekf` and `keel` share.
//!
//! Nominal state: the orientation `q` (body → ENU) and the gyro bias `b` (rad/s, body frame).
//! Error state, named blocks of six: `δθ` ([`ATT`], rad, a rotation about the *world* axes,
//! `q_true = Exp(δθ) ⊗ q`) and `δb` ([`BIAS`], rad/s, body frame). The covariance `P` is over
//! `[δθ, δb]`, so its diagonal is directly `Attitude::covariance_diag`.
//!
//! With a world-frame attitude error the error dynamics are `δθ̇ = −R(q)·δb + R(q)·n_g`,
//! `δḃ = n_b`; `R·n_g` has the same isotropic covariance as `n_g`, so the prediction needs no
//! Jacobian of the rotation beyond `R` itself (Solà, "Quaternion kinematics for the error-state
//! Kalman filter", 2017, §7 with global angular errors). The gravity observation is the full,
//! non-linear one: the measured specific force is rotated into the world by `q`, and the
//! residual is the rotation vector that brings it onto the vertical, exact at any attitude,
//! upside down included. Jacobians are hand-written; `tests` check them against finite
//! differences.

use crate::harness::Estimate;
use nalgebra::{Matrix2, Matrix2x3, Matrix3, SMatrix, UnitQuaternion, Vector2, Vector3};
use shared::frames::{Quat, V3};

/// Size of the error state: the attitude-error block, then the gyro-bias error block.
pub const STATE_DIM: usize = 6;
/// Index of the attitude-error block (δθ, world x, y, z).
pub const ATT: usize = 0;
/// Index of the gyro-bias error block (δb, body x, y, z).
pub const BIAS: usize = 3;
/// Index of the heading error: δθ about world z, the one attitude error the accelerometer
/// cannot see (the magnetometer's).
pub const HEADING: usize = ATT + 2;

/// The covariance of the error state.
pub type M6 = SMatrix<f64, STATE_DIM, STATE_DIM>;

/// The nominal state and its error covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorState {
    /// Orientation, body → ENU.
    pub q: UnitQuaternion<f64>,
    /// Gyro bias, rad/s, body frame.
    pub bias: Vector3<f64>,
    /// Covariance of `[δθ, δb]` (rad², (rad/s)²).
    pub p: M6,
}

/// Initial attitude uncertainty, rad: the tilt after levelling from the accelerometer, and a
/// heading nothing has observed yet.
pub const INITIAL_TILT_SIGMA: f64 = 0.05;
/// See [`INITIAL_TILT_SIGMA`].
pub const INITIAL_HEADING_SIGMA: f64 = std::f64::consts::PI;
/// Attitude variance (rad²) beyond which the state counts as diverged.
pub const DIVERGED_ATTITUDE_VAR: f64 = 100.0;

/// The tilt residual of one accelerometer sample, before it is applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltInnovation {
    /// Rotation (rad) about world x and y that brings the measured vertical onto the true one.
    pub residual: Vector2<f64>,
    /// `H·P·Hᵀ`, rad²: the part of the innovation covariance the state explains.
    pub predicted_cov: Matrix2<f64>,
}

impl TiltInnovation {
    /// The inverse innovation covariance `(HPHᵀ + r·I)⁻¹` for a measurement variance `r`,
    /// `None` when singular.
    pub fn inverse_covariance(&self, r: f64) -> Option<Matrix2<f64>> {
        (self.predicted_cov + Matrix2::identity() * r).try_inverse()
    }

    /// Normalised innovation squared `yᵀ·S⁻¹·y` for an inverse covariance from
    /// [`TiltInnovation::inverse_covariance`].
    pub fn nis(&self, s_inv: &Matrix2<f64>) -> f64 {
        (self.residual.transpose() * s_inv * self.residual)[0]
    }
}

impl ErrorState {
    /// A state at `q` with diagonal covariance: attitude error σ per world axis (rad) and bias σ
    /// (rad/s).
    pub fn new(q: UnitQuaternion<f64>, attitude_sigma: V3, bias_sigma: f64) -> Self {
        let mut p = M6::zeros();
        for i in 0..3 {
            p[(ATT + i, ATT + i)] = attitude_sigma[i] * attitude_sigma[i];
            p[(BIAS + i, BIAS + i)] = bias_sigma * bias_sigma;
        }
        Self {
            q,
            bias: Vector3::zeros(),
            p,
        }
    }

    /// The state before any sample: level, heading unknown, bias σ `bias_sigma` rad/s.
    pub fn unknown(bias_sigma: f64) -> Self {
        Self::new(
            UnitQuaternion::identity(),
            [
                INITIAL_TILT_SIGMA,
                INITIAL_TILT_SIGMA,
                INITIAL_HEADING_SIGMA,
            ],
            bias_sigma,
        )
    }

    /// The state after the first sample: levelled from its accelerometer when it has one.
    pub fn from_first_sample(acc_mps2: Option<V3>, bias_sigma: f64) -> Self {
        let mut s = Self::unknown(bias_sigma);
        if let Some(q) = acc_mps2.and_then(level_from_acc) {
            s.q = q;
        }
        s
    }

    /// The estimate the harness publishes.
    pub fn estimate(&self) -> Estimate {
        Estimate::from_quat(self.quat(), self.bias.into(), self.covariance_diag())
    }

    /// Whether the state is healthy, diverged meaning an attitude variance above
    /// [`DIVERGED_ATTITUDE_VAR`].
    pub fn is_sane(&self) -> bool {
        self.is_healthy(DIVERGED_ATTITUDE_VAR)
    }

    /// Strapdown with the bias-corrected gyro over `dt` s, and the covariance with it.
    /// `gyro_var_rate` is the gyro noise PSD ((rad/s)²/Hz = rad²/s), `bias_var_rate` the bias
    /// random walk ((rad/s)²/s).
    #[inline]
    pub fn predict(&mut self, gyro_radps: V3, dt: f64, gyro_var_rate: f64, bias_var_rate: f64) {
        let omega = Vector3::from(gyro_radps) - self.bias;
        let r = self.q.to_rotation_matrix().into_inner();
        self.q *= exp_rotation(omega * dt);
        self.q.renormalize_fast();
        // P⁻ = F·P·Fᵀ + Q with F = [[I, −R·dt], [0, I]], in 3×3 blocks (F is sparse).
        let p00 = self.p.fixed_view::<3, 3>(ATT, ATT).into_owned();
        let p01 = self.p.fixed_view::<3, 3>(ATT, BIAS).into_owned();
        let p11 = self.p.fixed_view::<3, 3>(BIAS, BIAS).into_owned();
        let rp11 = r * p11;
        let p01_r = p01 * r.transpose();
        let p01_new = p01 - rp11 * dt;
        let mut p00_new = p00 - (p01_r + p01_r.transpose()) * dt + rp11 * r.transpose() * (dt * dt);
        let q_att = gyro_var_rate * dt;
        let q_bias = bias_var_rate * dt;
        let mut p11_new = p11;
        for i in 0..3 {
            p00_new[(i, i)] += q_att;
            p11_new[(i, i)] += q_bias;
        }
        self.set_blocks(&p00_new, &p01_new, &p11_new);
    }

    fn set_blocks(&mut self, p00: &Matrix3<f64>, p01: &Matrix3<f64>, p11: &Matrix3<f64>) {
        self.p.fixed_view_mut::<3, 3>(ATT, ATT).copy_from(p00);
        self.p.fixed_view_mut::<3, 3>(ATT, BIAS).copy_from(p01);
        self.p
            .fixed_view_mut::<3, 3>(BIAS, ATT)
            .copy_from(&p01.transpose());
        self.p.fixed_view_mut::<3, 3>(BIAS, BIAS).copy_from(p11);
    }

    /// The world-frame direction of a body vector.
    pub fn to_world(&self, v: V3) -> Vector3<f64> {
        self.q * Vector3::from(v)
    }

    /// The tilt residual of specific force `acc_mps2` (body frame); `None` for a zero vector.
    pub fn tilt_innovation(&self, acc_mps2: V3) -> Option<TiltInnovation> {
        // Normalised by the body vector's norm, not the rotated one's: the same to the last
        // bit as the recordings made with `keel-v1` and `mekf` were.
        let n = Vector3::from(acc_mps2).norm();
        if n.is_nan() || n <= 0.0 {
            return None;
        }
        let residual = tilt_residual_of_unit(&(self.to_world(acc_mps2) / n));
        let p = &self.p;
        Some(TiltInnovation {
            residual,
            predicted_cov: Matrix2::new(
                p[(ATT, ATT)],
                p[(ATT, ATT + 1)],
                p[(ATT + 1, ATT)],
                p[(ATT + 1, ATT + 1)],
            ),
        })
    }

    /// Applies a tilt innovation with measurement variance `r` (rad², per world axis).
    pub fn apply_tilt(&mut self, inn: &TiltInnovation, r: f64) -> bool {
        match inn.inverse_covariance(r) {
            Some(s_inv) => {
                self.apply_tilt_with(inn, &s_inv);
                true
            }
            None => false,
        }
    }

    /// Turns the estimate about world x and y by `residual` (rad), so that the vertical it was
    /// measured against becomes the estimate's, and gives the tilt the variance `tilt_var`
    /// (rad² per axis), uncorrelated with the rest of the state: the tilt is then the
    /// measurement's, whatever it was before.
    pub fn set_tilt(&mut self, residual: Vector2<f64>, tilt_var: f64) {
        self.q = exp_rotation(Vector3::new(residual.x, residual.y, 0.0)) * self.q;
        self.q.renormalize_fast();
        for i in ATT..ATT + 2 {
            for j in 0..STATE_DIM {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
            self.p[(i, i)] = tilt_var;
        }
    }

    /// An observation `y = H·b + v` of the gyro bias through the 2×3 matrix `h`, with noise
    /// variance `r` ((rad/s)² per row). It moves the bias only, never the attitude (whose
    /// tilt comes from the accelerometer directly), and never along the one direction `h`
    /// does not see (the normal of its two rows: the vertical in the body frame). There the
    /// optimal gain is not zero when the prior is not isotropic (a vertical bias still
    /// uncertain beside learnt horizontal ones), and through it every sample's tilt error,
    /// which a hand's or a vehicle's own acceleration makes correlated in time, walked the
    /// vertical bias off by ~1 °/s in a minute of hand-held translation. With that gain the
    /// bias block takes the form that holds for any gain, `P − K·(PHᵀ)ᵀ − (PHᵀ)·Kᵀ + K·S·Kᵀ`
    /// (the Joseph form expanded, on the upper triangle), and the attitude–bias block
    /// `P·(I − K·H)ᵀ`. Nothing is applied when the innovation covariance is singular.
    pub fn apply_bias_rows(&mut self, y: Vector2<f64>, h: &Matrix2x3<f64>, r: f64) {
        let pbb = self.p.fixed_view::<3, 3>(BIAS, BIAS).into_owned();
        let pab = self.p.fixed_view::<3, 3>(ATT, BIAS).into_owned();
        let pht = pbb * h.transpose();
        let s = h * pht + Matrix2::identity() * r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let innovation = y - h * self.bias;
        let mut k = pht * s_inv;
        let unseen = h.row(0).transpose().cross(&h.row(1).transpose());
        if let Some(n) = unseen.try_normalize(f64::MIN_POSITIVE) {
            k -= n * (n.transpose() * k);
        }
        self.bias += k * innovation;
        let ks = k * s;
        for i in 0..3 {
            for j in i..3 {
                let mut v = pbb[(i, j)];
                for c in 0..2 {
                    v -= k[(i, c)] * pht[(j, c)] + pht[(i, c)] * k[(j, c)] - ks[(i, c)] * k[(j, c)];
                }
                self.p[(BIAS + i, BIAS + j)] = v;
                self.p[(BIAS + j, BIAS + i)] = v;
            }
        }
        let pab_new = pab - (pab * h.transpose()) * k.transpose();
        self.p.fixed_view_mut::<3, 3>(ATT, BIAS).copy_from(&pab_new);
        self.p
            .fixed_view_mut::<3, 3>(BIAS, ATT)
            .copy_from(&pab_new.transpose());
    }

    /// [`ErrorState::apply_tilt`] with the inverse innovation covariance already at hand.
    pub fn apply_tilt_with(&mut self, inn: &TiltInnovation, s_inv: &Matrix2<f64>) {
        // H selects δθ_x, δθ_y: P·Hᵀ is the first two columns of P.
        let pht = self.p.fixed_view::<STATE_DIM, 2>(0, ATT).into_owned();
        let k = pht * s_inv;
        let dx = k * inn.residual;
        self.subtract_symmetric(&k, &pht);
        self.inject(&dx.into());
    }

    /// A direct observation of the heading error `residual_rad` (rotation about world z) with
    /// variance `r` (rad²). It corrects the heading and the biases, never the tilt: a magnetic
    /// disturbance that slips past the checks can turn the heading, but cannot tilt the estimate
    /// through the covariance's cross terms. With that gain the optimal form of the
    /// covariance update no longer holds, so it is the Joseph form.
    pub fn apply_heading(&mut self, residual_rad: f64, r: f64) {
        let s = self.p[(HEADING, HEADING)] + r;
        if s.is_nan() || s <= 0.0 {
            return;
        }
        let mut k = self.p.fixed_view::<STATE_DIM, 1>(0, HEADING).into_owned() / s;
        k[ATT] = 0.0;
        k[ATT + 1] = 0.0;
        let dx = k * residual_rad;
        // (I − K·H)·P·(I − K·H)ᵀ + K·r·Kᵀ with H = e_zᵀ.
        let a = self.p - k * self.p.fixed_view::<1, STATE_DIM>(HEADING, 0);
        let a_col = a.fixed_view::<STATE_DIM, 1>(0, HEADING).into_owned();
        self.p = a - a_col * k.transpose() + k * k.transpose() * r;
        self.symmetrise();
        self.inject(&dx.into());
    }

    /// A direct observation of the gyro bias (the gyro at rest) with variance `r` ((rad/s)² per
    /// axis).
    pub fn apply_bias_observation(&mut self, gyro_radps: V3, r: f64) {
        let s = self.p.fixed_view::<3, 3>(BIAS, BIAS).into_owned() + Matrix3::identity() * r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let pht = self.p.fixed_view::<STATE_DIM, 3>(0, BIAS).into_owned();
        let k = pht * s_inv;
        let dx = k * (Vector3::from(gyro_radps) - self.bias);
        self.subtract_symmetric(&k, &pht);
        self.inject(&dx.into());
    }

    /// `P −= K·(P·Hᵀ)ᵀ`, which is symmetric for the optimal gain: computed on the upper triangle
    /// and mirrored, so P stays exactly symmetric at half the cost.
    fn subtract_symmetric<const N: usize>(
        &mut self,
        k: &SMatrix<f64, STATE_DIM, N>,
        pht: &SMatrix<f64, STATE_DIM, N>,
    ) {
        for i in 0..STATE_DIM {
            for j in i..STATE_DIM {
                let mut v = 0.0;
                for n in 0..N {
                    v += k[(i, n)] * pht[(j, n)];
                }
                let updated = self.p[(i, j)] - v;
                self.p[(i, j)] = updated;
                self.p[(j, i)] = updated;
            }
        }
    }

    fn symmetrise(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// Moves the nominal state by an error estimate and resets the error to zero.
    fn inject(&mut self, dx: &[f64; STATE_DIM]) {
        let dtheta = Vector3::new(dx[ATT], dx[ATT + 1], dx[ATT + 2]);
        self.q = exp_rotation(dtheta) * self.q;
        self.q.renormalize_fast();
        self.bias += Vector3::new(dx[BIAS], dx[BIAS + 1], dx[BIAS + 2]);
    }

    /// Whether the state and the covariance's diagonal are finite, every variance non-negative
    /// and the attitude variance below `max_attitude_var` rad².
    pub fn is_healthy(&self, max_attitude_var: f64) -> bool {
        // Of the covariance, the diagonal: a non-finite entry off it reaches the state or the
        // diagonal at the next step (every correction's gain is a column of P, the tilt's
        // observation reads the attitude block, the prediction mixes the bias blocks into
        // the attitude's), and all 36 were a twentieth of a step. A sum is finite only when
        // every term is (∞ − ∞ is NaN).
        let d: [f64; STATE_DIM] = std::array::from_fn(|i| self.p[(i, i)]);
        (self.q.coords.sum() + self.bias.sum() + d.iter().sum::<f64>()).is_finite()
            && d.iter().all(|&v| v >= 0.0)
            && d[ATT..ATT + 3].iter().all(|&v| v <= max_attitude_var)
    }

    /// `q` as (w, x, y, z).
    pub fn quat(&self) -> Quat {
        let c = self.q.coords; // nalgebra stores (x, y, z, w)
        [c[3], c[0], c[1], c[2]]
    }

    /// The covariance diagonal: attitude error (world x, y, z), then bias (body x, y, z).
    pub fn covariance_diag(&self) -> [f64; STATE_DIM] {
        std::array::from_fn(|i| self.p[(i, i)])
    }

    /// Turns the heading by `angle` rad about world z, keeping the tilt.
    pub fn rotate_heading(&mut self, angle: f64) {
        self.q = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, angle)) * self.q;
    }
}

/// `Exp(v)`: the rotation by |v| about v. Below 0.01 rad (every gyro step and almost every
/// correction) a Taylor series exact to double precision replaces `sin` and `cos`, a seventh
/// of a step's cost.
pub fn exp_rotation(v: Vector3<f64>) -> UnitQuaternion<f64> {
    let theta2 = v.norm_squared();
    if theta2 < 1e-4 {
        // cos(θ/2) and sin(θ/2)/θ to the θ⁶ term: the first term left out is below 1e-19.
        let h2 = theta2 * 0.25;
        let w = 1.0 - h2 * (0.5 - h2 * (1.0 / 24.0 - h2 / 720.0));
        let s = 0.5 * (1.0 - h2 * (1.0 / 6.0 - h2 * (1.0 / 120.0 - h2 / 5040.0)));
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, v.x * s, v.y * s, v.z * s))
    } else {
        UnitQuaternion::from_scaled_axis(v)
    }
}

/// `atan2(s, c) / s` for `s ≥ 0`: the rotation angle per unit of the sine, by a series when
/// the angle is small (`s < 0.05·c`, every sample of a filter that tracks), else by `atan2`.
fn angle_over_sine(s: f64, c: f64) -> f64 {
    if c > 0.0 && s < 0.05 * c {
        // atan(t)/s with t = s/c: (1 − t²/3 + t⁴/5 − t⁶/7 + t⁸/9)/c, error below t¹⁰/11 < 1e-14.
        let t2 = (s / c) * (s / c);
        (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0 - t2 * (1.0 / 7.0 - t2 / 9.0)))) / c
    } else if s > 1e-12 {
        s.atan2(c) / s
    } else {
        1.0
    }
}

/// The rotation (rad, about world x and y) that turns the world-frame vector `v` onto the
/// vertical; `None` for a zero or non-finite vector.
pub fn tilt_residual(v: &Vector3<f64>) -> Option<Vector2<f64>> {
    let n = v.norm();
    if !(n.is_finite() && n > 0.0) {
        return None;
    }
    Some(tilt_residual_of_unit(&(v / n)))
}

/// [`tilt_residual`] of a unit vector `u`.
fn tilt_residual_of_unit(u: &Vector3<f64>) -> Vector2<f64> {
    // The rotation that turns u onto e_z has axis u × e_z = (u_y, −u_x, 0) and angle
    // acos(u_z); as δθ it is (u_y, −u_x)·angle/sin(angle), exact at any angle.
    let s = (u.x * u.x + u.y * u.y).sqrt();
    let scale = angle_over_sine(s, u.z);
    Vector2::new(u.y * scale, -u.x * scale)
}

/// The orientation whose vertical is the measured specific force `acc_mps2` (body frame) and
/// whose heading is as close to zero as that allows (shortest rotation from the body z axis).
/// `None` for a zero vector.
pub fn level_from_acc(acc_mps2: V3) -> Option<UnitQuaternion<f64>> {
    let a = Vector3::from(acc_mps2);
    let n = a.norm();
    if n.is_nan() || n <= 0.0 {
        return None;
    }
    // The rotation body → world takes the measured "up" onto e_z.
    Some(
        UnitQuaternion::rotation_between(&(a / n), &Vector3::z()).unwrap_or_else(|| {
            // Exactly upside down: any half turn about a horizontal axis.
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        }),
    )
}

/// A field whose horizontal part is at most this fraction of its norm (within 0.06° of the
/// vertical) says nothing of the heading: its direction in the horizontal plane is noise.
const MIN_HORIZONTAL_FIELD_FRACTION: f64 = 1e-3;

/// The heading error of a magnetic field `mag` (body frame) seen through `q`: the rotation
/// about world z (rad) that would turn the estimate so the field's horizontal part points north
/// (+y in ENU). `None` when the field is (nearly) vertical.
pub fn heading_residual(q: &UnitQuaternion<f64>, mag: V3) -> Option<f64> {
    let m = q * Vector3::from(mag);
    let horizontal = (m.x * m.x + m.y * m.y).sqrt();
    if horizontal.is_nan() || horizontal <= MIN_HORIZONTAL_FIELD_FRACTION * m.norm() {
        return None;
    }
    // A heading error ε (estimate = Exp(−ε·e_z)·truth) shows north at (sin ε, cos ε).
    Some(m.x.atan2(m.y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn quat(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
    }

    fn gravity_in_body(q: &UnitQuaternion<f64>) -> V3 {
        (q.inverse() * Vector3::new(0.0, 0.0, 9.80665)).into()
    }

    #[test]
    fn the_tilt_residual_is_the_rotation_back_to_the_truth_at_any_angle() {
        let truth = quat(0.3, -0.2, 1.0);
        for &(ax, ay, angle) in &[
            (1.0, 0.0, 0.01),
            (0.0, 1.0, 0.5),
            (0.6, 0.8, 1.5),
            (0.6, -0.8, 3.0),
        ] {
            let err = Vector3::new(ax, ay, 0.0) * angle;
            // The estimate is the truth turned by −err: the residual must give +err back.
            let estimate = UnitQuaternion::from_scaled_axis(-err) * truth;
            let s = ErrorState::new(estimate, [0.1; 3], 0.01);
            let inn = s.tilt_innovation(gravity_in_body(&truth)).unwrap();
            assert!((inn.residual.x - err.x).abs() < 1e-9, "{inn:?} vs {err}");
            assert!((inn.residual.y - err.y).abs() < 1e-9, "{inn:?} vs {err}");
        }
    }

    #[test]
    fn the_heading_residual_is_the_yaw_error() {
        let truth = quat(0.4, 0.3, -2.0);
        let north_world = Vector3::new(0.0, 0.2, -0.4);
        let mag: V3 = (truth.inverse() * north_world).into();
        for eps in [-3.0, -0.5, 0.0, 0.2, 2.5] {
            let estimate = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, -eps)) * truth;
            let r = heading_residual(&estimate, mag).unwrap();
            assert!((r - eps).abs() < 1e-9, "ε {eps}: {r}");
        }
    }

    /// The bias observation moves nothing along the direction its rows do not see, and its
    /// covariance is the Joseph form's for the gain it applied.
    #[test]
    fn the_bias_observation_leaves_its_unseen_direction_and_keeps_the_joseph_form() {
        let mut state = ErrorState::unknown(0.1);
        let x = M6::from_fn(|i, j| ((i * 5 + j * 3) % 7) as f64 * 0.01 - 0.03);
        state.p = x * x.transpose() + M6::identity() * 1e-3;
        state.p[(BIAS + 2, BIAS + 2)] = 0.01; // the vertical bias less known than the others
        let before = state;
        let h = Matrix2x3::new(0.98, 0.05, 0.17, -0.04, 0.99, 0.1);
        let (y, r) = (Vector2::new(0.003, -0.002), 1e-4);
        state.apply_bias_rows(y, &h, r);
        let n = h
            .row(0)
            .transpose()
            .cross(&h.row(1).transpose())
            .normalize();
        assert!((state.bias - before.bias).dot(&n).abs() < 1e-15);
        assert!((state.bias - before.bias).norm() > 1e-4);
        // The gain actually applied, from the move: K·ν = Δb for ν = y − H·b, and K ⟂ n.
        let pbb = before.p.fixed_view::<3, 3>(BIAS, BIAS).into_owned();
        let s = h * pbb * h.transpose() + Matrix2::identity() * r;
        let mut k = pbb * h.transpose() * s.try_inverse().unwrap();
        k -= n * (n.transpose() * k);
        assert!((k * (y - h * before.bias) - (state.bias - before.bias)).norm() < 1e-15);
        let a = Matrix3::identity() - k * h;
        let joseph = a * pbb * a.transpose() + k * k.transpose() * r;
        let after = state.p.fixed_view::<3, 3>(BIAS, BIAS).into_owned();
        assert!((after - joseph).abs().max() < 1e-15, "{after} {joseph}");
        assert_eq!(state.p, state.p.transpose());
        let pab = before.p.fixed_view::<3, 3>(ATT, BIAS) * a.transpose();
        assert!((state.p.fixed_view::<3, 3>(ATT, BIAS) - pab).abs().max() < 1e-15);
    }

    #[test]
    fn block_prediction_equals_the_dense_f_p_ft_plus_q() {
        let mut s = ErrorState::new(quat(0.5, -0.7, 2.0), [0.1, 0.2, 0.3], 0.02);
        for i in 0..6 {
            for j in 0..6 {
                s.p[(i, j)] += 1e-4 * ((i * 7 + j * 3) % 5) as f64;
            }
        }
        s.symmetrise();
        let before = s;
        let dt = 0.01;
        s.predict([0.1, 0.2, -0.3], dt, 1e-4, 1e-8);
        let r = before.q.to_rotation_matrix().into_inner();
        let mut f = M6::identity();
        f.fixed_view_mut::<3, 3>(ATT, BIAS).copy_from(&(-r * dt));
        let mut q = M6::zeros();
        for i in 0..3 {
            q[(i, i)] = 1e-4 * dt;
            q[(i + 3, i + 3)] = 1e-8 * dt;
        }
        let dense = f * before.p * f.transpose() + q;
        assert!((s.p - dense).abs().max() < 1e-15);
    }

    #[test]
    fn the_bias_coupling_matches_a_finite_difference_of_the_strapdown() {
        // δθ after one step from a bias error δb must be −R·δb·dt (first order), as F says.
        let q0 = quat(0.2, 0.9, -1.0);
        let dt = 0.01;
        let gyro = [0.5, -0.2, 0.3];
        let db = Vector3::new(1e-4, -2e-4, 3e-4);
        let mut nominal = ErrorState::new(q0, [0.0; 3], 0.0);
        let mut perturbed = nominal;
        perturbed.bias = db; // true bias = nominal + δb ⇒ the truth integrates gyro − δb
        nominal.predict(gyro, dt, 0.0, 0.0);
        perturbed.predict(gyro, dt, 0.0, 0.0);
        let dtheta = (perturbed.q * nominal.q.inverse()).scaled_axis();
        let expected = -(q0.to_rotation_matrix().into_inner() * db) * dt;
        // First order: the rest is the body's own turn within the step, |ω|·dt/2 of it.
        assert!(
            (dtheta - expected).norm() < 0.01 * expected.norm(),
            "{dtheta} vs {expected}"
        );
    }

    #[test]
    fn the_small_angle_series_agree_with_the_library_functions() {
        for &theta in &[0.0, 1e-9, 1e-5, 3e-3, 0.0099, 0.0101, 0.5, 3.0] {
            let v = Vector3::new(0.3, -0.5, 0.8).normalize() * theta;
            let q = exp_rotation(v);
            let reference = UnitQuaternion::from_scaled_axis(v);
            assert!(q.angle_to(&reference) < 1e-15, "θ {theta}");
            assert!((q.norm() - 1.0).abs() < 1e-15);
        }
        for &(s, c) in &[
            (0.0, 1.0),
            (1e-8, 1.0),
            (0.01, 0.9999),
            (0.049, 1.0),
            (0.051, 1.0),
            (0.7, 0.7),
            (1.0, 0.0),
            (0.3, -0.95),
            (1e-13, -1.0),
        ] {
            let expected = if s > 0.0 {
                f64::atan2(s, c) / s
            } else {
                1.0 / c
            };
            let got = angle_over_sine(s, c);
            if s > 1e-12 || c > 0.0 {
                assert!(
                    (got - expected).abs() <= 1e-13 * expected.abs(),
                    "{s} {c}: {got} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn levelling_from_the_accelerometer_gives_the_true_inclination() {
        for truth in [
            quat(0.0, 0.0, 0.0),
            quat(0.3, -0.4, 0.0),
            quat(PI, 0.0, 0.0),
            quat(0.0, FRAC_PI_2, 0.0),
            quat(2.0, -1.2, 0.7),
        ] {
            let q = level_from_acc(gravity_in_body(&truth)).unwrap();
            let up_est = q.inverse() * Vector3::z();
            let up_true = truth.inverse() * Vector3::z();
            assert!((up_est - up_true).norm() < 1e-9, "{truth:?}");
        }
        assert!(level_from_acc([0.0; 3]).is_none());
    }

    #[test]
    fn repeated_tilt_updates_converge_from_upside_down() {
        let truth = quat(0.0, 0.0, 0.0);
        let mut s = ErrorState::new(quat(PI - 0.01, 0.0, 0.0), [1.0; 3], 0.0);
        for _ in 0..200 {
            let inn = s.tilt_innovation(gravity_in_body(&truth)).unwrap();
            s.apply_tilt(&inn, 0.01);
            s.predict([0.0; 3], 0.01, 1e-2, 0.0);
        }
        let up = s.q.inverse() * Vector3::z();
        assert!((up - Vector3::z()).norm() < 1e-3, "{up}");
    }
}
