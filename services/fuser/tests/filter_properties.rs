//! Properties of every filter over random input, extremes included: ±2000 °/s, ±16 g, zero
//! acceleration, a field or none, jittered, repeated, backwards and long gaps in device time.
//! Whatever comes in, the quaternion stays unit, the error-state covariance stays symmetric
//! positive definite, and nothing is NaN. 250 cases × 4000 samples = one million steps per
//! filter.

use fuser::error_state::ErrorState;
use fuser::filter::{Filter, FilterConfig, FilterKind};
use fuser::harness::{Harness, InputLimits};
use fuser::keel::Keel;
use fuser::keel_v1;
use fuser::mekf::Mekf;
use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use shared::{Attitude, ImuSample, SampleFlags};

const G: f64 = 9.80665;
const SAMPLES: usize = 4000;

/// One axis value: mostly ordinary, sometimes at or near a sensor's end of range.
fn axis(ordinary: f64, extreme: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -ordinary..ordinary,
        1 => Just(0.0),
        1 => prop_oneof![Just(extreme), Just(-extreme), -extreme..extreme],
    ]
}

fn vector(ordinary: f64, extreme: f64) -> impl Strategy<Value = [f64; 3]> {
    [
        axis(ordinary, extreme),
        axis(ordinary, extreme),
        axis(ordinary, extreme),
    ]
}

/// The step to the next device time, ns: nominal with jitter, sometimes none, backwards or a
/// long gap.
fn time_step() -> impl Strategy<Value = i64> {
    prop_oneof![
        20 => 500_000i64..20_000_000,
        1 => Just(0i64),
        1 => -5_000_000i64..0,
        1 => 100_000_000i64..30_000_000_000,
    ]
}

#[derive(Debug, Clone)]
struct Step {
    dt_ns: i64,
    gyro: [f64; 3],
    acc: [f64; 3],
    mag: Option<[f64; 3]>,
}

fn step() -> impl Strategy<Value = Step> {
    (
        time_step(),
        vector(3.0, 2000f64.to_radians()),
        vector(2.0 * G, 16.0 * G),
        prop::option::weighted(0.3, vector(1.0, 5.0)),
    )
        .prop_map(|(dt_ns, gyro, acc, mag)| Step {
            dt_ns,
            gyro,
            acc,
            mag,
        })
}

fn samples(steps: &[Step]) -> Vec<ImuSample> {
    let mut t: i64 = 1_000_000_000;
    steps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            t = (t + s.dt_ns).max(0);
            let mut flags = SampleFlags::ACC | SampleFlags::GYRO;
            if s.mag.is_some() {
                flags |= SampleFlags::MAG;
            }
            ImuSample {
                seq: i as u64,
                t_device_ns: t as u64,
                gyro_radps: s.gyro,
                acc_mps2: s.acc,
                mag_au: s.mag.unwrap_or_default(),
                flags,
                ..ImuSample::default()
            }
        })
        .collect()
}

fn check_attitude(a: &Attitude) -> Result<(), TestCaseError> {
    let finite =
        a.q.iter()
            .chain(&a.rpy_rad)
            .chain(&a.gyro_bias_radps)
            .chain(&a.covariance_diag)
            .all(|v| v.is_finite());
    prop_assert!(finite, "non-finite output {a:?}");
    prop_assert!(a.vibration_mps2.is_finite());
    let n = a.q.iter().map(|v| v * v).sum::<f64>().sqrt();
    prop_assert!((n - 1.0).abs() < 1e-9, "|q| = {n}");
    prop_assert!(a.covariance_diag.iter().all(|v| *v >= 0.0));
    Ok(())
}

