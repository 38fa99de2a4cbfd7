//! Allan deviation of a sensor's output at rest, and the noise terms read off it (IEEE Std
//! 952-1997, annex C): the white-noise density (angle random walk for a gyro, velocity random
//! walk for an accelerometer), the bias instability and the rate random walk. `attitude tune`
//! prints them as filter parameters.
//!
//! The deviation is the overlapping estimator at octave-spaced cluster times τ = m·dt,
//! m = 1, 2, 4, …, kept while the series holds at least [`MIN_CLUSTERS`] independent clusters
//! of length τ (beyond that, one point is too uncertain to read anything off).
//!
//! ```
//! use fuser::allan::{allan_curve, fit_noise};
//! // A gyro axis at rest sampled at 100 Hz: its bias alone (no noise) has zero deviation…
//! let still = vec![0.01; 10_000];
//! let curve = allan_curve(&still, 0.01).unwrap();
//! assert!(curve.iter().all(|p| p.adev < 1e-12));
//! // …and σ²(τ₀) is half the mean square of consecutive differences: ±1 alternating gives 2.
//! let alternating: Vec<f64> = (0..1024).map(|k| if k % 2 == 0 { 1.0 } else { -1.0 }).collect();
//! let curve = allan_curve(&alternating, 0.01).unwrap();
//! assert!((curve[0].adev - 2f64.sqrt()).abs() < 1e-9);
//! // It is no white noise (no −1/2 stretch), so no density can be read off it.
//! assert!(fit_noise(&curve).is_err());
//! ```

use serde::Serialize;

/// Fewest independent (non-overlapping) clusters a point of the curve is computed from. With
/// 9 the relative uncertainty of one point is at most about 1/√(2·(9−1)) = 25 % (IEEE 952,
/// eq. C.2); the overlapping estimator does better.
pub const MIN_CLUSTERS: usize = 9;

/// √(2·ln 2 / π): the Allan deviation of flicker (1/f) rate noise of bias instability B is
/// this times B, flat in τ (IEEE 952, C.1.3).
pub const BIAS_INSTABILITY_FACTOR: f64 = 0.664_282_006_2;

/// How far (in log-log slope) a stretch of the curve may be from the ideal −1/2 or +1/2 and
/// still be read as white noise or rate random walk.
pub const SLOPE_TOLERANCE: f64 = 0.1;

/// A minimum counts only this far above the white-noise line (beyond the scatter of points).
const MIN_ABOVE_WHITE: f64 = 1.2;

/// A flat end of the curve (no rise after the minimum) is taken as the bias-instability floor
/// only where the curve has left the white-noise line by at least this factor (white noise then is at most a quarter of the variance
/// there, so B is overestimated by at most 15 %): a curve still near its −1/2 line has no
/// floor yet.
const FLOOR_ABOVE_WHITE: f64 = 2.0;

/// Fewest clusters of a point that may be the curve's minimum (its scatter about ±17 %).
const ANCHOR_CLUSTERS: usize = 2 * MIN_CLUSTERS;

/// Points within this factor of the minimum, next to it, form the flat stretch the floor is
/// fitted to: wide enough to hold the scatter of the long-τ points (one point from 9
/// clusters is ±25 %), narrow enough to leave out the slopes on either side.
const FLAT_BAND: f64 = 1.4;

/// A rise after the minimum (and a rate-random-walk stretch) must reach at least this factor
/// above it, so that the noisy last points of a flat curve are not taken for one.
const WALK_ABOVE_FLOOR: f64 = 1.3;

/// One point of an Allan deviation curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AllanPoint {
    /// Cluster time τ, s.
    pub tau_s: f64,
    /// Overlapping Allan deviation σ(τ), in the series' unit (rad/s, m/s²).
    pub adev: f64,
    /// Independent clusters of length τ in the series (n/m): the point's uncertainty is
    /// about 1/√(2·(clusters − 1)) of its value.
    pub clusters: usize,
}

