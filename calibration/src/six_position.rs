//! The accelerometer's bias, scale and misalignment, and the gyro's bias, from static poses:
//! the six-position test (each axis up, then down) or more poses.
//!
//! At rest the accelerometer reads gravity alone, `raw = C⁻¹·g_body + b`, whatever the pose,
//! so `|C(raw − b)| = g` in every pose. With the six faces up and down, that determines the
//! bias and the scale of each axis (six unknowns, six poses). Misalignment (the three entries
//! of an upper-triangular `C` above its diagonal; the rotation part is the mounting, which no
//! static test tells) needs poses between the faces: it is fitted only with at least
//! [`MIN_POSES_FOR_MISALIGNMENT`] distinct poses and when the fit's normal equations are well
//! conditioned, else left at zero and said so. The gyro bias is the rate at rest, averaged over
//! every pose (the Earth's rotation, 7.3e-5 rad/s at most, is left in it).
//!
//! ```
//! use calibration::six_position::{calibrate, Pose, Options};
//! let g = 9.80665;
//! let faces = [[g, 0.0, 0.0], [-g, 0.0, 0.0], [0.0, g, 0.0], [0.0, -g, 0.0], [0.0, 0.0, g], [0.0, 0.0, -g]];
//! let poses: Vec<Pose> = faces.iter().map(|a| Pose {
//!     acc_mean: [a[0] + 0.1, a[1], a[2] - 0.2], gyro_mean: [0.01, 0.0, 0.0],
//!     samples: 400, start_index: 0, duration_s: 4.0 }).collect();
//! let c = calibrate(&poses, &Options::default()).unwrap();
//! assert!((c.acc_bias[0] - 0.1).abs() < 1e-9 && (c.acc_bias[2] + 0.2).abs() < 1e-9);
//! ```

use crate::{mul, norm, M3, V3};
use nalgebra::{SMatrix, SVector};

/// Distinct poses from which misalignment is fitted.
pub const MIN_POSES_FOR_MISALIGNMENT: usize = 9;

/// One static pose: means over a stretch at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Mean specific force, m/s², raw.
    pub acc_mean: V3,
    /// Mean rate, rad/s, raw.
    pub gyro_mean: V3,
    /// Samples averaged.
    pub samples: usize,
    /// Index of its first sample in the recording.
    pub start_index: usize,
    /// Its length, s.
    pub duration_s: f64,
}

/// How rest is found and poses are told apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Gravity, m/s². Default 9.80665 (the local value differs by up to 0.3 %: give it for a
    /// scale better than that).
    pub gravity_mps2: f64,
    /// Rest: largest RMS deviation of the accelerometer from its mean over a window, m/s².
    /// Default 0.15.
    pub acc_std_max_mps2: f64,
    /// Rest: largest RMS deviation of the gyro from its mean over a window, rad/s. Default 0.02.
    pub gyro_std_max_radps: f64,
    /// Rest: largest mean rate, rad/s (a turn at a steady rate is no rest). Default 0.2
    /// (11 °/s, above any turn-on bias worth calibrating).
    pub gyro_mean_max_radps: f64,
    /// Window of the rest test, s. Default 0.5.
    pub window_s: f64,
    /// Shortest pose, s (after trimming). Default 2.
    pub min_pose_s: f64,
    /// Trimmed off both ends of a rest stretch, s (the hand letting go). Default 0.5.
    pub trim_s: f64,
    /// Two rest stretches whose gravity directions are closer than this are one pose, rad.
    /// Default 0.175 (10°).
    pub same_pose_rad: f64,
    /// A face (an axis up or down) is covered by a pose whose gravity is within this of it, rad.
    /// Default 0.52 (30°).
    pub face_tolerance_rad: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            gravity_mps2: 9.80665,
            acc_std_max_mps2: 0.15,
            gyro_std_max_radps: 0.02,
            gyro_mean_max_radps: 0.2,
            window_s: 0.5,
            min_pose_s: 2.0,
            trim_s: 0.5,
            same_pose_rad: 10f64.to_radians(),
            face_tolerance_rad: 30f64.to_radians(),
        }
    }
}

/// Why no calibration came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Some faces were never up or down.
    #[error(
        "{found} static pose(s) found, covering {covered} of the 6 faces; missing: {missing}. \
         Hold the vehicle still (≥ {min_pose_s} s each) with each of its axes pointing up and then \
         down: rotate the vehicle through every orientation"
    )]
    Coverage {
        /// Poses found.
        found: usize,
        /// Faces covered.
        covered: usize,
        /// The faces missing, e.g. "+x up, −z up".
        missing: String,
        /// [`Options::min_pose_s`].
        min_pose_s: f64,
    },
    /// The fit did not converge to plausible values.
    #[error("the six-position fit is implausible: {0}")]
    Implausible(String),
    /// The sample rate or an option is out of range.
    #[error("{0}")]
    Input(String),
}

