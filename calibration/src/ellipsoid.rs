//! The magnetometer's hard and soft iron by a robust ellipsoid fit.
//!
//! A magnetometer turned through every orientation in a uniform field reads points on an
//! ellipsoid: `raw = S·m + o`, with `m` the field in the sensor's frame (on a sphere of radius
//! |B|), `o` the hard iron (the vehicle's own magnets and steel, fixed in the body) and `S` the
//! soft iron (nearby metal bending the field, symmetric once a rotation, which no fit can tell
//! from the vehicle's attitude, is left out). The calibration undoes it:
//! `calibrated = W·(raw − o)` with `W` symmetric, `det W = 1` (it changes the shape, not the
//! volume) and the calibrated points on the sphere of radius [`EllipsoidFit::field_strength`].
//!
//! The fit, in three steps, on points centred at their mean and scaled to unit RMS (so its
//! normal equations are well conditioned whatever the unit, µT, mG or a.u.):
//!
//! 1. **Algebraic**: the quadric `pᵀA p + 2bᵀp = 1` by linear least squares (9 unknowns);
//!    its centre is `−A⁻¹b`, and `A` scaled to the centre must be positive definite (else the
//!    points do not lie on an ellipsoid: refused).
//! 2. **Iteratively reweighted** (Huber): a point whose residual `|W(p − c)| − 1` is beyond
//!    1.345 robust σ (from the median absolute deviation) is weighed down in proportion, one
//!    beyond [`FitOptions::reject_sigma`] σ is left out (a motor's current spike, a passing
//!    car), and the algebraic fit is solved again with those weights.
//! 3. **Geometric refinement**: Levenberg–Marquardt (Gauss–Newton with a damping that falls
//!    back to gradient steps when a step does not lower the cost) on the residuals
//!    `|W(p − c)| − 1` over the centre and the six entries of `W`, reweighting as in step 2.
//!    The algebraic fit minimises a residual whose weight grows with the distance from the
//!    centre, biased towards the ellipsoid's long axes; the geometric one has no such bias.

use crate::{norm, M3, V3};
use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector3};

/// Largest ratio of the fitted ellipsoid's longest to its shortest axis.
pub const MAX_AXIS_RATIO: f64 = 10.0;

/// How the fit runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Fewest points (non-finite ones excluded) to fit at all. Default 50.
    pub min_points: usize,
    /// Huber's threshold, in robust σ of the residuals: beyond it a point's weight falls as
    /// 1/|r|. Default 1.345 (95 % efficiency on Gaussian residuals).
    pub huber_k: f64,
    /// Beyond this many robust σ a point is an outlier: weight 0. Default 5.
    pub reject_sigma: f64,
    /// Reweighting rounds of the algebraic fit and of the refinement. Default 8.
    pub reweight_rounds: usize,
    /// Levenberg–Marquardt iterations per round of the refinement. Default 30.
    pub max_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            min_points: 50,
            huber_k: 1.345,
            reject_sigma: 5.0,
            reweight_rounds: 8,
            max_iterations: 30,
        }
    }
}

/// Why no ellipsoid was fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Too few usable points.
    #[error("{got} usable field samples, at least {need} are needed for an ellipsoid fit")]
    TooFewPoints {
        /// Finite points given.
        got: usize,
        /// [`FitOptions::min_points`].
        need: usize,
    },
    /// The points lie on no ellipsoid (a plane, a line, a hyperboloid: the sensor barely
    /// moved, or not through enough directions).
    #[error(
        "the field samples lie on no ellipsoid ({0}): rotate the vehicle through every orientation"
    )]
    NotAnEllipsoid(&'static str),
}

/// A fitted ellipsoid: the calibration `calibrated = soft_iron·(raw − offset)`.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidFit {
    /// Hard iron: the ellipsoid's centre, in the unit of the samples.
    pub offset: V3,
    /// Soft-iron correction, symmetric, determinant 1, row-major.
    pub soft_iron: M3,
    /// The radius of the calibrated sphere (the field strength), unit of the samples.
    pub field_strength: f64,
    /// The ellipsoid's semi-axes, shortest first, unit of the samples.
    pub semi_axes: V3,
    /// RMS of the departure of |raw| from its mean, as a fraction of that mean: what the
    /// uncalibrated field's norm varies by.
    pub residual_before: f64,
    /// RMS of the departure of |calibrated| from `field_strength`, as a fraction of it, over
    /// the inliers: the fit's fitness (0 = a perfect sphere).
    pub residual_after: f64,
    /// The same over every point, outliers included.
    pub residual_after_all: f64,
    /// Points used (finite).
    pub points: usize,
    /// Of those, the inliers (weight > 0 in the last round).
    pub inliers: usize,
}