/// What the series cannot give.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AllanError {
    /// The sample interval is not a positive, finite number.
    #[error("the sample interval {dt_s} s is not a positive number")]
    BadInterval {
        /// The interval given, s.
        dt_s: f64,
    },
    /// Too few samples for a curve that anything can be read off.
    #[error(
        "{samples} samples give only {points} Allan points (τ up to {longest_tau_s:.3} s); at \
         least {needed_samples} samples are needed"
    )]
    TooShort {
        /// Samples in the series.
        samples: usize,
        /// Points of the curve they give.
        points: usize,
        /// The longest τ they give, s.
        longest_tau_s: f64,
        /// Samples needed for [`MIN_POINTS`] points.
        needed_samples: usize,
    },
    /// A value is NaN or infinite.
    #[error("sample {index} is not a finite number")]
    NonFinite {
        /// Index of the first bad sample.
        index: usize,
    },
    /// No stretch of the curve falls with slope −1/2: no white noise to read a density off
    /// (a quantised, heavily filtered or not-at-rest signal).
    #[error(
        "the Allan deviation never falls with slope −1/2 (white noise): the signal is not a \
         sensor at rest, or it is quantised or filtered beyond reading"
    )]
    NoWhiteNoise,
}

/// Fewest points of a curve [`fit_noise`] reads.
pub const MIN_POINTS: usize = 4;

/// Octave-spaced cluster sizes m = 1, 2, 4, … for a series of `n` samples, each leaving at
/// least [`MIN_CLUSTERS`] independent clusters.
pub fn octave_cluster_sizes(n: usize) -> Vec<usize> {
    std::iter::successors(Some(1usize), |m| m.checked_mul(2))
        .take_while(|&m| n / m >= MIN_CLUSTERS)
        .collect()
}

/// Overlapping Allan deviation of `series` (one value per sample interval `dt_s`) at each
/// cluster size of `cluster_sizes` (in samples; sizes above n/2 are skipped).
///
/// σ²(τ) = Σₖ (θₖ₊₂ₘ − 2θₖ₊ₘ + θₖ)² / (2τ²(n − 2m + 1)), θ the running integral of the
/// series (its mean removed first, so that a large bias such as gravity costs no precision).
pub fn overlapping_adev(
    series: &[f64],
    dt_s: f64,
    cluster_sizes: &[usize],
) -> Result<Vec<AllanPoint>, AllanError> {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(AllanError::BadInterval { dt_s });
    }
    if let Some(index) = series.iter().position(|v| !v.is_finite()) {
        return Err(AllanError::NonFinite { index });
    }
    let n = series.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let mean = series.iter().sum::<f64>() / n as f64;
    // θ in units of "value × samples"; dt enters once, in τ.
    let mut theta = Vec::with_capacity(n + 1);
    theta.push(0.0);
    let mut acc = 0.0;
    for v in series {
        acc += v - mean;
        theta.push(acc);
    }
    let mut out = Vec::with_capacity(cluster_sizes.len());
    for &m in cluster_sizes {
        if m == 0 || 2 * m > n {
            continue;
        }
        let terms = n - 2 * m + 1;
        let sum: f64 = (0..terms)
            .map(|k| {
                let d = theta[k + 2 * m] - 2.0 * theta[k + m] + theta[k];
                d * d
            })
            .sum();
        // θ differences are in value·samples: divide by m² (not τ²) for the variance.
        let avar = sum / (2.0 * (m * m) as f64 * terms as f64);
        out.push(AllanPoint {
            tau_s: m as f64 * dt_s,
            adev: avar.sqrt(),
            clusters: n / m,
        });
    }
    Ok(out)
}

/// The octave-spaced overlapping Allan deviation of `series` sampled every `dt_s`; an error
/// when it has fewer than [`MIN_POINTS`] points.
pub fn allan_curve(series: &[f64], dt_s: f64) -> Result<Vec<AllanPoint>, AllanError> {
    let curve = overlapping_adev(series, dt_s, &octave_cluster_sizes(series.len()))?;
    if curve.len() < MIN_POINTS {
        return Err(AllanError::TooShort {
            samples: series.len(),
            points: curve.len(),
            longest_tau_s: curve.last().map_or(0.0, |p| p.tau_s),
            needed_samples: MIN_CLUSTERS << (MIN_POINTS - 1),
        });
    }
    Ok(curve)
}

