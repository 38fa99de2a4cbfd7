//! The `multirotor` filter on flights of a multirotor with rotor drag: the accelerometer's x and
//! y see only the drag (`f_xy = −μ·v_xy`), never the tilt, so a gravity-only filter settles on
//! "level" in a banked turn held for seconds. The flights are made here from the dynamics alone
//! (velocity → thrust direction with drag → attitude → gyro and accelerometer), independently
//! of the synthetic source and of the filter's code.

use fuser::filter::{FilterConfig, FilterKind};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use shared::frames::{inclination_between, STANDARD_GRAVITY_MPS2};
use shared::{ImuSample, SampleFlags};

/// A deterministic normal variate (Box–Muller over a 64-bit LCG), to keep the test free of a
/// random-number crate.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self, sigma: f64) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// A flight: world velocity (ENU) that starts from a hover and turns and dashes with speeds up
/// to 10 m/s and tilts up to ~20° held for seconds; `mu` the drag coefficient, 1/s.
struct Flight {
    mu: f64,
}

impl Flight {
    fn velocity(&self, t: f64) -> Vector3<f64> {
        // Smooth start from a hover (smoothstep of degree 5 over 2–7 s): no step in the tilt.
        let s = ((t - 2.0) / 5.0).clamp(0.0, 1.0);
        let ramp = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let tau = std::f64::consts::TAU;
        Vector3::new(
            8.0 * (tau * t / 20.0).sin(),
            6.0 * (tau * t / 13.0 + 1.0).sin(),
            0.5 * (tau * t / 7.0).sin(),
        ) * ramp
    }

    /// Attitude (body → ENU) and world acceleration at `t`.
    fn attitude(&self, t: f64) -> (Rotation3<f64>, Vector3<f64>) {
        let h = 1e-4;
        let acc = (self.velocity(t + h) - self.velocity(t - h)) / (2.0 * h);
        let gravity = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY_MPS2);
        // f_b = Rᵀ(a − g) = (−μ·v_bx, −μ·v_by, T) holds exactly when the body z axis is along
        // a − g + μ·v.
        let z = (acc - gravity + self.velocity(t) * self.mu).normalize();
        let yaw = 0.8 * (std::f64::consts::TAU * t / 17.0).sin();
        let heading = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        let y = z.cross(&heading).normalize();
        let x = y.cross(&z);
        (
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
            acc,
        )
    }

    /// Samples at `rate_hz` for `duration_s`, the sensor turned by `mount` (sensor → vehicle)
    /// on the airframe, with white noise and a constant gyro bias.
    fn samples(&self, rate_hz: f64, duration_s: f64, mount: Rotation3<f64>) -> Vec<ImuSample> {
        let mut noise = Noise(7);
        let bias = Vector3::new(0.01, -0.008, 0.005);
        let gravity = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY_MPS2);
        let n = (rate_hz * duration_s) as u64;
        (0..n)
            .map(|k| {
                let t = k as f64 / rate_hz;
                let h = 1e-4;
                let (r, acc) = self.attitude(t);
                let derivative =
                    (self.attitude(t + h).0.matrix() - self.attitude(t - h).0.matrix()) / (2.0 * h);
                let w = r.matrix().transpose() * derivative;
                let rate = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
                let force = r.inverse() * (acc - gravity);
                let sensor = mount.inverse();
                let gyro = sensor * rate + bias;
                let specific = sensor * force;
                let q = UnitQuaternion::from_rotation_matrix(&(r * mount));
                let mut s = ImuSample {
                    seq: k,
                    t_device_ns: (t * 1e9).round() as u64,
                    ..Default::default()
                };
                s.gyro_radps = std::array::from_fn(|i| gyro[i] + noise.normal(0.003));
                s.acc_mps2 = std::array::from_fn(|i| specific[i] + noise.normal(0.05));
                s.reference_q = [q.w, q.i, q.j, q.k];
                s.flags = SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE;
                s
            })
            .collect()
    }
}

/// Inclination RMSE (degrees) of a filter over the samples, after the first `skip_s`.
fn inclination_rmse(cfg: &FilterConfig, samples: &[ImuSample], skip_s: f64) -> f64 {
    let mut filter = cfg.build().unwrap();
    let (mut sum, mut n) = (0.0, 0);
    for s in samples {
        let a = filter.step(s);
        if s.t_device_ns as f64 * 1e-9 >= skip_s {
            sum += inclination_between(a.q, s.reference_q).to_degrees().powi(2);
            n += 1;
        }
    }
    (sum / n as f64).sqrt()
}

fn multirotor() -> FilterConfig {
    FilterConfig {
        filter: FilterKind::Multirotor,
        ..Default::default()
    }
}

#[test]
fn through_turns_and_dashes_held_for_seconds_the_drag_model_keeps_the_tilt_that_gravity_alone_loses(
) {
    let flight = Flight { mu: 0.35 };
    let samples = flight.samples(200.0, 90.0, Rotation3::identity());
    let drag = inclination_rmse(&multirotor(), &samples, 0.0);
    let gravity_only = inclination_rmse(&FilterConfig::default(), &samples, 0.0);
    eprintln!("multirotor {drag:.2}°, keel {gravity_only:.2}°");
    assert!(drag < 2.0, "multirotor {drag:.2}°");
    assert!(
        drag < 0.25 * gravity_only,
        "multirotor {drag:.2}°, keel {gravity_only:.2}°"
    );
}