fn check_covariance(s: &ErrorState) -> Result<(), TestCaseError> {
    let p = s.p;
    let scale = p.abs().max().max(1e-300);
    prop_assert!(
        (p - p.transpose()).abs().max() <= 1e-12 * scale,
        "P not symmetric: {p}"
    );
    prop_assert!(p.cholesky().is_some(), "P not positive definite: {p}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 250, ..ProptestConfig::default() })]

    #[test]
    fn keel_stays_unit_finite_and_positive_definite(steps in prop::collection::vec(step(), SAMPLES)) {
        let mut f = Harness::new(Keel::new(Default::default()).unwrap(), InputLimits::default());
        for s in samples(&steps) {
            check_attitude(&f.step(&s))?;
            check_covariance(f.estimator().state())?;
        }
    }

    #[test]
    fn mekf_stays_unit_finite_and_positive_definite(steps in prop::collection::vec(step(), SAMPLES)) {
        let mut f = Harness::new(Mekf::new(Default::default()).unwrap(), InputLimits::default());
        for s in samples(&steps) {
            check_attitude(&f.step(&s))?;
            check_covariance(f.estimator().state())?;
        }
    }

    #[test]
    fn paper_never_emits_nan(steps in prop::collection::vec(step(), SAMPLES / 4)) {
        let mut f = FilterConfig { filter: FilterKind::Paper, ..Default::default() }.build().unwrap();
        for s in samples(&steps) {
            let a = f.step(&s);
            prop_assert!(a.q.iter().chain(&a.rpy_rad).chain(&a.covariance_diag).all(|v| v.is_finite()), "{a:?}");
        }
    }
}

/// `seconds` of a vehicle tilted by `roll`, `pitch` and turning about the vertical at
/// `yaw_rate` (rad/s), its gyro off by `bias`, sampled at `rate_hz`; a field dipping `dip` rad
/// towards north appears only after `field_after_s`. Until then the heading's uncertainty grows
/// with the gyro's, correlated with the bias: a first field that set the heading's variance
/// alone would leave those correlations behind.
fn late_field(
    seconds: f64,
    rate_hz: f64,
    (roll, pitch, yaw_rate): (f64, f64, f64),
    bias: [f64; 3],
    dip: f64,
    field_after_s: f64,
) -> Vec<ImuSample> {
    let tilt = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
    let north = Vector3::new(0.0, dip.cos(), -dip.sin());
    let rate = tilt.inverse() * Vector3::new(0.0, 0.0, yaw_rate) + Vector3::from(bias);
    (0..(seconds * rate_hz) as u64)
        .map(|k| {
            let t = k as f64 / rate_hz;
            let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rate * t) * tilt;
            let mut s = ImuSample {
                seq: k,
                t_device_ns: (t * 1e9) as u64,
                gyro_radps: rate.into(),
                acc_mps2: (q.inverse() * Vector3::new(0.0, 0.0, G)).into(),
                flags: SampleFlags::ACC | SampleFlags::GYRO,
                ..ImuSample::default()
            };
            if t >= field_after_s {
                s.mag_au = (q.inverse() * north).into();
                s.flags |= SampleFlags::MAG;
            }
            s
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Issue 21, item 5: the first field sets the heading's variance; the rest of its row and
    /// column must go with it, or P is left indefinite when the field comes late.
    #[test]
    fn keel_stays_positive_definite_when_the_field_first_appears_late(
        field_after_s in 0.0f64..12.0,
        motion in (-0.6f64..0.6, -0.6f64..0.6, -1.0f64..1.0),
        bias in [-0.05f64..0.05, -0.05f64..0.05, -0.05f64..0.05],
        dip in -1.3f64..1.3,
        mag_noise_density in 0.01f64..1.0,
        rate_hz in prop_oneof![Just(100.0), Just(400.0)],
    ) {
        let params = fuser::keel::Params { mag_noise_density, ..Default::default() };
        let mut f = Harness::new(Keel::new(params).unwrap(), InputLimits::default());
        for s in late_field(15.0, rate_hz, motion, bias, dip, field_after_s) {
            check_attitude(&f.step(&s))?;
            check_covariance(f.estimator().state())?;
        }
    }

    /// The same for `keel-v1`, whose first field sets the variance alone: it fails (minimal
    /// case: the field from 9.6 s on, a level turn at 0.66 rad/s, mag noise 0.01, 100 Hz, in
    /// the regressions file). Not fixed: keel-v1 exists to reproduce its recordings bit for
    /// bit, and today's keel zeroes the row and column first. Run with `--ignored`.
    #[test]
    #[ignore = "keel-v1 is kept as recorded; its first late field leaves P indefinite"]
    fn keel_v1_stays_positive_definite_when_the_field_first_appears_late(
        field_after_s in 0.0f64..12.0,
        motion in (-0.6f64..0.6, -0.6f64..0.6, -1.0f64..1.0),
        bias in [-0.05f64..0.05, -0.05f64..0.05, -0.05f64..0.05],
        dip in -1.3f64..1.3,
        mag_noise_density in 0.01f64..1.0,
        rate_hz in prop_oneof![Just(100.0), Just(400.0)],
    ) {
        let params = keel_v1::Params { mag_noise_density, ..Default::default() };
        let mut f = Harness::new(keel_v1::Keel::new(params).unwrap(), InputLimits::default());
        for s in late_field(15.0, rate_hz, motion, bias, dip, field_after_s) {
            check_attitude(&f.step(&s))?;
            check_covariance(f.estimator().state())?;
        }
    }
}
