//! Bit-for-bit comparison of two attitudes, for `attitude verify`: a recorded estimate against
//! the one the same filter recomputes offline.
//!
//! Every field is compared by its bits (so `-0.0 ≠ 0.0` and NaN payloads count) except the two
//! host times, which a re-run cannot reproduce: `t_host_read_ns` (the host clock when the sample
//! was read) and `t_host_publish_ns` (when the estimate was published).
//!
//! ```
//! use fuser::compare::first_difference;
//! use shared::Attitude;
//! let a = Attitude::default();
//! let mut b = a;
//! b.t_host_publish_ns = 5; // host time: ignored
//! assert!(first_difference(&a, &b).is_none());
//! b.rpy_rad[1] = -0.0;
//! assert_eq!(first_difference(&a, &b).unwrap().field, "rpy_rad[1]");
//! ```

use shared::Attitude;

/// The first field in which two attitudes differ.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDifference {
    /// Field name, with an index for arrays (`q[2]`).
    pub field: String,
    /// The first attitude's value (exact: shortest round-trip form, and the bits for floats).
    pub left: String,
    /// The second attitude's value.
    pub right: String,
}

fn float(v: f64) -> String {
    format!("{v:e} (bits {:#018x})", v.to_bits())
}

/// The first field (in declaration order) whose bits differ, ignoring host times.
pub fn first_difference(left: &Attitude, right: &Attitude) -> Option<FieldDifference> {
    let ints: [(&str, u64, u64); 3] = [
        ("seq", left.seq, right.seq),
        ("t_device_ns", left.t_device_ns, right.t_device_ns),
        (
            "status",
            left.status.bits().into(),
            right.status.bits().into(),
        ),
    ];
    for (field, l, r) in &ints[..2] {
        if l != r {
            return Some(FieldDifference {
                field: (*field).to_owned(),
                left: l.to_string(),
                right: r.to_string(),
            });
        }
    }
    let arrays: [(&str, &[f64], &[f64]); 4] = [
        ("q", &left.q, &right.q),
        ("rpy_rad", &left.rpy_rad, &right.rpy_rad),
        (
            "gyro_bias_radps",
            &left.gyro_bias_radps,
            &right.gyro_bias_radps,
        ),
        (
            "covariance_diag",
            &left.covariance_diag,
            &right.covariance_diag,
        ),
    ];
    for (name, l, r) in arrays {
        for (i, (a, b)) in l.iter().zip(r).enumerate() {
            if a.to_bits() != b.to_bits() {
                return Some(FieldDifference {
                    field: format!("{name}[{i}]"),
                    left: float(*a),
                    right: float(*b),
                });
            }
        }
    }
    for (field, l, r) in &ints[2..] {
        if l != r {
            return Some(FieldDifference {
                field: (*field).to_owned(),
                left: format!("{l:#x}"),
                right: format!("{r:#x}"),
            });
        }
    }
    let (l, r) = (left.vibration_mps2, right.vibration_mps2);
    if l.to_bits() != r.to_bits() {
        return Some(FieldDifference {
            field: "vibration_mps2".to_owned(),
            left: float(l.into()),
            right: float(r.into()),
        });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_times_are_ignored_and_everything_else_is_not() {
        let a = Attitude::default();
        let mut b = a;
        b.t_host_read_ns = 1;
        b.t_host_publish_ns = 2;
        assert_eq!(first_difference(&a, &b), None);
        type Change = (&'static str, fn(&mut Attitude));
        let changes: [Change; 8] = [
            ("seq", |x| x.seq = 1),
            ("t_device_ns", |x| x.t_device_ns = 1),
            ("q[3]", |x| x.q[3] = f64::EPSILON),
            ("rpy_rad[2]", |x| x.rpy_rad[2] = 1e-300),
            ("gyro_bias_radps[0]", |x| x.gyro_bias_radps[0] = -0.0),
            ("covariance_diag[5]", |x| x.covariance_diag[5] = f64::NAN),
            ("status", |x| {
                x.status = shared::AttitudeStatus::NO_ACC_UPDATE
            }),
            ("vibration_mps2", |x| x.vibration_mps2 = 0.5),
        ];
        for (field, change) in changes {
            let mut c = a;
            change(&mut c);
            let d = first_difference(&a, &c).unwrap_or_else(|| panic!("{field} not seen"));
            assert_eq!(d.field, field);
            assert_ne!(d.left, d.right);
        }
    }

    #[test]
    fn the_first_field_in_declaration_order_is_named() {
        let a = Attitude::default();
        let mut b = a;
        b.covariance_diag[0] = 1.0;
        b.q[1] = 0.5;
        assert_eq!(first_difference(&a, &b).unwrap().field, "q[1]");
    }
}
