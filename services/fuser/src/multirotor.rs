//! `multirotor`: attitude for a multirotor in flight, with rotor drag in the accelerometer model.
//!
//! Every other filter here reads the accelerometer as gravity plus a disturbance to be averaged
//! away. On a multirotor that is the wrong model: the rotors' thrust is along the body z axis,
//! so in a banked turn or a dash held for seconds the accelerometer's x and y see almost
//! nothing of the tilt, and an average of it settles on "level" while the vehicle is banked at
//! 45°. What the body x and y axes do see is rotor drag, a force opposite to the body
//! velocity and in proportion to it: `f_xy = −μ·v_xy` (Martin & Salaün 2010; Leishman, Macdonald,
//! Beard & McLain 2014, "Quadrotors and accelerometers: state estimation with an improved
//! dynamic model"). With the body velocity as a state, propagated with gravity (through the
//! tilt), the drag and the gyro, the accelerometer's x and y become a measurement of the
//! velocity, and the tilt becomes observable in sustained motion: a tilt error makes gravity
//! push the predicted velocity away from the one the drag reports.
//!
//! State: attitude (body → ENU) with its error about the world axes, gyro bias, body velocity
//! and the drag coefficient μ, which is learnt in flight (it differs between airframes by a
//! factor of several, and a wrong μ scales the velocity and with it the centripetal term of a
//! turn). The thrust is not modelled: the accelerometer's z axis is used as the input it is.
//! In steady state (velocity constant) the model reads the accelerometer exactly as the gravity
//! model does, so on the ground and in a hover it levels as any filter does.
//!
//! When not to use it: a hand-held sensor, a ground vehicle, a fixed-wing aircraft, or a sensor
//! not rigidly on the airframe: their horizontal forces are not rotor drag, and the model then
//! trusts a velocity that does not exist. It has no magnetometer correction (the heading comes
//! from the gyro alone); use `keel` where heading matters more than tilt in sustained flight.
//!
//! ```
//! use fuser::multirotor::{Multirotor, Params};
//! let filter = Multirotor::new(Params::default()).unwrap();
//! # let _ = filter;
//! ```

use crate::error_state::{exp_rotation, level_from_acc};
use crate::harness::{Estimate, Estimator, Input};
use crate::params::{non_negative, positive, ParamError};
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use shared::frames::STANDARD_GRAVITY_MPS2;
use shared::AttitudeStatus;

/// Number of error states: attitude (3), gyro bias (3), body velocity (3), drag coefficient (1).
const N: usize = 10;
type MatN = SMatrix<f64, N, N>;
type VecN = SVector<f64, N>;

/// Index of the attitude-error block (δθ, world x, y, z).
const ATT: usize = 0;
/// Index of the gyro-bias error block (body x, y, z).
const BIAS: usize = 3;
/// Index of the body-velocity error block (body x, y, z).
const VEL: usize = 6;
/// Index of the drag coefficient's error.
const DRAG: usize = 9;

/// The drag coefficients that can be configured, 1/s: beyond them no multirotor flies.
const DRAG_RANGE_PER_S: (f64, f64) = (0.1, 3.0);
/// How far the learnt drag coefficient may move from the configured one (a factor either way).
/// μ, the velocity and the tilt trade off against each other, and an accelerometer offset
/// (a thrust axis a degree off, a lever arm) is explained as well by a smaller μ with a larger
/// velocity: unbounded, μ then slid to its floor within seconds of take-off on EuRoC V1_02 and
/// the velocity, barely observed there, ran away to 100 m/s.
const DRAG_LEARNING_FACTOR: f64 = 2.0;
/// Body speed (m/s, horizontal) below which the drag coefficient is not learnt.
const DRAG_LEARNING_MIN_SPEED_MPS: f64 = 1.0;
/// Time constant of the accelerometer mean the noise is measured against, s: shorter than any
/// change of the drag, longer than the airframe's vibration.
const NOISE_MEAN_S: f64 = 0.1;
/// Innovations beyond this many standard deviations are clipped to it: an impact or a knock
/// moves the state by at most that much, as a Huber loss would have it.
const CLIP_SIGMAS: f64 = 5.0;
/// Time over which vertical speed averages out, s. The "no sustained climb" pseudo-observation
/// keeps the vertical velocity (which nothing measures) from drifting on the accelerometer's
/// noise; spread over this time it is as strong as one observation per this many seconds.
const CLIMB_CORRELATION_S: f64 = 5.0;
/// Initial attitude uncertainty, rad: the tilt from one accelerometer sample, which on a
/// vibrating airframe can be far off, and a heading nothing observes.
const INITIAL_TILT_SIGMA: f64 = 0.3;
/// See [`INITIAL_TILT_SIGMA`].
const INITIAL_HEADING_SIGMA: f64 = std::f64::consts::PI;
/// The accelerometer noise assumed before any was measured, m/s² RMS: an airframe's vibration
/// rather than the sensor's datasheet noise, so that the first samples of a vibrating vehicle
/// are not taken for exact drag.
const INITIAL_NOISE_MPS2: f64 = 1.0;
/// Body speed beyond which the state counts as diverged, m/s: faster than multirotors fly, and
/// where a model that does not fit the vehicle (no drag, a hand-held sensor) ends up; the
/// harness then starts over from the accelerometer.
const MAX_SPEED_MPS: f64 = 40.0;
/// Attitude variance (rad²) beyond which the state counts as diverged.
const DIVERGED_ATTITUDE_VAR: f64 = 100.0;