impl EllipsoidFit {
    /// One raw sample calibrated.
    pub fn apply(&self, raw: V3) -> V3 {
        crate::apply(&self.soft_iron, self.offset, raw)
    }
}

/// Fits the ellipsoid of `points` (raw field samples; non-finite ones are skipped).
pub fn fit(points: &[V3], opts: &FitOptions) -> Result<EllipsoidFit, FitError> {
    let raw: Vec<V3> = points
        .iter()
        .copied()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    if raw.len() < opts.min_points.max(10) {
        return Err(FitError::TooFewPoints {
            got: raw.len(),
            need: opts.min_points.max(10),
        });
    }
    // Normalise: centred at the mean, unit RMS distance.
    let n = raw.len() as f64;
    let mut mean = [0.0; 3];
    for p in &raw {
        for k in 0..3 {
            mean[k] += p[k] / n;
        }
    }
    let scale = (raw
        .iter()
        .map(|p| {
            let d = [p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        })
        .sum::<f64>()
        / n)
        .sqrt();
    if !(scale.is_finite() && scale > 0.0) {
        return Err(FitError::NotAnEllipsoid("every sample is the same"));
    }
    let pts: Vec<Vector3<f64>> = raw
        .iter()
        .map(|p| {
            Vector3::new(
                (p[0] - mean[0]) / scale,
                (p[1] - mean[1]) / scale,
                (p[2] - mean[2]) / scale,
            )
        })
        .collect();

    let mut weights = vec![1.0; pts.len()];
    let mut shape = algebraic(&pts, &weights)?;
    for _ in 0..opts.reweight_rounds {
        reweight(&pts, &shape, opts, &mut weights);
        shape = algebraic(&pts, &weights)?;
    }
    for _ in 0..opts.reweight_rounds {
        reweight(&pts, &shape, opts, &mut weights);
        shape = refine(&pts, &weights, shape, opts.max_iterations);
    }
    reweight(&pts, &shape, opts, &mut weights);
    let (c, w) = shape;
    let eigen = SymmetricEigen::new(w);
    if eigen
        .eigenvalues
        .iter()
        .any(|&l| !(l.is_finite() && l > 0.0))
    {
        return Err(FitError::NotAnEllipsoid(
            "the refined shape is not positive definite",
        ));
    }
    // |W(p − c)| = 1 with p = (x − mean)/scale: W/scale maps raw − offset onto the unit sphere.
    let det = eigen.eigenvalues.iter().product::<f64>();
    let radius_norm = det.powf(-1.0 / 3.0);
    let field_strength = radius_norm * scale;
    let soft = w * radius_norm;
    let offset: V3 = std::array::from_fn(|k| mean[k] + scale * c[k]);
    let soft_iron: M3 = std::array::from_fn(|i| std::array::from_fn(|j| soft[(i, j)]));
    let mut semi: V3 = std::array::from_fn(|k| scale / eigen.eigenvalues[k]);
    semi.sort_by(f64::total_cmp);
    // No magnetometer's soft iron stretches one axis ten times another: such a shape is a fit
    // of too narrow a set of directions, not of a sensor.
    let ratio = semi[2] / semi[0];
    if ratio.is_nan() || ratio > MAX_AXIS_RATIO {
        return Err(FitError::NotAnEllipsoid(
            "its axes differ by more than a factor 10",
        ));
    }

    let norms: Vec<f64> = raw.iter().map(|p| norm(*p)).collect();
    let mean_norm = norms.iter().sum::<f64>() / n;
    let residual_before =
        (norms.iter().map(|r| (r - mean_norm).powi(2)).sum::<f64>() / n).sqrt() / mean_norm;
    let mut all = 0.0;
    let mut inl = 0.0;
    let mut inliers = 0usize;
    for (p, &wt) in raw.iter().zip(&weights) {
        let cal = crate::apply(&soft_iron, offset, *p);
        let r2 = (norm(cal) / field_strength - 1.0).powi(2);
        all += r2;
        if wt > 0.0 {
            inl += r2;
            inliers += 1;
        }
    }
    Ok(EllipsoidFit {
        offset,
        soft_iron,
        field_strength,
        semi_axes: semi,
        residual_before,
        residual_after: (inl / inliers.max(1) as f64).sqrt(),
        residual_after_all: (all / n).sqrt(),
        points: raw.len(),
        inliers,
    })
}

/// A shape in normalised coordinates: the centre `c` and the symmetric `W` with
/// `|W(p − c)| = 1` on the ellipsoid.
type Shape = (Vector3<f64>, Matrix3<f64>);

/// The weighted algebraic fit of `pᵀA p + 2bᵀp = 1`, as a [`Shape`].
fn algebraic(pts: &[Vector3<f64>], weights: &[f64]) -> Result<Shape, FitError> {
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    let mut atb = SVector::<f64, 9>::zeros();
    for (p, &w) in pts.iter().zip(weights) {
        if w <= 0.0 {
            continue;
        }
        let (x, y, z) = (p.x, p.y, p.z);
        let row = SVector::<f64, 9>::from([
            x * x,
            y * y,
            z * z,
            2.0 * x * y,
            2.0 * x * z,
            2.0 * y * z,
            2.0 * x,
            2.0 * y,
            2.0 * z,
        ]);
        ata += row * row.transpose() * w;
        atb += row * w;
    }
    let svd = ata.svd(true, true);
    let (lo, hi) = svd
        .singular_values
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    // Points on a plane or a line leave some quadric coefficient free: a system that singular
    // is no evidence of an ellipsoid (the normalisation makes a good one's ratio ≳ 1e-4).
    if !(hi > 0.0 && lo / hi > 1e-10) {
        return Err(FitError::NotAnEllipsoid(
            "the samples span too few directions to determine one",
        ));
    }
    let v = svd
        .solve(&atb, 0.0)
        .map_err(|_| FitError::NotAnEllipsoid("the least-squares system is singular"))?;
    let a = Matrix3::new(v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2]);
    let b = Vector3::new(v[6], v[7], v[8]);
    let a_inv = a
        .try_inverse()
        .ok_or(FitError::NotAnEllipsoid("the quadric has no centre"))?;
    let c = -(a_inv * b);
    let k = 1.0 + c.dot(&(a * c));
    if !(k.is_finite() && k > 0.0) {
        return Err(FitError::NotAnEllipsoid("the quadric is not closed"));
    }
    let q = a / k;
    let w = sqrt_spd(&q).ok_or(FitError::NotAnEllipsoid("the quadric is not an ellipsoid"))?;
    if !c.iter().all(|v| v.is_finite()) {
        return Err(FitError::NotAnEllipsoid("the centre is not finite"));
    }
    Ok((c, w))
}

