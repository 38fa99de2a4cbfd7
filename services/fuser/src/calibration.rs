//! The sensor calibration the fuser applies to every sample before its filter sees it
//! (`[fuser.calibration]`, what `attitude calibrate mag|imu` prints and writes).
//!
//! The reader publishes and the logger records the raw values; the calibration is part of the
//! filter's configuration, recorded with it in the `fuser` metadata, so that `verify` and
//! `fuse` apply exactly the same numbers to exactly the same raw samples and reproduce the live
//! estimates bit for bit. An identity calibration (the default) is not applied at all, so the
//! samples reach the filter as they were (not even a −0.0 turned into +0.0).
//!
//! ```
//! use fuser::calibration::SensorCalibration;
//! let mut c = SensorCalibration::default();
//! c.mag_offset = [10.0, 0.0, 0.0];
//! c.validate().unwrap();
//! assert_eq!(c.mag([12.0, 1.0, 0.0]), [2.0, 1.0, 0.0]);
//! ```

use crate::params::ParamError;
use serde::{Deserialize, Serialize};
use shared::frames::V3;

/// A 3×3 matrix, row-major.
pub type M3 = [[f64; 3]; 3];

const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// `[fuser.calibration]`: `mag = mag_soft_iron·(raw − mag_offset)`,
/// `acc = acc_matrix·(raw − acc_bias)`, `gyro = raw − gyro_bias`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorCalibration {
    /// Magnetometer hard iron (offset), in the unit of the samples (µT, a.u., …). Default
    /// [0, 0, 0]. Valid: finite, each |value| ≤ 1e6.
    pub mag_offset: V3,
    /// Magnetometer soft-iron correction, row-major 3×3, applied after the offset. Default the
    /// identity. Valid: finite, symmetric within 1e-6, eigenvalues from 0.2 to 5.
    pub mag_soft_iron: M3,
    /// Accelerometer bias, m/s². Default [0, 0, 0]. Valid: finite, each |value| ≤ 5.
    pub acc_bias: V3,
    /// Accelerometer scale and misalignment correction, row-major 3×3, applied after the bias.
    /// Default the identity. Valid: finite, each diagonal entry from 0.5 to 2, each other
    /// |entry| ≤ 0.2.
    pub acc_matrix: M3,
    /// Gyro bias, rad/s. Default [0, 0, 0]. Valid: finite, each |value| ≤ 0.5 (29 °/s).
    pub gyro_bias: V3,
}

impl Default for SensorCalibration {
    fn default() -> Self {
        Self {
            mag_offset: [0.0; 3],
            mag_soft_iron: IDENTITY,
            acc_bias: [0.0; 3],
            acc_matrix: IDENTITY,
            gyro_bias: [0.0; 3],
        }
    }
}

fn bad(key: &'static str, value: f64, requirement: &'static str) -> ParamError {
    ParamError {
        key,
        value,
        requirement,
    }
}

fn within(
    key: &'static str,
    v: &[f64],
    limit: f64,
    requirement: &'static str,
) -> Result<(), ParamError> {
    match v.iter().find(|x| !(x.is_finite() && x.abs() <= limit)) {
        Some(&x) => Err(bad(key, x, requirement)),
        None => Ok(()),
    }
}