/// Tuning of `multirotor` (`[fuser.multirotor]`). Noise parameters are densities, so the same
/// values hold at any sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Gyro white noise (angle random walk), rad/s/√Hz. Default 1e-3. Valid: > 0.
    pub gyro_noise_density: f64,
    /// Gyro scale-factor error (fraction): a rate error in proportion to the rate. Default 0.02.
    /// Valid: ≥ 0.
    pub gyro_scale_error: f64,
    /// Gyro bias instability, rad/s: how far the bias wanders over `bias_time_constant_s`.
    /// Default 1e-3. Valid: ≥ 0.
    pub gyro_bias_instability: f64,
    /// Time over which the bias wanders by `gyro_bias_instability`, s. Default 100. Valid: > 0.
    pub bias_time_constant_s: f64,
    /// Initial standard deviation of each gyro bias, rad/s. Default 0.1. Valid: > 0.
    pub initial_bias_sigma: f64,
    /// Accelerometer white noise, m/s²/√Hz. Default 2e-3. Valid: > 0.
    pub acc_noise_density: f64,
    /// Horizontal force the drag model does not explain (wind gusts, the drag's own
    /// non-linearity, the airframe's asymmetry), as a density on the body velocity,
    /// m/s²/√Hz. Default 0.3. Valid: > 0.
    pub model_error_density: f64,
    /// Rotor drag coefficient μ at the start, 1/s: the horizontal specific force per unit of body
    /// velocity, `f_xy = −μ·v_xy`. Typical multirotors are 0.2–1. Default 0.5. Valid: 0.1–3.
    pub drag_coefficient_per_s: f64,
    /// Initial standard deviation of μ, 1/s; 0 keeps μ fixed at `drag_coefficient_per_s`.
    /// Default 0.3. Valid: ≥ 0.
    pub drag_coefficient_sigma_per_s: f64,
    /// How fast μ may change, 1/s/√s (a random walk: payload, battery, air density). Default
    /// 1e-3. Valid: ≥ 0.
    pub drag_coefficient_drift: f64,
    /// Initial standard deviation of the body velocity, m/s. Default 1. Valid: > 0.
    pub initial_velocity_sigma_mps: f64,
    /// Standard deviation of the vertical speed averaged over a few seconds, m/s: how fast the
    /// vehicle climbs or descends for long. Default 1. Valid: > 0.
    pub climb_rate_sigma_mps: f64,
    /// Time constant of the measured accelerometer noise (vibration included) the
    /// observation's weight follows, s. Default 1. Valid: > 0.
    pub noise_time_constant_s: f64,
    /// The thrust axis in the sensor's frame (any length): `[0, 0, 1]` for a sensor mounted
    /// with its z axis along the rotors' axis. Default `[0, 0, 0]`: found as the mean specific
    /// force over the first `mount_average_s`, which holds when the vehicle starts on its
    /// landing gear on level ground. Valid: finite.
    pub thrust_axis: [f64; 3],
    /// How long the thrust axis is averaged at the start when `thrust_axis` is not given, s;
    /// until then the estimate is the level of that average. Default 0.5. Valid: > 0.
    pub mount_average_s: f64,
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
            initial_bias_sigma: 0.1,
            acc_noise_density: 2e-3,
            model_error_density: 0.3,
            drag_coefficient_per_s: 0.5,
            drag_coefficient_sigma_per_s: 0.3,
            drag_coefficient_drift: 1e-3,
            initial_velocity_sigma_mps: 1.0,
            climb_rate_sigma_mps: 1.0,
            noise_time_constant_s: 1.0,
            thrust_axis: [0.0; 3],
            mount_average_s: 0.5,
            max_dt_s: 0.1,
        }
    }
}