/// The symmetric square root of a symmetric positive definite matrix, `None` if it is not.
fn sqrt_spd(q: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let e = SymmetricEigen::new(*q);
    if e.eigenvalues.iter().any(|&l| !(l.is_finite() && l > 0.0)) {
        return None;
    }
    let d = Matrix3::from_diagonal(&e.eigenvalues.map(f64::sqrt));
    Some(e.eigenvectors * d * e.eigenvectors.transpose())
}

/// The residual of one point: its distance from the unit sphere after `W(p − c)`.
fn residual(p: &Vector3<f64>, (c, w): &Shape) -> f64 {
    (w * (p - c)).norm() - 1.0
}

/// Huber weights from the residuals' robust σ, 0 beyond `reject_sigma`.
fn reweight(pts: &[Vector3<f64>], shape: &Shape, opts: &FitOptions, weights: &mut [f64]) {
    let r: Vec<f64> = pts.iter().map(|p| residual(p, shape)).collect();
    let mut abs: Vec<f64> = r.iter().map(|v| v.abs()).collect();
    let mid = abs.len() / 2;
    abs.select_nth_unstable_by(mid, f64::total_cmp);
    // 1.4826·MAD is σ for Gaussian residuals; the floor keeps noise-free data from dividing
    // by zero (a residual of 1e-9 of the field is no outlier).
    let sigma = (1.4826 * abs[mid]).max(1e-9);
    for (w, r) in weights.iter_mut().zip(&r) {
        let a = r.abs() / sigma;
        *w = if !a.is_finite() || a > opts.reject_sigma {
            0.0
        } else if a <= opts.huber_k {
            1.0
        } else {
            opts.huber_k / a
        };
    }
}

/// The six free entries of a symmetric `W`, in the order the refinement uses.
const SYM: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];

