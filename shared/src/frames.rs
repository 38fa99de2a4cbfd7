//! Frames and attitude representations.
//!
//! Body frame = MTi sensor frame (x forward, y left, z up); world = ENU; quaternions are
//! scalar-first and rotate body vectors into the world; roll, pitch, yaw are Z-Y′-X″ Tait–Bryan
//! angles as the MTi's EulerAngles output (DESIGN.md §4).
//!
//! The paper works in its own axes (x forward, y up, z right; θ pitch positive nose up, φ yaw,
//! γ roll positive right side down). The same permutation `P` maps both body and world vectors
//! into the paper's axes (world ENU ↦ (East, Up, South)), so `R_body→ENU = Pᵀ·C_paper·P`, which
//! gives roll = γ, pitch = −θ, yaw = φ. [`body_to_paper`], [`paper_to_body`] and
//! [`paper_euler_to_rpy`] are the only places that know this.
//!
//! ```
//! use shared::frames::*;
//! // 30° nose up is paper θ = +30° and MTi pitch = −30°.
//! let rpy = paper_euler_to_rpy([30f64.to_radians(), 0.0, 0.0]);
//! assert!((rpy[1] + 30f64.to_radians()).abs() < 1e-12);
//! ```

/// Standard gravity (CGPM 1901), m/s²: the one value of g in the project.
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;

/// A 3-vector.
pub type V3 = [f64; 3];
/// A quaternion (w, x, y, z).
pub type Quat = [f64; 4];

/// A body-frame vector in the paper's axes: (x fwd, y left, z up) ↦ (x fwd, y up, z right).
pub fn body_to_paper(v: V3) -> V3 {
    [v[0], v[2], -v[1]]
}

/// The inverse of [`body_to_paper`].
pub fn paper_to_body(v: V3) -> V3 {
    [v[0], -v[2], v[1]]
}

/// Paper Euler angles `[θ, φ, γ]` (pitch nose up, yaw, roll right side down) to the MTi's
/// `[roll, pitch, yaw]`.
pub fn paper_euler_to_rpy(paper: V3) -> V3 {
    [paper[2], -paper[0], paper[1]]
}

/// The inverse of [`paper_euler_to_rpy`].
pub fn rpy_to_paper_euler(rpy: V3) -> V3 {
    [-rpy[1], rpy[2], rpy[0]]
}