/// A straight line on the log-log curve, σ(τ) = value·(τ/τ_ref)^slope, fitted over a stretch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FittedLine {
    /// The noise coefficient the line stands for, in its unit (see the field using it).
    pub value: f64,
    /// Log-log slope: −1/2 (white noise), 0 (floor) or +1/2 (rate random walk).
    pub slope: f64,
    /// Shortest τ of the stretch the line was fitted to, s.
    pub tau_from_s: f64,
    /// Longest τ of the stretch, s.
    pub tau_to_s: f64,
}

impl FittedLine {
    /// The line's Allan deviation at `tau_s`.
    pub fn adev_at(&self, tau_s: f64) -> f64 {
        match self.slope {
            s if s < 0.0 => self.value / tau_s.sqrt(),
            s if s > 0.0 => self.value * (tau_s / 3.0).sqrt(),
            _ => self.value * BIAS_INSTABILITY_FACTOR,
        }
    }
}

/// The noise terms of one sensor axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseFit {
    /// White-noise density N (unit/√Hz: rad/s/√Hz for a gyro, the angle random walk; m/s²/√Hz
    /// for an accelerometer, the velocity random walk): the −1/2 line read at τ = 1 s, fitted
    /// to the longest −1/2 stretch (with the floor's share taken out where there is one).
    pub white: FittedLine,
    /// Bias instability B (unit of the series): the floor / 0.664, the floor being the mean
    /// (in log) of the flat stretch around the curve's minimum, white noise taken out; only where the curve rises
    /// clearly after the minimum, or levels off into a flat end at least twice above the
    /// white line (`None`: not reached, the recording is too short). The τ span is the flat
    /// stretch's.
    pub bias_instability: Option<FittedLine>,
    /// Rate random walk K (unit·/√s, e.g. rad/s/√s): the +1/2 line read at τ = 3 s, where the
    /// curve rises after its minimum (`None`: not visible in this recording).
    pub rate_random_walk: Option<FittedLine>,
}

/// Log-log slope of each segment between consecutive points.
fn segment_slopes(curve: &[AllanPoint]) -> Vec<f64> {
    curve
        .windows(2)
        .map(|w| (w[1].adev / w[0].adev).ln() / (w[1].tau_s / w[0].tau_s).ln())
        .collect()
}

/// The longest run of consecutive segments (from index `from`) whose slope lies within
/// [`SLOPE_TOLERANCE`] of `target`, as a range of point indices (the earliest of equal runs).
fn longest_run(
    slopes: &[f64],
    from: usize,
    target: f64,
) -> Option<std::ops::RangeInclusive<usize>> {
    let mut best: Option<(usize, usize)> = None;
    let mut start = None;
    for i in from..=slopes.len() {
        let ok = i < slopes.len() && (slopes[i] - target).abs() <= SLOPE_TOLERANCE;
        match (ok, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                if best.is_none_or(|(bs, be)| i - s > be - bs) {
                    best = Some((s, i));
                }
                start = None;
            }
            _ => {}
        }
    }
    // Segments s..e−1 join points s..=e.
    best.map(|(s, e)| s..=e)
}

/// Fits a line of fixed `slope` (±1/2) through the points of `run` (least squares in log-log,
/// every point weighted alike) and returns its coefficient: σ at τ = 1 s for −1/2, σ at τ = 3 s
/// for +1/2 (IEEE 952's reading points for N and K).
fn fixed_slope_line(
    curve: &[AllanPoint],
    run: std::ops::RangeInclusive<usize>,
    slope: f64,
) -> FittedLine {
    let points = &curve[run];
    let tau_ref = if slope < 0.0 { 1.0 } else { 3.0 };
    let mean_log = points
        .iter()
        .map(|p| p.adev.ln() - slope * (p.tau_s / tau_ref).ln())
        .sum::<f64>()
        / points.len() as f64;
    FittedLine {
        value: mean_log.exp(),
        slope,
        tau_from_s: points[0].tau_s,
        tau_to_s: points[points.len() - 1].tau_s,
    }
}