impl Params {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("multirotor.gyro_noise_density", self.gyro_noise_density)?;
        non_negative("multirotor.gyro_scale_error", self.gyro_scale_error)?;
        non_negative(
            "multirotor.gyro_bias_instability",
            self.gyro_bias_instability,
        )?;
        positive("multirotor.bias_time_constant_s", self.bias_time_constant_s)?;
        positive("multirotor.initial_bias_sigma", self.initial_bias_sigma)?;
        positive("multirotor.acc_noise_density", self.acc_noise_density)?;
        positive("multirotor.model_error_density", self.model_error_density)?;
        positive(
            "multirotor.drag_coefficient_per_s",
            self.drag_coefficient_per_s,
        )?;
        let (lo, hi) = DRAG_RANGE_PER_S;
        if !(lo..=hi).contains(&self.drag_coefficient_per_s) {
            return Err(ParamError {
                key: "multirotor.drag_coefficient_per_s",
                value: self.drag_coefficient_per_s,
                requirement: "must be between 0.1 and 3 (1/s)",
            });
        }
        non_negative(
            "multirotor.drag_coefficient_sigma_per_s",
            self.drag_coefficient_sigma_per_s,
        )?;
        non_negative(
            "multirotor.drag_coefficient_drift",
            self.drag_coefficient_drift,
        )?;
        positive(
            "multirotor.initial_velocity_sigma_mps",
            self.initial_velocity_sigma_mps,
        )?;
        positive("multirotor.climb_rate_sigma_mps", self.climb_rate_sigma_mps)?;
        positive(
            "multirotor.noise_time_constant_s",
            self.noise_time_constant_s,
        )?;
        for v in self.thrust_axis {
            if !v.is_finite() {
                return Err(ParamError {
                    key: "multirotor.thrust_axis",
                    value: v,
                    requirement: "must be finite",
                });
            }
        }
        positive("multirotor.mount_average_s", self.mount_average_s)?;
        positive("multirotor.max_dt_s", self.max_dt_s)
    }
}

/// What the parameters give once, before any sample.
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    /// Gyro noise PSD, rad²/s.
    gyro_var_rate: f64,
    /// Bias random walk, (rad/s)²/s.
    bias_var_rate: f64,
    /// Accelerometer noise PSD, (m/s²)²/Hz.
    acc_psd: f64,
    /// Unexplained horizontal force PSD on the velocity, (m/s²)²/Hz.
    model_psd: f64,
    /// Drag coefficient random walk, (1/s)²/s.
    drag_var_rate: f64,
    /// Vertical-speed pseudo-observation: its variance times the step, (m/s)²·s.
    climb_var_s: f64,
}

impl Coefficients {
    fn new(p: &Params) -> Self {
        Self {
            gyro_var_rate: p.gyro_noise_density.powi(2),
            bias_var_rate: p.gyro_bias_instability.powi(2) / p.bias_time_constant_s,
            acc_psd: p.acc_noise_density.powi(2),
            model_psd: p.model_error_density.powi(2),
            drag_var_rate: p.drag_coefficient_drift.powi(2),
            climb_var_s: p.climb_rate_sigma_mps.powi(2) * CLIMB_CORRELATION_S,
        }
    }
}

/// The nominal state and its error covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    /// Orientation, body → ENU.
    q: UnitQuaternion<f64>,
    /// Gyro bias, rad/s, body frame.
    bias: Vector3<f64>,
    /// Velocity, m/s, body frame.
    velocity: Vector3<f64>,
    /// Drag coefficient μ, 1/s.
    drag: f64,
    /// The range μ is learnt within, 1/s.
    drag_range: (f64, f64),
    /// Covariance of `[δθ, δb, δv, δμ]`.
    p: MatN,
    /// The accelerometer's x and y over the last [`NOISE_MEAN_S`], m/s².
    acc_mean: [f64; 2],
    /// Their smoothed squared departure from that mean, (m/s²)²: the sensor's noise with the
    /// airframe's vibration, the weight of the drag observation.
    noise_power: [f64; 2],
}

impl State {
    fn new(q: UnitQuaternion<f64>, params: &Params) -> Self {
        let mut p = MatN::zeros();
        let att = [
            INITIAL_TILT_SIGMA,
            INITIAL_TILT_SIGMA,
            INITIAL_HEADING_SIGMA,
        ];
        for i in 0..3 {
            p[(ATT + i, ATT + i)] = att[i] * att[i];
            p[(BIAS + i, BIAS + i)] = params.initial_bias_sigma.powi(2);
            p[(VEL + i, VEL + i)] = params.initial_velocity_sigma_mps.powi(2);
        }
        p[(DRAG, DRAG)] = params.drag_coefficient_sigma_per_s.powi(2);
        Self {
            q,
            bias: Vector3::zeros(),
            velocity: Vector3::zeros(),
            drag: params.drag_coefficient_per_s,
            drag_range: (
                params.drag_coefficient_per_s / DRAG_LEARNING_FACTOR,
                params.drag_coefficient_per_s * DRAG_LEARNING_FACTOR,
            ),
            p,
            acc_mean: [0.0; 2],
            noise_power: [INITIAL_NOISE_MPS2 * INITIAL_NOISE_MPS2; 2],
        }
    }