impl SensorCalibration {
    /// Checks every value's range; the message names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        within(
            "calibration.mag_offset",
            &self.mag_offset,
            1e6,
            "must be finite, each |value| ≤ 1e6",
        )?;
        let m = &self.mag_soft_iron;
        within(
            "calibration.mag_soft_iron",
            m.as_flattened(),
            5.0,
            "must be finite, each |entry| ≤ 5",
        )?;
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            if (m[i][j] - m[j][i]).abs() > 1e-6 {
                return Err(bad(
                    "calibration.mag_soft_iron",
                    m[i][j] - m[j][i],
                    "must be symmetric (entry [i][j] = [j][i] within 1e-6)",
                ));
            }
        }
        let mm = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
        let eig = mm.symmetric_eigenvalues();
        if let Some(&l) = eig.iter().find(|l| !(0.2..=5.0).contains(*l)) {
            return Err(bad(
                "calibration.mag_soft_iron",
                l,
                "must have eigenvalues from 0.2 to 5 (an eigenvalue is out)",
            ));
        }
        within(
            "calibration.acc_bias",
            &self.acc_bias,
            5.0,
            "must be finite, each |value| ≤ 5 m/s²",
        )?;
        for (i, row) in self.acc_matrix.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let ok = if i == j {
                    (0.5..=2.0).contains(&v)
                } else {
                    v.is_finite() && v.abs() <= 0.2
                };
                if !ok {
                    return Err(bad(
                        "calibration.acc_matrix",
                        v,
                        "must be finite, diagonal entries from 0.5 to 2, others |entry| ≤ 0.2",
                    ));
                }
            }
        }
        within(
            "calibration.gyro_bias",
            &self.gyro_bias,
            0.5,
            "must be finite, each |value| ≤ 0.5 rad/s",
        )
    }

    /// Whether the magnetometer calibration is the identity (then not applied).
    pub fn mag_is_identity(&self) -> bool {
        self.mag_offset == [0.0; 3] && self.mag_soft_iron == IDENTITY
    }

    /// Whether the accelerometer and gyro calibration are the identity (then not applied).
    pub fn imu_is_identity(&self) -> bool {
        self.acc_bias == [0.0; 3] && self.acc_matrix == IDENTITY && self.gyro_bias == [0.0; 3]
    }

    /// A raw field calibrated.
    pub fn mag(&self, raw: V3) -> V3 {
        apply(&self.mag_soft_iron, self.mag_offset, raw)
    }

    /// A raw specific force calibrated.
    pub fn acc(&self, raw: V3) -> V3 {
        apply(&self.acc_matrix, self.acc_bias, raw)
    }

    /// A raw rate calibrated.
    pub fn gyro(&self, raw: V3) -> V3 {
        std::array::from_fn(|i| raw[i] - self.gyro_bias[i])
    }
}

/// `m·(v − offset)`.
fn apply(m: &M3, offset: V3, v: V3) -> V3 {
    let d: V3 = std::array::from_fn(|i| v[i] - offset[i]);
    std::array::from_fn(|i| m[i][0] * d[0] + m[i][1] * d[1] + m[i][2] * d[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_the_identity_and_valid() {
        let c = SensorCalibration::default();
        c.validate().unwrap();
        assert!(c.mag_is_identity() && c.imu_is_identity());
    }

    #[test]
    fn out_of_range_values_are_refused_by_key() {
        let mut c = SensorCalibration::default();
        c.mag_offset[1] = f64::NAN;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("calibration.mag_offset"));
        let mut c = SensorCalibration::default();
        c.mag_soft_iron[0][1] = 0.1;
        assert!(c.validate().unwrap_err().to_string().contains("symmetric"));
        let mut c = SensorCalibration::default();
        c.mag_soft_iron[2][2] = -1.0;
        assert!(c.validate().is_err());
        let mut c = SensorCalibration::default();
        c.acc_matrix[1][1] = 1e300;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("calibration.acc_matrix"));
        let mut c = SensorCalibration::default();
        c.gyro_bias[2] = 1.0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("calibration.gyro_bias"));
    }

    #[test]
    fn each_sensor_is_calibrated_by_its_own_numbers() {
        let c = SensorCalibration {
            mag_offset: [1.0, 2.0, 3.0],
            mag_soft_iron: [[2.0, 0.0, 0.0], [0.0, 1.0, 0.5], [0.0, 0.5, 1.0]],
            acc_bias: [0.1, 0.0, 0.0],
            acc_matrix: [[1.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]],
            gyro_bias: [0.0, 0.0, 0.25],
        };
        c.validate().unwrap();
        assert_eq!(c.mag([2.0, 3.0, 5.0]), [2.0, 2.0, 2.5]);
        assert_eq!(c.acc([1.1, 2.0, 3.0]), [1.0, 1.0, 3.0]);
        assert_eq!(c.gyro([0.0, 0.0, 0.5]), [0.0, 0.0, 0.25]);
    }
}
