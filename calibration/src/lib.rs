//! Sensor calibration from a recording: what `attitude calibrate` computes.
//!
//! - [`ellipsoid`]: the magnetometer's hard iron (an offset) and soft iron (a symmetric 3×3
//!   matrix) by a robust ellipsoid fit: an algebraic least-squares fit, iteratively reweighted
//!   (Huber) against outliers, then refined by Levenberg–Marquardt on the geometric residual.
//! - [`coverage`]: how much of the sphere of directions a set of field (or gravity) directions
//!   covers, so that a recording that did not turn the sensor through every orientation is
//!   refused before its fit is trusted.
//! - [`six_position`]: the accelerometer's bias, scale and (where the poses determine it)
//!   misalignment, and the gyro's bias, from static poses (the six-position test or more).
//!
//! No I/O: the caller reads the samples and prints or writes what these return.
//!
//! ```
//! use calibration::ellipsoid::{fit, FitOptions};
//! // Points on a sphere of radius 50 around (10, -5, 3), as a magnetometer turned through
//! // every orientation reads a field of 50 µT with a hard iron of (10, -5, 3) µT.
//! let points: Vec<[f64; 3]> = calibration::coverage::fibonacci_sphere(500)
//!     .into_iter()
//!     .map(|d| [10.0 + 50.0 * d[0], -5.0 + 50.0 * d[1], 3.0 + 50.0 * d[2]])
//!     .collect();
//! let f = fit(&points, &FitOptions::default()).unwrap();
//! assert!((f.offset[0] - 10.0).abs() < 1e-6 && (f.field_strength - 50.0).abs() < 1e-6);
//! ```

pub mod coverage;
pub mod ellipsoid;
pub mod six_position;

/// A 3-vector.
pub type V3 = [f64; 3];
/// A 3×3 matrix, row-major.
pub type M3 = [[f64; 3]; 3];

/// The identity matrix.
pub const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// `m·v`.
pub fn mul(m: &M3, v: V3) -> V3 {
    std::array::from_fn(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

/// `m·(v − offset)`: a calibration applied to one raw sample.
pub fn apply(m: &M3, offset: V3, v: V3) -> V3 {
    mul(m, [v[0] - offset[0], v[1] - offset[1], v[2] - offset[2]])
}

/// The Euclidean norm.
pub fn norm(v: V3) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