/// Quaternion of Z-Y′-X″ angles `[roll, pitch, yaw]`: q = q_z(yaw)·q_y(pitch)·q_x(roll).
pub fn quat_from_rpy(rpy: V3) -> Quat {
    let (sr, cr) = (rpy[0] * 0.5).sin_cos();
    let (sp, cp) = (rpy[1] * 0.5).sin_cos();
    let (sy, cy) = (rpy[2] * 0.5).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Z-Y′-X″ angles `[roll, pitch, yaw]` of a unit quaternion; pitch is clamped at ±90° so a
/// quaternion slightly off unit norm never gives NaN.
pub fn rpy_from_quat(q: Quat) -> V3 {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// Hamilton product `a ⊗ b`.
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Rotates body vector `v` into the world by `q`.
pub fn rotate(q: Quat, v: V3) -> V3 {
    let p = quat_mul(
        quat_mul(q, [0.0, v[0], v[1], v[2]]),
        [q[0], -q[1], -q[2], -q[3]],
    );
    [p[1], p[2], p[3]]
}

/// The world's up axis seen in the body frame: `Rᵀ·(0, 0, 1)` (the direction the accelerometer
/// reads at rest).
pub fn up_in_body(q: Quat) -> V3 {
    let [w, x, y, z] = q;
    [
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// Angle (rad) between the verticals of two attitudes: the inclination error, independent of
/// yaw.
pub fn inclination_between(a: Quat, b: Quat) -> f64 {
    let (u, v) = (up_in_body(a), up_in_body(b));
    let dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let cross = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    norm(cross).atan2(dot)
}

/// Euclidean norm.
pub fn norm(v: V3) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `a` wrapped into (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let w = a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor();
    if w <= -std::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

/// Body angular rate (rad/s) from Z-Y′-X″ angles and their rates.
pub fn body_rate_from_euler_rates(rpy: V3, rpy_dot: V3) -> V3 {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let [dr, dp, dy] = rpy_dot;
    [
        dr - dy * sp,
        dp * cr + dy * cp * sr,
        -dp * sr + dy * cp * cr,
    ]
}

/// MAVLink's frames (and PX4's, ArduPilot's): body FRD (x forward, y right, z down), world NED.
/// The pipeline's are body FLU and world ENU. These four functions are the only places that know
/// how the two relate; every MAVLink message is built and read through them.
///
/// A body vector (rate, specific force, field) from FLU to FRD: `(x, −y, −z)`, a half turn about
/// the forward axis. It is its own inverse, so it also maps FRD to FLU.
pub fn flu_to_frd(v: V3) -> V3 {
    [v[0], -v[1], -v[2]]
}

/// A body vector from FRD to FLU (the same half turn as [`flu_to_frd`]).
pub fn frd_to_flu(v: V3) -> V3 {
    flu_to_frd(v)
}

/// The attitude `q` (body FLU → world ENU) as MAVLink's (body FRD → world NED), scalar first.
///
/// `q_ned = q_NE ⊗ q ⊗ q_x(π)`: the body's FRD axes turned into FLU (`q_x(π)`), through `q`,
/// then ENU turned into NED (a half turn about the north-east diagonal,
/// `q_NE = (0, 1/√2, 1/√2, 0)`). Written out, it is `(w+z, x+y, x−y, w−z)/√2` (sign chosen so
/// that level and facing east, `w = 1`, gives a positive `w`). The map is its own inverse.
pub fn quat_flu_enu_to_frd_ned(q: Quat) -> Quat {
    let [w, x, y, z] = q;
    let s = std::f64::consts::FRAC_1_SQRT_2;
    [s * (w + z), s * (x + y), s * (x - y), s * (w - z)]
}

/// MAVLink's attitude (body FRD → world NED) as the pipeline's (body FLU → world ENU): the
/// inverse of [`quat_flu_enu_to_frd_ned`], which is the same formula.
pub fn quat_frd_ned_to_flu_enu(q: Quat) -> Quat {
    quat_flu_enu_to_frd_ned(q)
}

/// The variances of the attitude error about the world axes (rad², what every filter's
/// `covariance_diag[0..3]` holds) as variances of roll, pitch and yaw: the error about the
/// body's forward and lateral axes and about the world vertical, for an attitude `q` (body FLU →
/// ENU). A half turn of an axis changes no variance, so these hold in FRD/NED as well.
pub fn rpy_variances_from_world_error(q: Quat, world_var: V3) -> V3 {
    let along = |axis: V3| {
        // The body axis in the world; its squared components weigh the world variances
        // (the cross-covariances are not known and are taken as zero).
        let a = rotate(q, axis);
        a[0] * a[0] * world_var[0] + a[1] * a[1] * world_var[1] + a[2] * a[2] * world_var[2]
    };
    [along([1.0, 0.0, 0.0]), along([0.0, 1.0, 0.0]), world_var[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    const D: f64 = std::f64::consts::PI / 180.0;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    #[test]
    fn paper_axes_are_a_proper_rotation_of_body_axes() {
        // x × y = z must hold in both: fwd × up = right.
        let x = body_to_paper([1.0, 0.0, 0.0]);
        let y = body_to_paper([0.0, 0.0, 1.0]); // body up is paper y
        assert_eq!(x, [1.0, 0.0, 0.0]);
        assert_eq!(y, [0.0, 1.0, 0.0]);
        assert_eq!(body_to_paper([0.0, -1.0, 0.0]), [0.0, 0.0, 1.0]); // body right is paper z
        for v in [[1.0, 2.0, 3.0], [-0.5, 0.25, 9.0]] {
            assert_eq!(paper_to_body(body_to_paper(v)), v);
        }
    }

    #[test]
    fn nose_up_30_degrees_reads_positive_forward_specific_force() {
        // GIVEN 30° nose up: paper θ = 30°, MTi pitch = −30°.
        let rpy = paper_euler_to_rpy([30.0 * D, 0.0, 0.0]);
        assert!(close(&rpy, &[0.0, -30.0 * D, 0.0], 1e-12));
        // THEN the accelerometer (specific force, up) reads +g·sin30° forward.
        let up = up_in_body(quat_from_rpy(rpy));
        assert!(close(&up, &[0.5, 0.0, 30f64.to_radians().cos()], 1e-12));
        // AND the paper's eq. 10 gives the same in its axes.
        let th = 30.0 * D;
        assert!(close(&body_to_paper(up), &[th.sin(), th.cos(), 0.0], 1e-12));
    }

    #[test]
    fn right_side_down_20_degrees_is_positive_roll_in_both_conventions() {
        let rpy = paper_euler_to_rpy([0.0, 0.0, 20.0 * D]);
        assert!(close(&rpy, &[20.0 * D, 0.0, 0.0], 1e-12));
        // The right side (body −y) points down: up has a negative component along right.
        let up = up_in_body(quat_from_rpy(rpy));
        let right = -up[1];
        assert!(right < 0.0, "up·right = {right}");
        let g = 20.0 * D;
        assert!(close(&body_to_paper(up), &[0.0, g.cos(), -g.sin()], 1e-12));
    }

    #[test]
    fn yaw_90_degrees_points_the_nose_north() {
        let rpy = paper_euler_to_rpy([0.0, 90.0 * D, 0.0]);
        assert!(close(&rpy, &[0.0, 0.0, 90.0 * D], 1e-12));
        let nose = rotate(quat_from_rpy(rpy), [1.0, 0.0, 0.0]);
        assert!(close(&nose, &[0.0, 1.0, 0.0], 1e-12), "{nose:?}");
    }

    #[test]
    fn euler_quaternion_round_trip_away_from_gimbal_lock() {
        for &r in &[-170.0, -30.0, 0.0, 45.0, 179.0] {
            for &p in &[-89.0, -10.0, 0.0, 60.0] {
                for &y in &[-179.0, 0.0, 90.0, 135.0] {
                    let rpy = [r * D, p * D, y * D];
                    assert!(close(&rpy_from_quat(quat_from_rpy(rpy)), &rpy, 1e-9));
                }
            }
        }
    }

    #[test]
    fn paper_euler_mapping_matches_the_rotation_matrices() {
        // C_paper (body→nav, paper axes) = Ry(φ)·Rz(θ)·Rx(γ), active, about the paper's axes.
        let (th, ph, ga): (f64, f64, f64) = (0.3, -0.7, 0.45);
        let q_paper_axes = quat_mul(
            quat_mul(
                [(ph / 2.0).cos(), 0.0, (ph / 2.0).sin(), 0.0],
                [(th / 2.0).cos(), 0.0, 0.0, (th / 2.0).sin()],
            ),
            [(ga / 2.0).cos(), (ga / 2.0).sin(), 0.0, 0.0],
        );
        let q_body = quat_from_rpy(paper_euler_to_rpy([th, ph, ga]));
        for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -0.2, 0.9]] {
            let via_paper = paper_to_body(rotate(q_paper_axes, body_to_paper(v)));
            assert!(close(&rotate(q_body, v), &via_paper, 1e-12));
        }
    }

    #[test]
    fn inclination_ignores_yaw() {
        let a = quat_from_rpy([0.1, 0.2, 0.0]);
        let b = quat_from_rpy([0.1, 0.2, 2.5]);
        assert!(inclination_between(a, b) < 1e-12);
        // A roll change at zero pitch tilts the vertical by exactly that angle.
        let level = quat_from_rpy([0.1, 0.0, 0.7]);
        let c = quat_from_rpy([0.1 + 0.05, 0.0, 0.0]);
        assert!((inclination_between(level, c) - 0.05).abs() < 1e-9);
    }

    #[test]
    fn body_rate_matches_a_finite_difference_of_the_quaternion() {
        let rpy = [0.2, -0.4, 1.0];
        let rate = [0.3, -0.1, 0.5];
        let h = 1e-6;
        let q0 = quat_from_rpy(rpy);
        let q1 = quat_from_rpy([
            rpy[0] + h * rate[0],
            rpy[1] + h * rate[1],
            rpy[2] + h * rate[2],
        ]);
        // ω_body = 2·(q0⁻¹ ⊗ q̇)
        let dq = quat_mul([q0[0], -q0[1], -q0[2], -q0[3]], q1);
        let w = [2.0 * dq[1] / h, 2.0 * dq[2] / h, 2.0 * dq[3] / h];
        assert!(close(&body_rate_from_euler_rates(rpy, rate), &w, 1e-5));
    }

    #[test]
    fn wrap_pi_maps_into_half_open_interval() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!(wrap_pi(-std::f64::consts::PI) > 0.0);
    }

    /// MAVLink's (roll, pitch, yaw) of a pipeline attitude given by the MTi's angles.
    fn mavlink_rpy_of(rpy: V3) -> V3 {
        rpy_from_quat(quat_flu_enu_to_frd_ned(quat_from_rpy(rpy)))
    }

    #[test]
    fn nose_up_30_degrees_is_mavlink_pitch_plus_30() {
        // The pipeline (FLU) calls nose up a negative pitch, as the MTi does.
        let m = mavlink_rpy_of([0.0, -30.0 * D, 0.0]);
        assert!(close(&m, &[0.0, 30.0 * D, 90.0 * D], 1e-12), "{m:?}");
    }

    #[test]
    fn right_side_down_20_degrees_is_mavlink_roll_plus_20() {
        let m = mavlink_rpy_of([20.0 * D, 0.0, 90.0 * D]);
        assert!(close(&m, &[20.0 * D, 0.0, 0.0], 1e-12), "{m:?}");
    }

    #[test]
    fn nose_to_the_east_is_mavlink_yaw_plus_90_and_north_is_zero() {
        // ENU yaw 0 points the nose east; MAVLink's yaw is from north, clockwise seen from above.
        assert!(close(
            &mavlink_rpy_of([0.0; 3]),
            &[0.0, 0.0, 90.0 * D],
            1e-12
        ));
        assert!(close(
            &mavlink_rpy_of([0.0, 0.0, 90.0 * D]),
            &[0.0; 3],
            1e-12
        ));
        // Any heading: MAVLink's yaw is 90° minus ours.
        for yaw in [-179.0, -135.0, -30.0, 45.0, 170.0] {
            let m = mavlink_rpy_of([0.0, 0.0, yaw * D]);
            assert!(
                (wrap_pi(m[2] - (90.0 - yaw) * D)).abs() < 1e-12,
                "{yaw}: {m:?}"
            );
        }
    }

    #[test]
    fn the_mavlink_quaternion_rotates_frd_vectors_into_ned_as_ours_does_flu_into_enu() {
        let enu_to_ned = |v: V3| [v[1], v[0], -v[2]];
        for rpy in [[0.3, -0.7, 2.0], [-2.9, 1.2, -0.4], [0.0, 0.0, 0.0]] {
            let q = quat_from_rpy(rpy);
            let q_ned = quat_flu_enu_to_frd_ned(q);
            assert!((norm([q_ned[1], q_ned[2], q_ned[3]]).hypot(q_ned[0]) - 1.0).abs() < 1e-12);
            for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, -0.5, 0.8]] {
                let via_ours = enu_to_ned(rotate(q, v));
                let via_mavlink = rotate(q_ned, flu_to_frd(v));
                assert!(close(&via_ours, &via_mavlink, 1e-12), "{rpy:?} {v:?}");
            }
            assert!(close(&quat_frd_ned_to_flu_enu(q_ned), &q, 1e-15));
        }
    }

    #[test]
    fn body_vectors_flip_their_lateral_and_vertical_axes() {
        // At rest the accelerometer reads +g up in FLU and −g along z (down) in FRD.
        assert_eq!(flu_to_frd([0.1, 0.2, 9.8]), [0.1, -0.2, -9.8]);
        assert_eq!(frd_to_flu(flu_to_frd([1.0, -2.0, 3.0])), [1.0, -2.0, 3.0]);
    }

    #[test]
    fn roll_and_pitch_variances_follow_the_body_axes_and_yaw_the_vertical() {
        let var = [1.0, 2.0, 3.0]; // about east, north, up
                                   // Facing east, level: roll is about east, pitch about north.
        let v = rpy_variances_from_world_error([1.0, 0.0, 0.0, 0.0], var);
        assert!(close(&v, &[1.0, 2.0, 3.0], 1e-12));
        // Facing north: roll is about north, pitch about west.
        let v = rpy_variances_from_world_error(quat_from_rpy([0.0, 0.0, 90.0 * D]), var);
        assert!(close(&v, &[2.0, 1.0, 3.0], 1e-12));
    }
}
