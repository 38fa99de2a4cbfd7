//! A scenario: a motion (attitude and position truth, see [`super::motion`]) and the sensors
//! that observe it (see [`super::sensor`]), and the generator that samples it.
//!
//! Each sample is, at device time t (k/rate, in whole ns):
//!
//! ```text
//! gyro = ω(t) + b_g(t) + white + vibration            (body frame, rad/s)
//! acc  = Rᵀ(t)·(p̈(t) + g·e_z) + b_a(t) + white + vibration   (specific force, m/s²)
//! mag  = Rᵀ(t)·(m_ENU + d_world(t)) + d_body(t) + white      (a.u., when the scenario has one)
//! ```
//!
//! with the truth `q(t)` (body → ENU) in the sample's reference. Every random stream (gyro
//! noise, accelerometer noise, each bias, the magnetometer, broadband vibration) has its own
//! ChaCha8 stream of the one seed, so turning one on never changes another's numbers, and the
//! same seed gives the same bits.

use super::motion::{
    kinematics_at, AttitudeTimeline, Kinematics, MotionError, RotationSegment, TranslationEvent,
};
use super::sensor::{normal, BiasProcess, MagModel, SensorModel, Vibration};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shared::frames::{quat_from_rpy, rotate, Quat, V3};
use shared::{ImuSample, SampleFlags};

use super::motion::conj;

/// A motion and its sensors (`[reader.synthetic.scenario]` for the `scenario` profile; the
/// named profiles are built in code, see [`super::catalog`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioSpec {
    /// What the scenario exercises, for people.
    pub description: String,
    /// Sample rate, Hz (0 < rate ≤ 2000), unless the configuration overrides it. Default 400.
    pub rate_hz: f64,
    /// The scenario's natural length, s: what `attitude synth` writes unless told otherwise.
    /// Default 60.
    pub duration_s: f64,
    /// Attitude at t = 0: roll, pitch, yaw (Z-Y′-X″), degrees. Default level, facing East.
    pub initial_rpy_deg: V3,
    /// Rotation segments, one after the other from t = 0; afterwards the body holds still.
    pub rotation: Vec<RotationSegment>,
    /// Translation events (world frame), summed.
    pub translation: Vec<TranslationEvent>,
    /// Gyro noise and bias, rad/s.
    pub gyro: SensorModel,
    /// Accelerometer noise and bias, m/s².
    pub acc: SensorModel,
    /// Rotor vibration.
    pub vibration: Vibration,
    /// The magnetometer; none by default (samples without a field).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mag: Option<MagModel>,
    /// Gravity, m/s². Default 9.80665.
    pub gravity_mps2: f64,
}

impl Default for ScenarioSpec {
    fn default() -> Self {
        Self {
            description: String::new(),
            rate_hz: 400.0,
            duration_s: 60.0,
            initial_rpy_deg: [0.0; 3],
            rotation: Vec::new(),
            translation: Vec::new(),
            gyro: SensorModel::default(),
            acc: SensorModel::default(),
            vibration: Vibration::default(),
            mag: None,
            gravity_mps2: shared::frames::STANDARD_GRAVITY_MPS2,
        }
    }
}

/// A scenario that cannot be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The motion is malformed.
    #[error("synthetic scenario: {0}")]
    Motion(#[from] MotionError),
    /// A value is out of range.
    #[error("synthetic scenario: {0}")]
    Value(String),
}

/// The truth at one instant, noise-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Attitude, body → ENU, scalar first.
    pub q: Quat,
    /// Body angular rate, rad/s.
    pub rate_radps: V3,
    /// Position, velocity, acceleration, world frame.
    pub kinematics: Kinematics,
    /// Specific force in the body frame, Rᵀ(p̈ + g·e_z), m/s².
    pub specific_force_mps2: V3,
}

/// One generated sample with the truth that the sample itself has no field for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// The sample as a sensor gives it, with the true attitude as its reference.
    pub sample: ImuSample,
    /// The gyro bias in it (turn-on and drift; not the white noise or vibration), rad/s.
    pub gyro_bias_radps: V3,
    /// The accelerometer bias in it, m/s².
    pub acc_bias_mps2: V3,
}