/// Reads the noise terms off an Allan deviation curve (as from [`allan_curve`]).
pub fn fit_noise(curve: &[AllanPoint]) -> Result<NoiseFit, AllanError> {
    if curve.len() < MIN_POINTS {
        return Err(AllanError::TooShort {
            samples: curve.first().map_or(0, |p| p.clusters),
            points: curve.len(),
            longest_tau_s: curve.last().map_or(0.0, |p| p.tau_s),
            needed_samples: MIN_CLUSTERS << (MIN_POINTS - 1),
        });
    }
    if curve.iter().any(|p| !(p.adev > 0.0 && p.adev.is_finite())) {
        return Err(AllanError::NoWhiteNoise);
    }
    let slopes = segment_slopes(curve);
    let white_run = longest_run(&slopes, 0, -0.5).ok_or(AllanError::NoWhiteNoise)?;
    let white_end = *white_run.end();
    let white = fixed_slope_line(curve, white_run.clone(), -0.5);

    // The minimum is sought among the points of at least ANCHOR_CLUSTERS clusters: the last,
    // most scattered points may join the flat stretch below, but not decide where it is.
    let (i_min, p_min) = curve
        .iter()
        .enumerate()
        .skip(white_end)
        .filter(|(_, p)| p.clusters >= ANCHOR_CLUSTERS)
        .min_by(|a, b| a.1.adev.total_cmp(&b.1.adev))
        .map(|(i, p)| (i, *p))
        .unwrap_or((white_end, curve[white_end]));
    // The flat stretch: the points next to the minimum (either side, contiguous) within
    // FLAT_BAND of it, and before it only those well off the white line. The floor is their
    // mean (in log), each with the white noise's share N²/τ taken out of its variance: not
    // the lowest point, which lies below the curve as the lowest of scattered points does.
    let in_band = |p: &AllanPoint| p.adev <= FLAT_BAND * p_min.adev;
    let first = (white_end..i_min)
        .rev()
        .take_while(|&i| {
            let p = &curve[i];
            in_band(p) && p.adev >= FLOOR_ABOVE_WHITE * white.adev_at(p.tau_s)
        })
        .last()
        .unwrap_or(i_min);
    let last = (i_min + 1..curve.len())
        .take_while(|&i| in_band(&curve[i]))
        .last()
        .unwrap_or(i_min);
    let flat = &curve[first..=last];
    let floors: Vec<f64> = flat
        .iter()
        .map(|p| p.adev * p.adev - white.adev_at(p.tau_s).powi(2))
        .filter(|&v| v > 0.0)
        .map(f64::sqrt)
        .collect();
    // A minimum is one where the curve rises clearly after it, or levels off into a flat
    // stretch well above the white line (a flat end); either way off the white line beyond
    // the scatter of points.
    let above_white = p_min.adev / white.adev_at(p_min.tau_s);
    let rises = curve[i_min..]
        .iter()
        .any(|p| p.adev >= WALK_ABOVE_FLOOR * p_min.adev);
    let floor_reached = !floors.is_empty()
        && above_white >= MIN_ABOVE_WHITE
        && (rises || (flat.len() >= 2 && above_white >= FLOOR_ABOVE_WHITE));
    let bias_instability = floor_reached.then(|| {
        let floor = (floors.iter().map(|v| v.ln()).sum::<f64>() / floors.len() as f64).exp();
        FittedLine {
            value: floor / BIAS_INSTABILITY_FACTOR,
            slope: 0.0,
            tau_from_s: flat[0].tau_s,
            tau_to_s: flat[flat.len() - 1].tau_s,
        }
    });

    // With a floor, the white line is fitted again with the floor's share taken out of each
    // point's variance: near the floor's corner the points lie above the −1/2 line.
    let white = match bias_instability {
        Some(b) => {
            let f2 = (b.value * BIAS_INSTABILITY_FACTOR).powi(2);
            let run = &curve[white_run.clone()];
            let cleaned: Vec<AllanPoint> = run
                .iter()
                .filter(|p| p.adev * p.adev > 2.0 * f2)
                .map(|p| AllanPoint {
                    adev: (p.adev * p.adev - f2).sqrt(),
                    ..*p
                })
                .collect();
            if cleaned.is_empty() {
                white
            } else {
                fixed_slope_line(&cleaned, 0..=cleaned.len() - 1, -0.5)
            }
        }
        None => white,
    };

    // A walk is two octaves of +1/2 slope, or one that ends twice above the minimum: a single
    // rising segment between the last, scattered points is not one.
    let rate_random_walk = longest_run(&slopes, i_min, 0.5)
        .filter(|run| {
            let end = curve[*run.end()].adev;
            end >= WALK_ABOVE_FLOOR * p_min.adev
                && (run.clone().count() >= 3 || end >= 2.0 * p_min.adev)
        })
        .map(|run| fixed_slope_line(curve, run, 0.5));

    Ok(NoiseFit {
        white,
        bias_instability,
        rate_random_walk,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    const DT: f64 = 0.01;

    fn normals(seed: u64, n: usize) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
    }

    /// White rate noise of density `n_density` (unit/√Hz): per-sample std N/√dt.
    fn white(seed: u64, n: usize, n_density: f64) -> Vec<f64> {
        let s = n_density / DT.sqrt();
        normals(seed, n).into_iter().map(|w| s * w).collect()
    }

    /// A random walk of the rate with coefficient `k` (unit/√s): steps of std K·√dt.
    fn random_walk(seed: u64, n: usize, k: f64) -> Vec<f64> {
        let step = k * DT.sqrt();
        let mut x = 0.0;
        normals(seed, n)
            .into_iter()
            .map(|w| {
                x += step * w;
                x
            })
            .collect()
    }

    /// Flicker-like noise of bias instability `b`: a sum of first-order Gauss–Markov
    /// processes, one per half decade of correlation time from 0.1 s to 10⁵ s, each of
    /// variance B²·ln(r)/π (r = √10): between, their sum has the two-sided 1/f spectrum
    /// B²/(2πf) of IEEE 952 (a process of variance q and time constant T has 2qT/(1+(2πfT)²),
    /// and Σ over log-spaced T → q/(2f·ln r)).
    fn flicker(seed: u64, n: usize, b: f64) -> Vec<f64> {
        let ratio = 10f64.sqrt();
        let var = b * b * ratio.ln() / std::f64::consts::PI;
        let taus: Vec<f64> = (0..=12).map(|j| 0.1 * ratio.powi(j)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut x: Vec<f64> = taus
            .iter()
            .map(|_| {
                let w: f64 = StandardNormal.sample(&mut rng);
                var.sqrt() * w
            })
            .collect();
        let a: Vec<f64> = taus.iter().map(|t| (-DT / t).exp()).collect();
        (0..n)
            .map(|_| {
                let mut sum = 0.0;
                for (xi, ai) in x.iter_mut().zip(&a) {
                    let w: f64 = StandardNormal.sample(&mut rng);
                    *xi = ai * *xi + (var * (1.0 - ai * ai)).sqrt() * w;
                    sum += *xi;
                }
                sum
            })
            .collect()
    }

    fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
        a.iter().zip(b).map(|(x, y)| x + y).collect()
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b
    }

    #[test]
    fn white_noise_of_density_n_has_deviation_n_over_root_tau_at_every_octave() {
        let n_density = 2e-3;
        let curve = allan_curve(&white(1, 400_000, n_density), DT).unwrap();
        for p in &curve {
            let expected = n_density / p.tau_s.sqrt();
            // Tolerance: three times the point's own uncertainty, at least 3 %.
            let tol = (3.0 / (2.0 * (p.clusters as f64 - 1.0)).sqrt()).max(0.03);
            assert!(rel(p.adev, expected) < tol, "{p:?} vs {expected}");
        }
        // The short-τ points, from many clusters, are within 1 %.
        assert!(rel(curve[0].adev, n_density / DT.sqrt()) < 0.01);
    }

    #[test]
    fn a_random_walk_of_k_has_deviation_k_root_tau_over_3() {
        let k = 1e-4;
        let curve = allan_curve(&random_walk(2, 400_000, k), DT).unwrap();
        // Beyond a few samples (the discrete walk's own correction is (1 − 1/(2m²))…) and
        // while clusters are plenty.
        for p in curve.iter().filter(|p| p.tau_s >= 0.08 && p.clusters >= 64) {
            let expected = k * (p.tau_s / 3.0).sqrt();
            assert!(rel(p.adev, expected) < 0.15, "{p:?} vs {expected}");
        }
    }

    #[test]
    fn cluster_sizes_are_octaves_that_leave_enough_clusters() {
        assert_eq!(octave_cluster_sizes(100), vec![1, 2, 4, 8]);
        assert_eq!(octave_cluster_sizes(8), Vec::<usize>::new());
        assert!(octave_cluster_sizes(1 << 20)
            .iter()
            .all(|&m| (1usize << 20) / m >= MIN_CLUSTERS));
    }

    #[test]
    fn a_constant_bias_of_any_size_has_zero_deviation() {
        let curve = allan_curve(&vec![9.80665; 50_000], DT).unwrap();
        assert!(curve.iter().all(|p| p.adev < 1e-12), "{curve:?}");
    }

    #[test]
    fn the_white_density_is_read_at_one_second_on_the_fitted_line() {
        let n_density = 5e-3;
        let fit = fit_noise(&allan_curve(&white(3, 200_000, n_density), DT).unwrap()).unwrap();
        assert!(rel(fit.white.value, n_density) < 0.02, "{fit:?}");
        assert_eq!(fit.white.slope, -0.5);
        assert!(fit.white.tau_from_s <= 2.0 * DT);
        // Pure white noise has no floor and no walk.
        assert_eq!(fit.bias_instability, None, "{fit:?}");
        assert_eq!(fit.rate_random_walk, None, "{fit:?}");
    }

    #[test]
    fn white_noise_and_a_walk_give_both_coefficients_and_a_minimum_between() {
        // GIVEN white noise N = 1e-3 and a rate random walk K = 1e-4: the lines cross at
        // τ = √3·N/K ≈ 17 s.
        let (n_density, k) = (1e-3, 1e-4);
        let n = 720_000; // 2 h at 100 Hz
        let series = add(&white(4, n, n_density), &random_walk(5, n, k));
        // WHEN the curve is read
        let fit = fit_noise(&allan_curve(&series, DT).unwrap()).unwrap();
        // THEN both coefficients come back, and the minimum lies between the two lines.
        assert!(rel(fit.white.value, n_density) < 0.05, "{fit:?}");
        let walk = fit.rate_random_walk.expect("the walk is visible");
        assert!(rel(walk.value, k) < 0.25, "{fit:?}");
        let floor = fit.bias_instability.expect("a minimum");
        assert!(floor.tau_from_s > 4.0 && floor.tau_from_s < 80.0, "{fit:?}");
    }

    #[test]
    fn flicker_noise_gives_the_bias_instability_through_the_0_664_factor() {
        // GIVEN white noise N = 1e-3 and flicker noise of bias instability B = 1e-3 (floor
        // 0.664e-3, crossing the white line at τ ≈ 2.3 s), 40 min at 100 Hz.
        let (n_density, b) = (1e-3, 1e-3);
        let n = 240_000;
        let series = add(&white(6, n, n_density), &flicker(7, n, b));
        let fit = fit_noise(&allan_curve(&series, DT).unwrap()).unwrap();
        assert!(rel(fit.white.value, n_density) < 0.10, "{fit:?}");
        let floor = fit.bias_instability.expect("the floor is reached");
        assert!(rel(floor.value, b) < 0.25, "{fit:?}");
    }

    #[test]
    fn a_curve_still_on_its_white_line_has_no_bias_instability_yet() {
        // The same noise, 20 s only: the floor (from τ ≈ 10 s) is beyond τ_max = n/9.
        let series = add(&white(8, 2_000, 1e-3), &flicker(9, 2_000, 1e-3));
        let fit = fit_noise(&allan_curve(&series, DT).unwrap()).unwrap();
        assert_eq!(fit.bias_instability, None, "{fit:?}");
    }

    #[test]
    fn too_few_samples_and_bad_input_are_errors_not_panics() {
        assert!(matches!(
            allan_curve(&[0.0; 20], DT),
            Err(AllanError::TooShort {
                needed_samples: 72,
                ..
            })
        ));
        assert!(matches!(
            allan_curve(&[0.0, f64::NAN, 0.0], DT),
            Err(AllanError::NonFinite { index: 1 })
        ));
        assert!(matches!(
            allan_curve(&[0.0; 100], 0.0),
            Err(AllanError::BadInterval { .. })
        ));
        assert!(fit_noise(&[]).unwrap_err().to_string().contains("samples"));
        let flat = allan_curve(&vec![1.0; 1000], DT).unwrap();
        assert_eq!(fit_noise(&flat), Err(AllanError::NoWhiteNoise));
    }
}