    /// Moves the nominal state by an error estimate.
    fn inject(&mut self, dx: &VecN) {
        self.q = exp_rotation(Vector3::new(dx[ATT], dx[ATT + 1], dx[ATT + 2])) * self.q;
        self.q.renormalize_fast();
        self.bias += Vector3::new(dx[BIAS], dx[BIAS + 1], dx[BIAS + 2]);
        self.velocity += Vector3::new(dx[VEL], dx[VEL + 1], dx[VEL + 2]);
        let (lo, hi) = self.drag_range;
        self.drag = (self.drag + dx[DRAG]).clamp(lo, hi);
    }

    /// One scalar observation `y = h·δx + noise(r)` of the error `δx` accumulated so far in
    /// this correction (`dx`): the observations of one sample are taken in turn, linearised
    /// about the same predicted state, and the sum is injected once at the end
    /// ([`State::inject`]), which is the batch update's result for independent noises. The
    /// innovation is clipped at [`CLIP_SIGMAS`]. The states in `frozen` are considered, not
    /// estimated: the observation does not move them (their gain is zero), and the covariance
    /// is then updated for the gain actually applied, `P − K·(Ph)ᵀ − (Ph)·Kᵀ + s·K·Kᵀ`, which
    /// holds for any gain; with nothing frozen that is the optimal gain's `P − K·(Ph)ᵀ`.
    fn observe(
        &mut self,
        dx: &mut VecN,
        innovation: f64,
        h: &[(usize, f64)],
        r: f64,
        frozen: &[usize],
    ) {
        let mut ph = VecN::zeros();
        let mut predicted = 0.0;
        for &(j, hj) in h {
            add_column(ph.as_mut_slice(), &self.p, j, hj);
            predicted += hj * dx[j];
        }
        let mut s = r;
        for &(j, hj) in h {
            s += hj * ph[j];
        }
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let sqrt_s = s.sqrt();
        let limit = CLIP_SIGMAS * sqrt_s;
        let y = (innovation - predicted).clamp(-limit, limit);
        // With u = Ph/√s the optimal update is P − u·uᵀ and the gain u/√s; u_i·u_j and u_j·u_i
        // are the same product, so P stays exactly symmetric without a pass over its triangle.
        let mut u = ph / sqrt_s;
        // A frozen state's part of u moves to `held`, and the general form above becomes
        // P − u·uᵀ − u·heldᵀ − held·uᵀ, with u zero where `held` is not.
        let mut held = VecN::zeros();
        for &i in frozen {
            held[i] = u[i];
            u[i] = 0.0;
        }
        // μ stays in its range by not moving past it: a clamp after the update would leave the
        // covariance believing in a move that did not happen, and the velocity, correlated
        // with μ, then took up the rest (EuRoC V1_02: 1.6 → 22 m/s in 0.7 s with μ held at its
        // bound).
        let (lo, hi) = self.drag_range;
        if !(lo..=hi).contains(&(self.drag + dx[DRAG] + u[DRAG] / sqrt_s * y)) {
            held[DRAG] += u[DRAG];
            u[DRAG] = 0.0;
        }
        subtract_outer(&mut self.p, &u);
        for i in 0..N {
            if held[i] != 0.0 {
                for j in 0..N {
                    let c = u[j] * held[i];
                    self.p[(i, j)] -= c;
                    self.p[(j, i)] -= c;
                }
            }
        }
        *dx += u * (y / sqrt_s);
    }
}

/// `p −= u·uᵀ`, column by column (contiguous, so the compiler vectorises it).
fn subtract_outer(p: &mut MatN, u: &VecN) {
    let u = u.as_slice();
    for (column, &uj) in p.as_mut_slice().chunks_exact_mut(N).zip(u) {
        for (pij, &ui) in column.iter_mut().zip(u) {
            *pij -= ui * uj;
        }
    }
}

/// `out += x·c` over `P`'s column `k`.
fn add_column(out: &mut [f64], p: &MatN, k: usize, c: f64) {
    let column = &p.as_slice()[k * N..(k + 1) * N];
    for (o, &x) in out.iter_mut().zip(column) {
        *o += x * c;
    }
}

/// The one step's state transition `F = I + A·dt`: its blocks other than identity and zero.
struct Transition {
    /// ∂δθ/∂δb: the bias turns the attitude through the rotation to the world frame.
    att_bias: Matrix3<f64>,
    /// ∂δv/∂δθ: a tilt error turns gravity in the body frame.
    vel_att: Matrix3<f64>,
    /// ∂δv/∂δb: a bias error turns the velocity (the −ω×v term).
    vel_bias: Matrix3<f64>,
    /// ∂δv/∂δv: the rotation of the velocity and its drag.
    vel_vel: Matrix3<f64>,
    /// ∂δv/∂δμ: the drag coefficient scales the drag.
    vel_drag: Vector3<f64>,
}