/// Random streams, one per source of randomness (see the module docs).
#[derive(Debug, Clone)]
struct Streams {
    gyro_white: ChaCha8Rng,
    acc_white: ChaCha8Rng,
    gyro_bias: ChaCha8Rng,
    acc_bias: ChaCha8Rng,
    mag: ChaCha8Rng,
    vibration: ChaCha8Rng,
}

impl Streams {
    fn new(seed: u64) -> Self {
        let stream = |k| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(k);
            r
        };
        Self {
            gyro_white: stream(1),
            acc_white: stream(2),
            gyro_bias: stream(3),
            acc_bias: stream(4),
            mag: stream(5),
            vibration: stream(6),
        }
    }
}

/// The generator of a scenario: an iterator of [`TruthSample`]s, `seq` from 0, device time
/// from 0.
#[derive(Debug, Clone)]
pub struct ScenarioSynth {
    spec: ScenarioSpec,
    attitude: AttitudeTimeline,
    count: u64,
    next_index: u64,
    gyro_bias: BiasProcess,
    acc_bias: BiasProcess,
    streams: Streams,
}

impl ScenarioSynth {
    /// Checks `spec` (its own rate and its noise) and builds the generator for `duration_s`
    /// seconds from `seed`.
    pub fn new(spec: ScenarioSpec, seed: u64, duration_s: f64) -> Result<Self, ScenarioError> {
        let value = |m: String| ScenarioError::Value(m);
        if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= super::MAX_RATE_HZ) {
            return Err(value(format!(
                "rate_hz = {} is out of range: 0 < rate ≤ 2000 Hz",
                spec.rate_hz
            )));
        }
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(value(format!(
                "duration_s = {duration_s} must be finite and ≥ 0"
            )));
        }
        if !(spec.gravity_mps2.is_finite() && spec.gravity_mps2 >= 0.0) {
            return Err(value(format!(
                "gravity_mps2 = {} must be finite and ≥ 0",
                spec.gravity_mps2
            )));
        }
        if !spec.initial_rpy_deg.iter().all(|v| v.is_finite()) {
            return Err(value("initial_rpy_deg must be finite".into()));
        }
        spec.gyro.check("gyro").map_err(value)?;
        spec.acc.check("acc").map_err(value)?;
        spec.vibration.check().map_err(value)?;
        if let Some(mag) = &spec.mag {
            mag.check().map_err(value)?;
        }
        for (i, e) in spec.translation.iter().enumerate() {
            e.check(i)?;
        }
        let initial = quat_from_rpy(spec.initial_rpy_deg.map(f64::to_radians));
        let attitude = AttitudeTimeline::new(initial, &spec.rotation)?;
        let mut streams = Streams::new(seed);
        let dt = 1.0 / spec.rate_hz;
        let gyro_bias = BiasProcess::new(&spec.gyro, dt, &mut streams.gyro_bias);
        let acc_bias = BiasProcess::new(&spec.acc, dt, &mut streams.acc_bias);
        Ok(Self {
            count: (duration_s * spec.rate_hz).round() as u64,
            spec,
            attitude,
            next_index: 0,
            gyro_bias,
            acc_bias,
            streams,
        })
    }

    /// The scenario in use.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// How many samples the run has.
    pub fn len(&self) -> u64 {
        self.count
    }

    /// Whether the run has no samples.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The rotation's segment boundaries, s (where the body rate may jump).
    pub fn boundaries_s(&self) -> Vec<f64> {
        self.attitude.boundaries_s()
    }

    /// Device time of sample `k`, ns.
    pub fn t_device_ns(&self, k: u64) -> u64 {
        (k as f64 * 1e9 / self.spec.rate_hz).round() as u64
    }

    /// The noise-free truth at `t` seconds.
    pub fn truth_at(&self, t: f64) -> Truth {
        let (q, rate_radps) = self.attitude.at(t);
        let kinematics = kinematics_at(&self.spec.translation, t);
        let mut f = kinematics.a;
        f[2] += self.spec.gravity_mps2;
        Truth {
            q,
            rate_radps,
            kinematics,
            specific_force_mps2: rotate(conj(q), f),
        }
    }

    /// The next sample with its truth, or `None` at the end.
    pub fn next_truth(&mut self) -> Option<TruthSample> {
        if self.next_index >= self.count {
            return None;
        }
        let k = self.next_index;
        self.next_index += 1;
        let t_device_ns = self.t_device_ns(k);
        let t = t_device_ns as f64 * 1e-9;
        let truth = self.truth_at(t);
        let rate = self.spec.rate_hz;
        let (gyro_bias, acc_bias) = (self.gyro_bias.value(), self.acc_bias.value());
        let (acc_tone, gyro_tone) = self.spec.vibration.tones_at(t);
        let vib = &self.spec.vibration;
        let (acc_broad, gyro_broad) = if vib.on(t) {
            (vib.acc_broadband_std_mps2, vib.gyro_broadband_std_radps)
        } else {
            (0.0, 0.0)
        };
        let gyro_white = self.spec.gyro.noise_density * rate.sqrt();
        let acc_white = self.spec.acc.noise_density * rate.sqrt();
        let s = &mut self.streams;
        let mut gyro = [0.0; 3];
        let mut acc = [0.0; 3];
        for i in 0..3 {
            gyro[i] = truth.rate_radps[i] * (1.0 + self.spec.gyro.scale_error[i])
                + gyro_bias[i]
                + gyro_tone[i]
                + draw(&mut s.gyro_white, gyro_white)
                + draw(&mut s.vibration, gyro_broad);
            acc[i] = truth.specific_force_mps2[i] * (1.0 + self.spec.acc.scale_error[i])
                + acc_bias[i]
                + acc_tone[i]
                + draw(&mut s.acc_white, acc_white)
                + draw(&mut s.vibration, acc_broad);
        }
        let mut flags = SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE;
        let mut mag_au = [0.0; 3];
        if let Some(mag) = &self.spec.mag {
            let (d_world, d_body) = mag.disturbance_at(t);
            let world: V3 = std::array::from_fn(|i| mag.field_enu_au[i] + d_world[i]);
            let thrust = (truth.specific_force_mps2[2] / self.spec.gravity_mps2).max(0.0);
            let body = mag.distort(rotate(conj(truth.q), world), thrust);
            for i in 0..3 {
                mag_au[i] = body[i] + d_body[i] + draw(&mut s.mag, mag.noise_std_au);
            }
            flags |= SampleFlags::MAG;
        }
        self.gyro_bias.step(&mut s.gyro_bias);
        self.acc_bias.step(&mut s.acc_bias);
        Some(TruthSample {
            sample: ImuSample {
                seq: k,
                t_device_ns,
                t_host_ns: 0,
                acc_mps2: acc,
                gyro_radps: gyro,
                mag_au,
                reference_q: truth.q,
                temperature_c: 0.0,
                status_word: 0,
                flags,
                t_host_measured_ns: 0,
            },
            gyro_bias_radps: gyro_bias,
            acc_bias_mps2: acc_bias,
        })
    }
}