/// Weighted cost and, for the step, JᵀJ and Jᵀr over the nine parameters (c, W).
fn normal_equations(
    pts: &[Vector3<f64>],
    weights: &[f64],
    (c, w): &Shape,
) -> (f64, SMatrix<f64, 9, 9>, SVector<f64, 9>) {
    let mut jtj = SMatrix::<f64, 9, 9>::zeros();
    let mut jtr = SVector::<f64, 9>::zeros();
    let mut cost = 0.0;
    for (p, &wt) in pts.iter().zip(weights) {
        if wt <= 0.0 {
            continue;
        }
        let d = p - c;
        let u = w * d;
        let n = u.norm();
        if n < 1e-12 {
            continue;
        }
        let r = n - 1.0;
        let mut j = SVector::<f64, 9>::zeros();
        // ∂|u|/∂c = −(Wᵀu)/|u| = −(W u)/|u| (W symmetric).
        let dc = -(w * u) / n;
        j[0] = dc.x;
        j[1] = dc.y;
        j[2] = dc.z;
        for (k, &(a, b)) in SYM.iter().enumerate() {
            j[3 + k] = if a == b {
                u[a] * d[a] / n
            } else {
                (u[a] * d[b] + u[b] * d[a]) / n
            };
        }
        jtj += j * j.transpose() * wt;
        jtr += j * (r * wt);
        cost += wt * r * r;
    }
    (cost, jtj, jtr)
}

fn weighted_cost(pts: &[Vector3<f64>], weights: &[f64], shape: &Shape) -> f64 {
    pts.iter()
        .zip(weights)
        .filter(|(_, &w)| w > 0.0)
        .map(|(p, &w)| w * residual(p, shape).powi(2))
        .sum()
}

