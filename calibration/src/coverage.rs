//! The coverage of the sphere of directions: the fraction of equal-area cells of the unit sphere
//! that a set of directions visits.
//!
//! An ellipsoid fit is determined only by points spread over the ellipsoid: a recording that
//! turned the vehicle through a cone of directions fits a family of ellipsoids equally well,
//! and its offset is a guess. The cells are the Voronoi cells of a Fibonacci lattice (near
//! equal area, no pole crowding); a cell counts as covered once [`MIN_PER_CELL`] directions fall
//! in it, so one stray sample does not cover a cell alone.
//!
//! ```
//! use calibration::coverage::{coverage, fibonacci_sphere};
//! let everywhere = fibonacci_sphere(5000);
//! assert!(coverage(&everywhere).fraction > 0.99);
//! // Only the upper hemisphere: about half.
//! let upper: Vec<_> = everywhere.into_iter().filter(|d| d[2] > 0.0).collect();
//! let half = coverage(&upper).fraction;
//! assert!((0.45..=0.6).contains(&half), "{half}");
//! ```

use crate::{norm, V3};

/// Cells of the sphere: 100 cells of 4.1 % of a hemisphere each (about 23° across).
pub const CELLS: usize = 100;

/// Directions a cell needs to count as covered.
pub const MIN_PER_CELL: usize = 2;

/// `n` directions spread evenly over the unit sphere (a Fibonacci lattice).
pub fn fibonacci_sphere(n: usize) -> Vec<V3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

/// What [`coverage`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// Fraction of the cells covered, 0 to 1.
    pub fraction: f64,
    /// Cells covered, of [`CELLS`].
    pub cells_covered: usize,
    /// The angle between the mean direction and the direction farthest from it, rad: the
    /// half-angle of the smallest cone about the mean that holds every direction (π when the
    /// directions surround the origin).
    pub cone_half_angle_rad: f64,
}

/// The coverage of `directions` (any length but zero; zero-length and non-finite vectors are
/// skipped).
pub fn coverage(directions: &[V3]) -> Coverage {
    let cells = fibonacci_sphere(CELLS);
    let mut counts = [0usize; CELLS];
    let mut sum = [0.0; 3];
    let mut units = Vec::with_capacity(directions.len());
    for d in directions {
        let n = norm(*d);
        if !(n.is_finite() && n > 0.0) {
            continue;
        }
        let u = [d[0] / n, d[1] / n, d[2] / n];
        let nearest = cells
            .iter()
            .enumerate()
            .map(|(i, c)| (i, c[0] * u[0] + c[1] * u[1] + c[2] * u[2]))
            .fold(
                (0, f64::NEG_INFINITY),
                |best, x| if x.1 > best.1 { x } else { best },
            )
            .0;
        counts[nearest] += 1;
        for k in 0..3 {
            sum[k] += u[k];
        }
        units.push(u);
    }
    let covered = counts.iter().filter(|&&c| c >= MIN_PER_CELL).count();
    let mean_norm = norm(sum);
    let cone = if mean_norm < 1e-9 * units.len().max(1) as f64 {
        std::f64::consts::PI
    } else {
        let m = [sum[0] / mean_norm, sum[1] / mean_norm, sum[2] / mean_norm];
        units
            .iter()
            .map(|u| {
                (u[0] * m[0] + u[1] * m[1] + u[2] * m[2])
                    .clamp(-1.0, 1.0)
                    .acos()
            })
            .fold(0.0, f64::max)
    };
    Coverage {
        fraction: covered as f64 / CELLS as f64,
        cells_covered: covered,
        cone_half_angle_rad: cone,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cone(half_angle_deg: f64, n: usize) -> Vec<V3> {
        let c = half_angle_deg.to_radians().cos();
        fibonacci_sphere(n)
            .into_iter()
            .filter(|d| d[2] >= c)
            .collect()
    }

    #[test]
    fn a_90_degree_cone_covers_about_a_seventh_of_the_sphere() {
        // The cap of half-angle 45° is (1 − cos 45°)/2 = 14.6 % of the sphere.
        let c = coverage(&cone(45.0, 20_000));
        assert!((0.10..=0.22).contains(&c.fraction), "{c:?}");
        assert!(
            (c.cone_half_angle_rad.to_degrees() - 45.0).abs() < 1.0,
            "{c:?}"
        );
    }

    #[test]
    fn the_whole_sphere_is_covered_and_has_no_cone() {
        let c = coverage(&fibonacci_sphere(2000));
        assert_eq!(c.cells_covered, CELLS);
        assert!(c.cone_half_angle_rad > 3.0);
    }

    #[test]
    fn nothing_covers_nothing_and_bad_vectors_are_skipped() {
        assert_eq!(coverage(&[]).fraction, 0.0);
        let c = coverage(&[[f64::NAN, 0.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0]]);
        assert_eq!(c.cells_covered, 0, "one direction is below MIN_PER_CELL");
    }

    #[test]
    fn the_length_of_a_direction_does_not_matter() {
        let d = fibonacci_sphere(3000);
        let scaled: Vec<V3> = d
            .iter()
            .map(|v| [v[0] * 64.0, v[1] * 64.0, v[2] * 64.0])
            .collect();
        assert_eq!(coverage(&d), coverage(&scaled));
    }
}