/// The calibration: `acc_calibrated = acc_matrix·(raw − acc_bias)`,
/// `gyro_calibrated = raw − gyro_bias`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuCalibration {
    /// Accelerometer bias, m/s².
    pub acc_bias: V3,
    /// Accelerometer correction (scale on the diagonal, misalignment above it), row-major.
    pub acc_matrix: M3,
    /// Scale error per axis, as a fraction (the sensor reads (1 + e)·the truth): 1/C_ii − 1.
    pub acc_scale_error: V3,
    /// Whether the misalignment was fitted (else it is zero: not determined by the poses).
    pub misalignment_fitted: bool,
    /// Gyro bias, rad/s.
    pub gyro_bias: V3,
    /// RMS of |raw| − g over the poses, m/s².
    pub residual_before_mps2: f64,
    /// RMS of |calibrated| − g over the poses, m/s².
    pub residual_after_mps2: f64,
    /// The poses used.
    pub poses: Vec<Pose>,
    /// Faces covered (of 6).
    pub faces_covered: usize,
}

/// The static poses of a recording (`acc`, `gyro`: one entry per sample, at `rate_hz`).
pub fn find_poses(
    acc: &[V3],
    gyro: &[V3],
    rate_hz: f64,
    o: &Options,
) -> Result<Vec<Pose>, CalibrationError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1e5) {
        return Err(CalibrationError::Input(format!(
            "sample rate {rate_hz} Hz: must be finite, > 0 and ≤ 100000"
        )));
    }
    let n = acc.len().min(gyro.len());
    let win = ((o.window_s * rate_hz).round() as usize).max(2);
    // Rest per window, then stretches of consecutive rest windows.
    let mut stretches: Vec<(usize, usize)> = Vec::new();
    let mut start: Option<usize> = None;
    let mut k = 0;
    while k + win <= n {
        let rest = window_at_rest(&acc[k..k + win], &gyro[k..k + win], o);
        match (rest, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                stretches.push((s, k));
                start = None;
            }
            _ => {}
        }
        k += win;
    }
    if let Some(s) = start {
        stretches.push((s, k));
    }
    let trim = (o.trim_s * rate_hz).round() as usize;
    let min_len = ((o.min_pose_s * rate_hz).round() as usize).max(1);
    let mut poses: Vec<Pose> = Vec::new();
    for (s, e) in stretches {
        let (s, e) = (s + trim, e.saturating_sub(trim));
        if e <= s || e - s < min_len {
            continue;
        }
        let len = (e - s) as f64;
        let mut am = [0.0; 3];
        let mut gm = [0.0; 3];
        for i in s..e {
            for j in 0..3 {
                am[j] += acc[i][j] / len;
                gm[j] += gyro[i][j] / len;
            }
        }
        let pose = Pose {
            acc_mean: am,
            gyro_mean: gm,
            samples: e - s,
            start_index: s,
            duration_s: len / rate_hz,
        };
        // The same pose again (put down twice the same way): one pose, the means weighed by
        // their samples, so that no pose counts twice in the fit.
        match poses
            .iter_mut()
            .find(|p| angle(p.acc_mean, am) < o.same_pose_rad)
        {
            Some(p) => {
                let (a, b) = (p.samples as f64, pose.samples as f64);
                for j in 0..3 {
                    p.acc_mean[j] = (p.acc_mean[j] * a + am[j] * b) / (a + b);
                    p.gyro_mean[j] = (p.gyro_mean[j] * a + gm[j] * b) / (a + b);
                }
                p.samples += pose.samples;
                p.duration_s += pose.duration_s;
            }
            None => poses.push(pose),
        }
    }
    Ok(poses)
}

fn window_at_rest(acc: &[V3], gyro: &[V3], o: &Options) -> bool {
    let (am, av) = mean_var(acc);
    let (gm, gv) = mean_var(gyro);
    let finite = am.iter().chain(&gm).all(|v| v.is_finite());
    finite
        && av.sqrt() <= o.acc_std_max_mps2
        && gv.sqrt() <= o.gyro_std_max_radps
        && norm(gm) <= o.gyro_mean_max_radps
        && norm(am) > 0.5 * o.gravity_mps2
}