#[test]
fn a_drag_coefficient_far_from_the_start_value_is_learnt() {
    // μ = 0.8 against the default start of 0.5: the error after the first minute is that of a
    // filter that knows μ, nearly.
    let flight = Flight { mu: 0.8 };
    let samples = flight.samples(200.0, 120.0, Rotation3::identity());
    let learnt = inclination_rmse(&multirotor(), &samples, 60.0);
    let mut known = multirotor();
    known.multirotor.drag_coefficient_per_s = 0.8;
    known.multirotor.drag_coefficient_sigma_per_s = 0.0;
    let known = inclination_rmse(&known, &samples, 60.0);
    let mut fixed_wrong = multirotor();
    fixed_wrong.multirotor.drag_coefficient_sigma_per_s = 0.0;
    let fixed_wrong = inclination_rmse(&fixed_wrong, &samples, 60.0);
    eprintln!("learnt {learnt:.2}°, known {known:.2}°, fixed at 0.5 {fixed_wrong:.2}°");
    assert!(
        learnt < fixed_wrong,
        "learnt {learnt:.2}° fixed {fixed_wrong:.2}°"
    );
    assert!(learnt < 1.5, "learnt {learnt:.2}°");
}

#[test]
fn a_sensor_turned_on_the_airframe_finds_the_thrust_axis_or_takes_it_from_the_parameters() {
    let flight = Flight { mu: 0.35 };
    let upright = inclination_rmse(
        &multirotor(),
        &flight.samples(200.0, 60.0, Rotation3::identity()),
        0.0,
    );
    // The sensor's x axis along the thrust, as EuRoC's is, and tilted 20° off it as well.
    let mount = Rotation3::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.35);
    let samples = flight.samples(200.0, 60.0, mount);
    let found = inclination_rmse(&multirotor(), &samples, 0.0);
    let mut given = multirotor();
    let axis = mount.inverse() * Vector3::z();
    given.multirotor.thrust_axis = [axis.x, axis.y, axis.z];
    let given = inclination_rmse(&given, &samples, 0.0);
    eprintln!("upright {upright:.3}°, axis found {found:.3}°, axis given {given:.3}°");
    // The turned sensor sees the same noise in other axes, a different draw for the filter:
    // over eight draws the upright and the turned flights differ by ±0.15° each, the same on
    // average (0.88° and 0.90°). Found and given see the same draw.
    assert!(
        (found - given).abs() < 0.1,
        "found {found:.3} vs given {given:.3}"
    );
    for (case, rmse) in [("upright", upright), ("found", found), ("given", given)] {
        assert!(rmse < 1.5, "{case}: {rmse:.3}°");
    }
    // Without its thrust axis the drag model reads the hover's thrust as drag: far off.
    let mut wrong = multirotor();
    wrong.multirotor.thrust_axis = [0.0, 0.0, 1.0];
    let wrong = inclination_rmse(&wrong, &samples, 0.0);
    assert!(wrong > 5.0 * upright.max(0.5), "wrong axis {wrong:.2}°");
}

#[test]
fn standing_tilted_on_the_ground_it_levels_to_the_ground() {
    // On its landing gear the accelerometer's x and y see the ground's tilt, not drag; in
    // steady state the drag model reads them exactly as a gravity model does.
    let roll: f64 = 0.1;
    let truth = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
    let mut cfg = multirotor();
    cfg.multirotor.thrust_axis = [0.0, 0.0, 1.0];
    let mut filter = cfg.build().unwrap();
    let up = truth.inverse() * Vector3::new(0.0, 0.0, STANDARD_GRAVITY_MPS2);
    let mut last = None;
    for k in 0..4000u64 {
        let mut s = ImuSample {
            seq: k,
            t_device_ns: k * 5_000_000,
            acc_mps2: up.into(),
            ..Default::default()
        };
        s.flags = SampleFlags::ACC | SampleFlags::GYRO;
        last = Some(filter.step(&s));
    }
    let q = truth.coords;
    let error = inclination_between(last.unwrap().q, [q[3], q[0], q[1], q[2]]).to_degrees();
    assert!(error < 0.1, "{error:.3}°");
}

#[test]
fn parameters_out_of_range_are_refused_by_name() {
    for (key, value) in [
        ("multirotor.drag_coefficient_per_s", "0.05"),
        ("multirotor.drag_coefficient_per_s", "4"),
        ("multirotor.model_error_density", "0"),
        ("multirotor.mount_average_s", "-1"),
        ("multirotor.thrust_axis", "[1, 0, 1e999]"),
    ] {
        let mut cfg = multirotor();
        let refused = cfg
            .set(key, value)
            .map_err(|e| e.to_string())
            .and_then(|()| cfg.validate().map_err(|e| e.to_string()));
        let err = refused.expect_err(key);
        assert!(err.contains(key), "{key}: {err}");
    }
}