/// Levenberg–Marquardt on the geometric residuals from `start`.
fn refine(pts: &[Vector3<f64>], weights: &[f64], start: Shape, iterations: usize) -> Shape {
    let mut shape = start;
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let (cost, jtj, jtr) = normal_equations(pts, weights, &shape);
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for k in 0..9 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|ch| ch.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let (c, w) = shape;
            let mut w_new = w;
            for (k, &(a, b)) in SYM.iter().enumerate() {
                w_new[(a, b)] += step[3 + k];
                if a != b {
                    w_new[(b, a)] += step[3 + k];
                }
            }
            let candidate = (c + Vector3::new(step[0], step[1], step[2]), w_new);
            let new_cost = weighted_cost(pts, weights, &candidate);
            if new_cost.is_finite() && new_cost < cost {
                let converged = cost - new_cost <= 1e-15 * cost.max(1e-300);
                shape = candidate;
                lambda = (lambda * 0.3).max(1e-12);
                improved = !converged;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    shape
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::fibonacci_sphere;
    use crate::{mul, IDENTITY};
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A symmetric soft iron whose eigenvalues are 1 ± 15 % about rotated axes.
    fn soft_iron_15() -> M3 {
        let r = nalgebra::Rotation3::from_euler_angles(0.4, -0.7, 1.1).into_inner();
        let d = Matrix3::from_diagonal(&Vector3::new(0.85, 1.0, 1.15));
        let s = r * d * r.transpose();
        std::array::from_fn(|i| std::array::from_fn(|j| s[(i, j)]))
    }

    /// Distorted samples of a field of strength `b` at the directions `dirs`.
    fn distorted(dirs: &[V3], b: f64, s: &M3, o: V3, noise: f64, seed: u64) -> Vec<V3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise.max(1e-300)).unwrap();
        dirs.iter()
            .map(|d| {
                let m = mul(s, [d[0] * b, d[1] * b, d[2] * b]);
                std::array::from_fn(|k| {
                    m[k] + o[k] + if noise > 0.0 { n.sample(&mut rng) } else { 0.0 }
                })
            })
            .collect()
    }

    /// The soft-iron error: max |(W·S)/cbrt(det(W·S)) − I| entry (the scale, which the field
    /// strength takes, left out).
    fn soft_iron_error(w: &M3, s: &M3) -> f64 {
        let wm = Matrix3::from_fn(|i, j| w[i][j]);
        let sm = Matrix3::from_fn(|i, j| s[i][j]);
        let p = wm * sm;
        let p = p / p.determinant().cbrt();
        (p - Matrix3::identity()).abs().max()
    }

    #[test]
    fn recovers_a_hard_iron_of_30_percent_and_a_soft_iron_of_15_percent_within_1_percent() {
        // GIVEN a field of 50 µT, an offset of 30 % of it, a soft iron of ±15 %, noise 0.5 %.
        let s = soft_iron_15();
        let o = [9.0, -10.0, 8.0]; // |o| = 15.9 µT ≈ 0.32·50
        let pts = distorted(&fibonacci_sphere(4000), 50.0, &s, o, 0.25, 7);
        let f = fit(&pts, &FitOptions::default()).unwrap();
        let off_err = norm([f.offset[0] - o[0], f.offset[1] - o[1], f.offset[2] - o[2]]);
        assert!(off_err < 0.01 * 50.0, "offset error {off_err} µT: {f:?}");
        assert!(soft_iron_error(&f.soft_iron, &s) < 0.01, "{f:?}");
        assert!(f.residual_after < 0.01, "{f:?}");
        assert!(f.residual_before > 0.1, "{f:?}");
    }

    #[test]
    fn outliers_are_left_out() {
        // GIVEN 10 % of the samples thrown off by a disturbance of half the field.
        let s = soft_iron_15();
        let o = [3.0, 4.0, -5.0];
        let mut pts = distorted(
            &fibonacci_sphere(3000),
            1.0,
            &s,
            [o[0] * 0.1, o[1] * 0.1, o[2] * 0.1],
            0.002,
            3,
        );
        for p in pts.iter_mut().step_by(10) {
            p[0] += 0.5;
            p[2] -= 0.3;
        }
        let f = fit(&pts, &FitOptions::default()).unwrap();
        let off_err = norm([f.offset[0] - 0.3, f.offset[1] - 0.4, f.offset[2] + 0.5]);
        assert!(off_err < 0.01, "{off_err}: {f:?}");
        assert!(soft_iron_error(&f.soft_iron, &s) < 0.01);
        assert!(
            f.inliers < f.points && f.inliers > f.points * 8 / 10,
            "{f:?}"
        );
    }

    #[test]
    fn a_plane_of_samples_is_no_ellipsoid() {
        // A sensor turned about one axis only: the points lie on a circle.
        let pts: Vec<V3> = (0..500)
            .map(|i| {
                let a = i as f64 * 0.05;
                [a.cos(), a.sin(), 0.0]
            })
            .collect();
        assert!(matches!(
            fit(&pts, &FitOptions::default()),
            Err(FitError::NotAnEllipsoid(_))
        ));
    }

    #[test]
    fn too_few_or_non_finite_samples_are_refused() {
        let pts = vec![[f64::NAN, 0.0, 0.0]; 1000];
        assert!(matches!(
            fit(&pts, &FitOptions::default()),
            Err(FitError::TooFewPoints { got: 0, .. })
        ));
        assert!(fit(&[], &FitOptions::default()).is_err());
        let same = vec![[1.0, 2.0, 3.0]; 100];
        assert!(fit(&same, &FitOptions::default()).is_err());
        let huge = vec![[1e300, -1e300, 1e300]; 100];
        assert!(fit(&huge, &FitOptions::default()).is_err());
    }

    #[test]
    fn an_undistorted_sphere_gives_the_identity() {
        let pts = distorted(&fibonacci_sphere(1000), 1.0, &IDENTITY, [0.0; 3], 0.0, 1);
        let f = fit(&pts, &FitOptions::default()).unwrap();
        assert!(soft_iron_error(&f.soft_iron, &IDENTITY) < 1e-9);
        assert!((f.field_strength - 1.0).abs() < 1e-9);
        assert!(f.residual_after < 1e-9);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn any_offset_scale_and_unit_is_recovered_noise_free(
            ox in -2.0f64..2.0, oy in -2.0f64..2.0, oz in -2.0f64..2.0,
            unit in prop::sample::select(vec![1e-3, 1.0, 50.0, 1e4]),
            a in 0.7f64..1.3, b in 0.7f64..1.3,
        ) {
            // GIVEN any hard iron up to twice the field, axes ±30 %, in any unit.
            let s = [[a, 0.05, 0.0], [0.05, b, -0.03], [0.0, -0.03, 1.0]];
            let o = [ox * unit, oy * unit, oz * unit];
            let pts = distorted(&fibonacci_sphere(600), unit, &s, o, 0.0, 1);
            let f = fit(&pts, &FitOptions::default()).unwrap();
            for (got, want) in f.offset.iter().zip(o) {
                prop_assert!((got - want).abs() < 1e-6 * unit, "{f:?}");
            }
            prop_assert!(soft_iron_error(&f.soft_iron, &s) < 1e-6);
            // det W = 1, W symmetric.
            let w = Matrix3::from_fn(|i, j| f.soft_iron[i][j]);
            prop_assert!((w.determinant() - 1.0).abs() < 1e-9);
            prop_assert!((w - w.transpose()).abs().max() < 1e-12);
        }
    }
}