/// Mean and total variance (summed over the axes).
fn mean_var(v: &[V3]) -> (V3, f64) {
    let n = v.len() as f64;
    let mut m = [0.0; 3];
    for x in v {
        for j in 0..3 {
            m[j] += x[j] / n;
        }
    }
    let var = v
        .iter()
        .map(|x| (0..3).map(|j| (x[j] - m[j]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / n;
    (m, var)
}

fn angle(a: V3, b: V3) -> f64 {
    let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (norm(a) * norm(b));
    if d.is_finite() {
        d.clamp(-1.0, 1.0).acos()
    } else {
        std::f64::consts::PI
    }
}

const FACES: [(&str, V3); 6] = [
    ("+x up", [1.0, 0.0, 0.0]),
    ("−x up", [-1.0, 0.0, 0.0]),
    ("+y up", [0.0, 1.0, 0.0]),
    ("−y up", [0.0, -1.0, 0.0]),
    ("+z up", [0.0, 0.0, 1.0]),
    ("−z up", [0.0, 0.0, -1.0]),
];

/// The calibration from `poses` (see [`find_poses`]).
pub fn calibrate(poses: &[Pose], o: &Options) -> Result<ImuCalibration, CalibrationError> {
    let g = o.gravity_mps2;
    if !(g.is_finite() && (1.0..=100.0).contains(&g)) {
        return Err(CalibrationError::Input(format!(
            "gravity {g} m/s²: must be from 1 to 100"
        )));
    }
    let missing: Vec<&str> = FACES
        .iter()
        .filter(|(_, f)| {
            !poses
                .iter()
                .any(|p| angle(p.acc_mean, *f) <= o.face_tolerance_rad)
        })
        .map(|(name, _)| *name)
        .collect();
    let covered = 6 - missing.len();
    if !missing.is_empty() {
        return Err(CalibrationError::Coverage {
            found: poses.len(),
            covered,
            missing: missing.join(", "),
            min_pose_s: o.min_pose_s,
        });
    }
    // Start: the classic six-position formulas, per axis from the poses nearest its faces.
    let mut bias = [0.0; 3];
    let mut scale = [1.0; 3];
    for axis in 0..3 {
        let nearest = |sign: f64| {
            poses
                .iter()
                .max_by(|a, b| {
                    let ka = sign * a.acc_mean[axis] / norm(a.acc_mean);
                    let kb = sign * b.acc_mean[axis] / norm(b.acc_mean);
                    ka.total_cmp(&kb)
                })
                .map(|p| p.acc_mean[axis])
                .unwrap_or(0.0)
        };
        let (up, down) = (nearest(1.0), nearest(-1.0));
        bias[axis] = 0.5 * (up + down);
        // C_ii: the truth over the reading.
        scale[axis] = 2.0 * g / (up - down);
    }
    let mut params = SVector::<f64, 9>::from([
        bias[0], bias[1], bias[2], scale[0], scale[1], scale[2], 0.0, 0.0, 0.0,
    ]);
    let full = poses.len() >= MIN_POSES_FOR_MISALIGNMENT;
    let mut fitted_full = false;
    if full {
        let mut p = params;
        if gauss_newton(poses, g, &mut p, true) && well_conditioned(poses, g, &p) {
            params = p;
            fitted_full = true;
        }
    }
    if !fitted_full {
        gauss_newton(poses, g, &mut params, false);
    }
    let c = matrix(&params);
    let b: V3 = [params[0], params[1], params[2]];
    if !c.iter().flatten().chain(&b).all(|v| v.is_finite()) {
        return Err(CalibrationError::Implausible(
            "the fit did not converge".into(),
        ));
    }
    for (i, row) in c.iter().enumerate() {
        if !(0.5..=2.0).contains(&row[i]) {
            return Err(CalibrationError::Implausible(format!(
                "the scale of axis {i} came out {} (more than a factor 2 off): are the poses really at rest?",
                1.0 / row[i]
            )));
        }
    }
    let rms = |f: &dyn Fn(V3) -> V3| {
        (poses
            .iter()
            .map(|p| (norm(f(p.acc_mean)) - g).powi(2))
            .sum::<f64>()
            / poses.len() as f64)
            .sqrt()
    };
    let total: usize = poses.iter().map(|p| p.samples).sum();
    let mut gyro_bias = [0.0; 3];
    for p in poses {
        for (b, m) in gyro_bias.iter_mut().zip(p.gyro_mean) {
            *b += m * p.samples as f64 / total.max(1) as f64;
        }
    }
    Ok(ImuCalibration {
        acc_bias: b,
        acc_matrix: c,
        acc_scale_error: std::array::from_fn(|i| 1.0 / c[i][i] - 1.0),
        misalignment_fitted: fitted_full,
        gyro_bias,
        residual_before_mps2: rms(&|a| a),
        residual_after_mps2: rms(&|a| crate::apply(&c, b, a)),
        poses: poses.to_vec(),
        faces_covered: covered,
    })
}

/// The correction matrix of the parameters (bias 0..3, diagonal 3..6, above it 6..9).
fn matrix(p: &SVector<f64, 9>) -> M3 {
    [[p[3], p[6], p[7]], [0.0, p[4], p[8]], [0.0, 0.0, p[5]]]
}

/// Residuals |C(a − b)| − g and their Jacobian over the parameters (the misalignment columns
/// zero when `full` is false).
fn jacobian(
    poses: &[Pose],
    g: f64,
    p: &SVector<f64, 9>,
    full: bool,
) -> (Vec<f64>, Vec<SVector<f64, 9>>) {
    let c = matrix(p);
    let b = [p[0], p[1], p[2]];
    let mut r = Vec::with_capacity(poses.len());
    let mut j = Vec::with_capacity(poses.len());
    for pose in poses {
        let d: V3 = std::array::from_fn(|k| pose.acc_mean[k] - b[k]);
        let u = mul(&c, d);
        let n = norm(u).max(1e-12);
        r.push(n - g);
        let mut row = SVector::<f64, 9>::zeros();
        // ∂|u|/∂b = −Cᵀu/|u|.
        for k in 0..3 {
            row[k] = -(0..3).map(|i| c[i][k] * u[i]).sum::<f64>() / n;
        }
        row[3] = u[0] * d[0] / n;
        row[4] = u[1] * d[1] / n;
        row[5] = u[2] * d[2] / n;
        if full {
            row[6] = u[0] * d[1] / n;
            row[7] = u[0] * d[2] / n;
            row[8] = u[1] * d[2] / n;
        }
        j.push(row);
    }
    (r, j)
}

/// Gauss–Newton (damped slightly) from `p`; `false` when it failed to converge.
fn gauss_newton(poses: &[Pose], g: f64, p: &mut SVector<f64, 9>, full: bool) -> bool {
    for _ in 0..50 {
        let (r, j) = jacobian(poses, g, p, full);
        let mut jtj = SMatrix::<f64, 9, 9>::zeros();
        let mut jtr = SVector::<f64, 9>::zeros();
        for (ri, ji) in r.iter().zip(&j) {
            jtj += ji * ji.transpose();
            jtr += ji * *ri;
        }
        for k in 0..9 {
            // Unused columns (misalignment in the diagonal model) stay put.
            jtj[(k, k)] += if jtj[(k, k)] == 0.0 {
                1.0
            } else {
                1e-9 * jtj[(k, k)]
            };
        }
        let Some(step) = jtj.cholesky().map(|ch| ch.solve(&(-jtr))) else {
            return false;
        };
        *p += step;
        if !p.iter().all(|v| v.is_finite()) {
            return false;
        }
        if step.norm() < 1e-13 * (1.0 + p.norm()) {
            return true;
        }
    }
    true
}

/// Whether the full model's normal equations determine every parameter (reciprocal condition
/// above 1e-8): poses only at the six faces leave the misalignment free.
fn well_conditioned(poses: &[Pose], g: f64, p: &SVector<f64, 9>) -> bool {
    let (_, j) = jacobian(poses, g, p, true);
    let mut jtj = SMatrix::<f64, 9, 9>::zeros();
    for ji in &j {
        jtj += ji * ji.transpose();
    }
    let e = jtj.symmetric_eigenvalues();
    let (lo, hi) = e.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    hi > 0.0 && lo / hi > 1e-8
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3, Vector3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const G: f64 = 9.80665;

    /// Raw readings of an accelerometer with `bias` and scale errors `scale` (reads (1 + e)·truth)
    /// and misalignment `mis` (upper entries of the sensor's matrix), at gravity directions `up`
    /// (body-frame unit vectors).
    fn poses(ups: &[V3], bias: V3, scale: V3, mis: V3, noise: f64, seed: u64) -> Vec<Pose> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise.max(1e-300)).unwrap();
        let sensor = Matrix3::new(
            1.0 + scale[0],
            mis[0],
            mis[1],
            0.0,
            1.0 + scale[1],
            mis[2],
            0.0,
            0.0,
            1.0 + scale[2],
        );
        ups.iter()
            .enumerate()
            .map(|(i, u)| {
                let a = sensor * Vector3::new(u[0], u[1], u[2]) * G;
                Pose {
                    acc_mean: std::array::from_fn(|k| {
                        a[k] + bias[k] + if noise > 0.0 { n.sample(&mut rng) } else { 0.0 }
                    }),
                    gyro_mean: [0.01, -0.02, 0.03],
                    samples: 400,
                    start_index: i * 1000,
                    duration_s: 4.0,
                }
            })
            .collect()
    }

    fn six() -> Vec<V3> {
        FACES.iter().map(|(_, f)| *f).collect()
    }

    #[test]
    fn recovers_biases_of_0_2_and_scale_errors_of_1_percent_within_10_percent() {
        let bias = [0.2, -0.2, 0.2];
        let scale = [0.01, -0.01, 0.01];
        // Averaged noise of 4 s at 100 Hz of a 2e-3 m/s²/√Hz accelerometer: 1e-3 m/s².
        let p = poses(&six(), bias, scale, [0.0; 3], 1e-3, 1);
        let c = calibrate(&p, &Options::default()).unwrap();
        for k in 0..3 {
            assert!((c.acc_bias[k] - bias[k]).abs() < 0.1 * 0.2, "{c:?}");
            assert!(
                (c.acc_scale_error[k] - scale[k]).abs() < 0.1 * 0.01,
                "{c:?}"
            );
        }
        assert!(!c.misalignment_fitted);
        assert!(c.residual_after_mps2 < c.residual_before_mps2);
        for (got, want) in c.gyro_bias.iter().zip([0.01, -0.02, 0.03]) {
            assert!((got - want).abs() < 1e-12);
        }
    }

    #[test]
    fn misalignment_is_fitted_from_poses_between_the_faces() {
        let mut ups = six();
        for (r, p) in [
            (0.5, 0.3),
            (-0.6, 0.8),
            (1.0, -0.4),
            (2.0, 1.0),
            (-2.3, -0.9),
            (2.7, 0.2),
        ] {
            let v = Rotation3::from_euler_angles(r, p, 0.0).inverse() * Vector3::z();
            ups.push([v.x, v.y, v.z]);
        }
        let mis = [0.005, -0.004, 0.003];
        let p = poses(&ups, [0.1, 0.05, -0.1], [0.02, 0.0, -0.01], mis, 0.0, 1);
        let c = calibrate(&p, &Options::default()).unwrap();
        assert!(c.misalignment_fitted);
        assert!(c.residual_after_mps2 < 1e-9, "{c:?}");
        // C is the inverse of the sensor's matrix.
        let sensor = Matrix3::new(1.02, mis[0], mis[1], 0.0, 1.0, mis[2], 0.0, 0.0, 0.99);
        let cm = Matrix3::from_fn(|i, j| c.acc_matrix[i][j]);
        assert!((cm * sensor - Matrix3::identity()).abs().max() < 1e-9);
    }

    #[test]
    fn a_missing_face_is_named() {
        let ups: Vec<V3> = six().into_iter().filter(|u| u[2] > -0.5).collect();
        let p = poses(&ups, [0.0; 3], [0.0; 3], [0.0; 3], 0.0, 1);
        let err = calibrate(&p, &Options::default()).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("−z up") && text.contains("5 of the 6"),
            "{text}"
        );
    }

    #[test]
    fn static_poses_are_found_between_motions() {
        // 3 s still, 1 s turning, 3 s still the other way up, at 100 Hz.
        let rate = 100.0;
        let mut acc = Vec::new();
        let mut gyro = Vec::new();
        for k in 0..700 {
            let t = k as f64 / rate;
            let angle = if t < 3.0 {
                0.0
            } else if t < 4.0 {
                (t - 3.0) * std::f64::consts::PI
            } else {
                std::f64::consts::PI
            };
            let rate_x = if (3.0..4.0).contains(&t) {
                std::f64::consts::PI
            } else {
                0.0
            };
            acc.push([0.0, G * angle.sin(), G * angle.cos()]);
            gyro.push([rate_x, 0.0, 0.0]);
        }
        let p = find_poses(&acc, &gyro, rate, &Options::default()).unwrap();
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(p[0].acc_mean[2] > 9.0 && p[1].acc_mean[2] < -9.0);
        assert!(find_poses(&acc, &gyro, f64::NAN, &Options::default()).is_err());
        assert!(find_poses(&[], &[], 100.0, &Options::default())
            .unwrap()
            .is_empty());
    }
}