/// The states whose rows of `F` are not the identity's: the attitude and the velocity.
const MOVED: [usize; 6] = [ATT, ATT + 1, ATT + 2, VEL, VEL + 1, VEL + 2];
/// The others: the gyro bias and the drag coefficient.
const KEPT: [usize; 4] = [BIAS, BIAS + 1, BIAS + 2, DRAG];

impl Transition {
    /// `F·P·Fᵀ` for a symmetric `P`, exactly symmetric. `U = P·Fᵀ` differs from `P` only in
    /// the [`MOVED`] columns, each a sum of `P`'s columns (contiguous, so vectorised); of
    /// `F·U`, only the moved×moved block needs a product, the rest is `U` or its mirror.
    /// About half the work of two products with `F`'s blocks.
    fn propagate(&self, p: &mut MatN) {
        // U's moved columns, in MOVED's order.
        let mut u = [[0.0; N]; 6];
        for a in 0..3 {
            let (att, vel) = u.split_at_mut(3);
            let (att, vel) = (&mut att[a], &mut vel[a]);
            add_column(att, p, ATT + a, 1.0);
            add_column(vel, p, DRAG, self.vel_drag[a]);
            for b in 0..3 {
                add_column(att, p, BIAS + b, self.att_bias[(a, b)]);
                add_column(vel, p, ATT + b, self.vel_att[(a, b)]);
                add_column(vel, p, BIAS + b, self.vel_bias[(a, b)]);
                add_column(vel, p, VEL + b, self.vel_vel[(a, b)]);
            }
        }
        // In place: every entry written below is computed from `u` alone.
        for (column, &j) in u.iter().zip(&MOVED) {
            for i in KEPT {
                p[(i, j)] = column[i];
                p[(j, i)] = column[i];
            }
        }
        for ii in 0..MOVED.len() {
            for jj in ii..MOVED.len() {
                let v = self.row_times(ii, &u[jj]);
                p[(MOVED[ii], MOVED[jj])] = v;
                p[(MOVED[jj], MOVED[ii])] = v;
            }
        }
    }

    /// Row `MOVED[row]` of `F` times `x`.
    fn row_times(&self, row: usize, x: &[f64; N]) -> f64 {
        let mut sum = 0.0;
        if row < 3 {
            sum += x[ATT + row];
            for b in 0..3 {
                sum += self.att_bias[(row, b)] * x[BIAS + b];
            }
        } else {
            let a = row - 3;
            for b in 0..3 {
                sum += self.vel_att[(a, b)] * x[ATT + b]
                    + self.vel_bias[(a, b)] * x[BIAS + b]
                    + self.vel_vel[(a, b)] * x[VEL + b];
            }
            sum += self.vel_drag[a] * x[DRAG];
        }
        sum
    }
}

/// `[v]×`, the matrix of the cross product `v × ·`.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Where the thrust axis is in the sensor's frame, found from the first samples.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MountSearch {
    /// Sum of the specific force so far, m/s².
    acc_sum: Vector3<f64>,
    /// Device time covered so far, s.
    elapsed_s: f64,
    /// The sensor's attitude meanwhile (body → ENU): levelled from the first sample and turned
    /// by the gyro, so that the estimate moves from the first sample on.
    attitude: UnitQuaternion<f64>,
}

impl MountSearch {
    fn add(&mut self, acc: Option<Vector3<f64>>) -> AttitudeStatus {
        match acc {
            Some(a) if a.norm_squared() > 0.0 => {
                self.acc_sum += a;
                AttitudeStatus::empty()
            }
            _ => AttitudeStatus::NO_ACC_UPDATE,
        }
    }
}

/// The filter: parameters, their coefficients, the state, and the step pending correction.
#[derive(Debug, Clone)]
pub struct Multirotor {
    params: Params,
    coeffs: Coefficients,
    state: State,
    /// Sensor frame → vehicle frame, whose z axis is the thrust axis. The state is the
    /// vehicle's; the estimate is the sensor's, as every filter's is.
    mount: UnitQuaternion<f64>,
    /// While the thrust axis is still being averaged (`thrust_axis` not given): until then the
    /// estimate is the level of that average.
    mount_search: Option<MountSearch>,
    /// The gyro of the step predicted last and its length: the velocity's prediction needs the
    /// same sample's accelerometer, so it happens in the correction.
    pending: Option<(Vector3<f64>, f64)>,
    /// The last vertical specific force (vehicle frame), m/s²: the thrust input while a sample
    /// has no accelerometer.
    last_thrust_mps2: f64,
}

impl Multirotor {
    /// The filter before its first sample.
    pub fn new(params: Params) -> Result<Self, ParamError> {
        params.validate()?;
        let mut filter = Self {
            coeffs: Coefficients::new(&params),
            state: State::new(UnitQuaternion::identity(), &params),
            mount: UnitQuaternion::identity(),
            mount_search: None,
            pending: None,
            last_thrust_mps2: STANDARD_GRAVITY_MPS2,
            params,
        };
        filter.reset();
        Ok(filter)
    }