impl Iterator for ScenarioSynth {
    type Item = TruthSample;

    fn next(&mut self) -> Option<TruthSample> {
        self.next_truth()
    }
}

/// `std`·N(0, 1), drawing nothing when `std` is 0 (so an unused stream stays untouched).
fn draw(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    if std == 0.0 {
        0.0
    } else {
        std * normal(rng)
    }
}

#[cfg(test)]
mod tests {
    use super::super::catalog::hard_set;
    use super::super::sensor::{MagModel, SensorModel, Vibration};
    use super::*;
    use shared::frames::quat_mul;

    /// The scenario without noise, bias or vibration (the magnetometer's field kept).
    fn noise_free(mut spec: ScenarioSpec, rate_hz: f64) -> ScenarioSpec {
        spec.gyro = SensorModel::default();
        spec.acc = SensorModel::default();
        spec.vibration = Vibration::default();
        if let Some(m) = &mut spec.mag {
            m.noise_std_au = 0.0;
        }
        spec.rate_hz = rate_hz;
        spec
    }

    fn generator(spec: ScenarioSpec, seed: u64) -> ScenarioSynth {
        let d = spec.duration_s;
        ScenarioSynth::new(spec, seed, d).unwrap()
    }

    #[test]
    fn the_gyro_is_the_derivative_of_the_truth_quaternion_in_every_scenario() {
        let h = 1e-6;
        for (name, spec) in hard_set() {
            let g = generator(noise_free(spec, 100.0), 1);
            let boundaries = g.boundaries_s();
            let mut checked = 0;
            for s in g.clone() {
                let t = s.sample.t_device_ns as f64 * 1e-9;
                if t < h || boundaries.iter().any(|b| (t - b).abs() < 2.0 * h) {
                    continue;
                }
                let (a, b) = (g.truth_at(t - h).q, g.truth_at(t + h).q);
                let q = s.sample.reference_q;
                let dq: Quat = std::array::from_fn(|i| (b[i] - a[i]) / (2.0 * h));
                let w = quat_mul(conj(q), dq);
                for k in 0..3 {
                    let err = (2.0 * w[k + 1] - s.sample.gyro_radps[k]).abs();
                    assert!(err < 1e-6, "{name} t {t}: axis {k} off by {err} rad/s");
                }
                checked += 1;
            }
            assert!(checked > 3000, "{name}: {checked}");
        }
    }