    /// The thrust axis the parameters give, `None` for "find it".
    fn given_thrust_axis(&self) -> Option<Vector3<f64>> {
        let axis = Vector3::from(self.params.thrust_axis);
        (axis.norm() > 0.0).then_some(axis)
    }

    /// Starts the state from specific force `acc` (sensor frame) once the mounting is known.
    fn start(&mut self, acc: Option<Vector3<f64>>) {
        let level = acc
            .and_then(|a| level_from_acc((self.mount * a).into()))
            .unwrap_or_else(UnitQuaternion::identity);
        self.state = State::new(level, &self.params);
        self.last_thrust_mps2 = acc.map_or(STANDARD_GRAVITY_MPS2, |a| (self.mount * a).z);
    }

    /// The body velocity estimate, m/s.
    pub fn velocity_mps(&self) -> [f64; 3] {
        self.state.velocity.into()
    }

    /// The drag coefficient estimate, 1/s.
    pub fn drag_coefficient_per_s(&self) -> f64 {
        self.state.drag
    }

    /// Strapdown of the attitude and the body velocity over `dt`, with the covariance.
    fn propagate(&mut self, gyro_radps: Vector3<f64>, dt: f64, thrust_mps2: f64) {
        let s = &mut self.state;
        let omega = gyro_radps - s.bias;
        let r = s.q.to_rotation_matrix().into_inner();
        let gravity_world = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY_MPS2);
        let gravity_body = r.transpose() * gravity_world;
        let mu = s.drag;
        let v = s.velocity;
        let force = Vector3::new(-mu * v.x, -mu * v.y, thrust_mps2);
        let v_dot = force + gravity_body - omega.cross(&v);

        // F = I + A·dt, A the error dynamics' Jacobian, kept as its non-trivial blocks.
        let mut a_vv = -skew(&omega);
        a_vv[(0, 0)] -= mu;
        a_vv[(1, 1)] -= mu;
        let f = Transition {
            att_bias: -r * dt,
            vel_att: r.transpose() * skew(&gravity_world) * dt,
            vel_bias: -skew(&v) * dt,
            vel_vel: Matrix3::identity() + a_vv * dt,
            vel_drag: Vector3::new(-v.x * dt, -v.y * dt, 0.0),
        };

        s.q *= exp_rotation(omega * dt);
        s.q.renormalize_fast();
        s.velocity += v_dot * dt;

        f.propagate(&mut s.p);
        // A scale error is a rate error that lasts: per step it adds (s·|ω|·dt)².
        let q_att = self.coeffs.gyro_var_rate * dt
            + (self.params.gyro_scale_error * omega.norm() * dt).powi(2);
        let q_bias = self.coeffs.bias_var_rate * dt;
        let q_vel_xy = self.coeffs.model_psd * dt;
        // The thrust input carries the accelerometer's noise and vibration into the velocity.
        let q_vel_z = (self.coeffs.acc_psd + self.coeffs.model_psd) * dt;
        for i in 0..3 {
            s.p[(ATT + i, ATT + i)] += q_att;
            s.p[(BIAS + i, BIAS + i)] += q_bias;
        }
        s.p[(VEL, VEL)] += q_vel_xy;
        s.p[(VEL + 1, VEL + 1)] += q_vel_xy;
        s.p[(VEL + 2, VEL + 2)] += q_vel_z;
        if self.params.drag_coefficient_sigma_per_s > 0.0 {
            s.p[(DRAG, DRAG)] += self.coeffs.drag_var_rate * dt;
        }
    }

    /// The accelerometer's x and y as a measurement of the drag, and the vertical speed's
    /// pseudo-observation.
    fn observe(&mut self, acc: &Vector3<f64>, dt: f64) {
        let white = self.coeffs.acc_psd / dt;
        let smoothing = (dt / self.params.noise_time_constant_s).min(1.0);
        let mean_smoothing = (dt / NOISE_MEAN_S).min(1.0);
        let learn_drag = self.params.drag_coefficient_sigma_per_s > 0.0;
        // The drag is learnt only at a speed where it shows: on the ground and in a hover the
        // velocity is near zero and μ·v says nothing of μ; learnt there it followed every small
        // tilt error down to its bound (EuRoC V1_02, before take-off), where the velocity is
        // barely observed and ran away.
        let speed2 = self.state.velocity.x.powi(2) + self.state.velocity.y.powi(2);
        let frozen: &[usize] = if learn_drag && speed2 < DRAG_LEARNING_MIN_SPEED_MPS.powi(2) {
            &[DRAG]
        } else {
            &[]
        };
        let mut dx = VecN::zeros();
        for axis in 0..2 {
            let s = &mut self.state;
            let predicted = -s.drag * s.velocity[axis];
            let innovation = acc[axis] - predicted;
            let rows = [(VEL + axis, -s.drag), (DRAG, -s.velocity[axis])];
            let h = if learn_drag { &rows[..] } else { &rows[..1] };
            // The drag changes as the velocity does, over seconds: what the accelerometer does
            // faster is noise and vibration, and that is the observation's weight. (Not the
            // innovation's power: that grows with the model's own error, and trusting the
            // accelerometer less the further the state is off made a small error run away.)
            let mean = &mut s.acc_mean[axis];
            *mean += mean_smoothing * (acc[axis] - *mean);
            let departure = acc[axis] - *mean;
            let power = &mut s.noise_power[axis];
            *power += smoothing * (departure * departure - *power);
            let r = power.max(white);
            s.observe(&mut dx, innovation, h, r, frozen);
        }
        let s = &mut self.state;
        let r = s.q.to_rotation_matrix().into_inner();
        let w = r * s.velocity;
        let h = [
            (ATT, w.y),
            (ATT + 1, -w.x),
            (VEL, r[(2, 0)]),
            (VEL + 1, r[(2, 1)]),
            (VEL + 2, r[(2, 2)]),
        ];
        // An assumption, not a measurement: it bounds the vertical velocity and must not tilt
        // the estimate or teach it the drag.
        s.observe(&mut dx, -w.z, &h, self.coeffs.climb_var_s / dt, &[DRAG]);
        s.inject(&dx);
    }
}

impl Estimator for Multirotor {
    fn name(&self) -> &'static str {
        "multirotor"
    }

    fn max_dt_s(&self) -> f64 {
        self.params.max_dt_s
    }

    fn initialise(&mut self, input: &Input) {
        self.reset();
        let acc = input.acc_mps2.map(Vector3::from);
        match &mut self.mount_search {
            Some(search) => {
                search.attitude = input
                    .acc_mps2
                    .and_then(level_from_acc)
                    .unwrap_or_else(UnitQuaternion::identity);
                search.add(acc);
            }
            None => self.start(acc),
        }
    }

    fn predict(&mut self, gyro_radps: [f64; 3], dt_s: f64) {
        self.pending = Some((self.mount * Vector3::from(gyro_radps), dt_s));
    }

    fn correct(&mut self, input: &Input, _dt_s: f64) -> AttitudeStatus {
        let acc = input.acc_mps2.map(Vector3::from);
        let pending = self.pending.take();
        if let Some(search) = &mut self.mount_search {
            if let Some((gyro, dt)) = pending {
                search.attitude *= exp_rotation(gyro * dt);
                search.attitude.renormalize_fast();
                search.elapsed_s += dt;
            }
            let status = search.add(acc);
            let Some(mount) = (search.elapsed_s >= self.params.mount_average_s)
                .then(|| level_from_acc(search.acc_sum.into()))
                .flatten()
            else {
                return status;
            };
            // The vehicle stands on its landing gear: the mean specific force is the thrust
            // axis, and the vehicle is level about it. Its heading is the one the gyro has
            // carried since the first sample.
            let vehicle = search.attitude * mount.inverse();
            let nose = vehicle * Vector3::x();
            let heading = nose.y.atan2(nose.x);
            self.mount = mount;
            self.mount_search = None;
            self.state = State::new(
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading),
                &self.params,
            );
            self.last_thrust_mps2 = acc.map_or(STANDARD_GRAVITY_MPS2, |a| (mount * a).z);
            return status;
        }
        let acc = acc.map(|a| self.mount * a);
        if let Some(a) = acc {
            self.last_thrust_mps2 = a.z;
        }
        let Some((gyro, dt)) = pending else {
            return AttitudeStatus::empty();
        };
        self.propagate(gyro, dt, self.last_thrust_mps2);
        match acc {
            Some(a) if dt > 0.0 => {
                self.observe(&a, dt);
                AttitudeStatus::empty()
            }
            _ => AttitudeStatus::NO_ACC_UPDATE,
        }
    }

    fn estimate(&self) -> Estimate {
        let s = &self.state;
        let q = match &self.mount_search {
            Some(search) => search.attitude,
            None => s.q * self.mount,
        };
        let c = q.coords; // nalgebra stores (x, y, z, w)
                          // The bias is reported in the sensor's frame, so its variances are those of the
                          // vehicle-frame block turned back by the mounting (Mᵀ·P_bb·M), not its raw diagonal.
        let m = self.mount.to_rotation_matrix().into_inner();
        let bias_cov = m.transpose() * s.p.fixed_view::<3, 3>(BIAS, BIAS) * m;
        let diag = std::array::from_fn(|i| {
            if i < BIAS {
                s.p[(ATT + i, ATT + i)]
            } else {
                bias_cov[(i - BIAS, i - BIAS)]
            }
        });
        let bias = self.mount.inverse() * s.bias;
        let mut e = Estimate::from_quat([c[3], c[0], c[1], c[2]], bias.into(), diag);
        let power = s.noise_power[0] + s.noise_power[1];
        e.vibration_mps2 = power.sqrt() as f32;
        e
    }

    fn is_healthy(&self) -> bool {
        let s = &self.state;
        let d: [f64; N] = std::array::from_fn(|i| s.p[(i, i)]);
        (s.q.coords.sum() + s.bias.sum() + s.velocity.sum() + s.drag + d.iter().sum::<f64>())
            .is_finite()
            && d.iter().all(|&v| v >= 0.0)
            && d[ATT..ATT + 3].iter().all(|&v| v <= DIVERGED_ATTITUDE_VAR)
            && s.velocity.norm_squared() <= MAX_SPEED_MPS * MAX_SPEED_MPS
    }

    fn reset(&mut self) {
        self.state = State::new(UnitQuaternion::identity(), &self.params);
        self.pending = None;
        self.last_thrust_mps2 = STANDARD_GRAVITY_MPS2;
        match self.given_thrust_axis() {
            Some(axis) => {
                self.mount = level_from_acc(axis.into()).unwrap_or_else(UnitQuaternion::identity);
                self.mount_search = None;
            }
            None => {
                self.mount = UnitQuaternion::identity();
                self.mount_search = Some(MountSearch {
                    acc_sum: Vector3::zeros(),
                    elapsed_s: 0.0,
                    attitude: UnitQuaternion::identity(),
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sparse_transition_is_the_dense_one() {
        let f = Transition {
            att_bias: Matrix3::from_fn(|i, j| 0.1 * (i + 2 * j) as f64 - 0.3),
            vel_att: Matrix3::from_fn(|i, j| 0.2 * (2 * i + j) as f64 - 0.5),
            vel_bias: Matrix3::from_fn(|i, j| (i as f64 - j as f64) * 0.07),
            vel_vel: Matrix3::from_fn(|i, j| if i == j { 0.99 } else { 0.01 * (i + j) as f64 }),
            vel_drag: Vector3::new(-0.4, 0.25, 0.0),
        };
        let mut dense = MatN::identity();
        dense
            .fixed_view_mut::<3, 3>(ATT, BIAS)
            .copy_from(&f.att_bias);
        dense.fixed_view_mut::<3, 3>(VEL, ATT).copy_from(&f.vel_att);
        dense
            .fixed_view_mut::<3, 3>(VEL, BIAS)
            .copy_from(&f.vel_bias);
        dense.fixed_view_mut::<3, 3>(VEL, VEL).copy_from(&f.vel_vel);
        dense
            .fixed_view_mut::<3, 1>(VEL, DRAG)
            .copy_from(&f.vel_drag);
        let x = MatN::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let p = x * x.transpose();
        let mut propagated = p;
        f.propagate(&mut propagated);
        assert!((propagated - dense * p * dense.transpose()).abs().max() < 1e-9);
        assert_eq!(propagated, propagated.transpose());
    }

    /// The rank-one form of the update is the general one, `P − K·(Ph)ᵀ − (Ph)·Kᵀ + s·K·Kᵀ`
    /// with the frozen states' gain zero, and exactly symmetric.
    #[test]
    fn the_rank_one_update_is_the_general_one() {
        let params = Params::default();
        let x = MatN::from_fn(|i, j| ((i * 5 + j * 3) % 7) as f64 * 0.1 - 0.3);
        let mut state = State::new(UnitQuaternion::identity(), &params);
        state.p = x * x.transpose() + MatN::identity() * 0.01;
        let h = [(VEL, -0.5), (DRAG, -2.0)];
        let r = 0.04;
        let before = state.p;
        let ph: VecN = h.iter().map(|&(j, hj)| before.column(j) * hj).sum();
        let s = r + h.iter().map(|&(j, hj)| hj * ph[j]).sum::<f64>();
        for frozen in [&[][..], &[DRAG][..]] {
            state.p = before;
            let mut dx = VecN::zeros();
            state.observe(&mut dx, 1e-3, &h, r, frozen);
            let mut k = ph / s;
            for &i in frozen {
                k[i] = 0.0;
            }
            let expected = before - k * ph.transpose() - ph * k.transpose() + k * k.transpose() * s;
            assert!(
                (state.p - expected).abs().max() < 1e-12,
                "frozen {frozen:?}"
            );
            assert_eq!(state.p, state.p.transpose());
            assert!((dx - k * 1e-3).abs().max() < 1e-15);
        }
    }

    #[test]
    fn skew_is_the_cross_product() {
        let (a, b) = (Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.3, 0.7, -1.1));
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-15);
    }
}