    #[test]
    fn the_accelerometer_is_the_specific_force_of_the_position_trajectory() {
        for (name, spec) in hard_set() {
            // Impacts last milliseconds: sample them finely and difference them finely.
            let (rate, h) = if name == "impacts" {
                (1000.0, 2e-5)
            } else {
                (100.0, 1e-3)
            };
            let g = generator(noise_free(spec, rate), 1);
            let gravity = g.spec().gravity_mps2;
            let edges: Vec<f64> = g
                .spec()
                .translation
                .iter()
                .flat_map(|e| <[f64; 2]>::from(e.span_s()))
                .collect();
            for s in g.clone() {
                let t = s.sample.t_device_ns as f64 * 1e-9;
                if edges.iter().any(|e| (t - e).abs() < 2.0 * h) {
                    continue; // the acceleration may jump or kink there
                }
                let p = |t| g.truth_at(t).kinematics.p;
                let (a, b, c) = (p(t - h), p(t), p(t + h));
                let mut f: V3 = std::array::from_fn(|i| (a[i] - 2.0 * b[i] + c[i]) / (h * h));
                f[2] += gravity;
                let expected = rotate(conj(s.sample.reference_q), f);
                for (k, (want, got)) in expected.iter().zip(s.sample.acc_mps2).enumerate() {
                    assert!(
                        (want - got).abs() < 1e-3 * (1.0 + want.abs()),
                        "{name} t {t}: axis {k}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_bits_and_another_seed_other_noise() {
        for (name, spec) in hard_set() {
            let mut spec = spec;
            spec.duration_s = 3.0;
            let a: Vec<_> = generator(spec.clone(), 9).collect();
            let b: Vec<_> = generator(spec.clone(), 9).collect();
            assert_eq!(a, b, "{name}");
            let c: Vec<_> = generator(spec, 10).collect();
            assert_ne!(a[100].sample.gyro_radps, c[100].sample.gyro_radps, "{name}");
            assert_eq!(
                a[100].sample.reference_q, c[100].sample.reference_q,
                "{name}"
            );
        }
    }

    #[test]
    fn adding_a_magnetometer_leaves_the_gyro_and_accelerometer_numbers_alone() {
        let (_, mut spec) = hard_set().remove(0);
        spec.duration_s = 2.0;
        let without: Vec<_> = generator(spec.clone(), 4).collect();
        spec.mag = Some(MagModel::default());
        let with: Vec<_> = generator(spec, 4).collect();
        for (a, b) in without.iter().zip(&with) {
            assert_eq!(a.sample.gyro_radps, b.sample.gyro_radps);
            assert_eq!(a.sample.acc_mps2, b.sample.acc_mps2);
            assert!(b.sample.has(SampleFlags::MAG) && !a.sample.has(SampleFlags::MAG));
        }
    }

    #[test]
    fn the_field_is_distorted_by_the_known_soft_and_hard_iron_and_the_motors_follow_the_thrust() {
        use super::super::catalog::{
            mag_calibration, CALIBRATION_HARD_IRON_AU, CALIBRATION_SOFT_IRON,
        };
        // GIVEN the calibration profile without noise, and the same with motors.
        let clean = noise_free(mag_calibration(), 50.0);
        let mut motors = clean.clone();
        let k = [0.0, 0.0, 0.1];
        if let Some(m) = &mut motors.mag {
            m.motor_current_au = k;
        }
        let mut undistorted = clean.clone();
        undistorted.mag = Some(MagModel {
            noise_std_au: 0.0,
            ..MagModel::default()
        });
        let a: Vec<_> = generator(clean, 1).collect();
        let b: Vec<_> = generator(motors, 1).collect();
        let u: Vec<_> = generator(undistorted, 1).collect();
        for ((a, b), u) in a.iter().zip(&b).zip(&u) {
            let (m, raw) = (u.sample.mag_au, a.sample.mag_au);
            let s = &CALIBRATION_SOFT_IRON;
            for i in 0..3 {
                // THEN raw = S·m + o, and the motors add k·(f_z/g) on top.
                let expected =
                    s[i][0] * m[0] + s[i][1] * m[1] + s[i][2] * m[2] + CALIBRATION_HARD_IRON_AU[i];
                assert!((raw[i] - expected).abs() < 1e-12);
                let thrust = (a.sample.acc_mps2[2] / 9.80665).max(0.0);
                assert!((b.sample.mag_au[i] - raw[i] - k[i] * thrust).abs() < 1e-12);
            }
            assert_eq!(a.sample.gyro_radps, u.sample.gyro_radps);
        }
    }

    #[test]
    fn a_scale_error_multiplies_the_truth() {
        let mut spec = noise_free(super::super::catalog::six_position(), 50.0);
        let truth: Vec<_> = generator(spec.clone(), 1).collect();
        spec.acc.scale_error = [0.01, -0.02, 0.03];
        let scaled: Vec<_> = generator(spec, 1).collect();
        for (t, s) in truth.iter().zip(&scaled) {
            for (i, e) in [0.01, -0.02, 0.03].iter().enumerate() {
                assert!((s.sample.acc_mps2[i] - t.sample.acc_mps2[i] * (1.0 + e)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_truth_does_not_depend_on_the_sample_rate() {
        for (name, spec) in hard_set() {
            let slow: Vec<_> = generator(noise_free(spec.clone(), 100.0), 1).collect();
            let fast: Vec<_> = generator(noise_free(spec, 1000.0), 1).collect();
            for k in (0..slow.len()).step_by(97) {
                let (a, b) = (&slow[k].sample, &fast[10 * k].sample);
                assert_eq!(a.t_device_ns, b.t_device_ns);
                assert_eq!(a.reference_q, b.reference_q, "{name}");
                assert_eq!(a.gyro_radps, b.gyro_radps, "{name}");
            }
        }
    }

    #[test]
    fn out_of_range_values_are_refused_with_their_name() {
        let mut spec = ScenarioSpec {
            rate_hz: 4000.0,
            ..Default::default()
        };
        let e = ScenarioSynth::new(spec.clone(), 1, 1.0).unwrap_err();
        assert!(e.to_string().contains("rate_hz"), "{e}");
        spec.rate_hz = 100.0;
        spec.gyro.noise_density = -1.0;
        let e = ScenarioSynth::new(spec, 1, 1.0).unwrap_err();
        assert!(e.to_string().contains("gyro.noise_density"), "{e}");
    }
}
