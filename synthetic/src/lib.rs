//! The synthetic IMU: the paper's simulations 1 and 2 exactly, and a general generator.
//!
//! Truth is a set of sinusoids per Z-Y′-X″ angle; the gyro reads the exact body rate of that
//! motion plus a constant bias and white noise; the accelerometer reads gravity's specific force
//! in the body frame plus optional rotor vibration and white noise. Each sample carries the true
//! attitude in its reference fields, so the truth is recorded with the data.
//!
//! The paper's angles θ = φ = γ = (π/18)·sin(2π·t) map to roll = γ, pitch = −θ, yaw = φ in the
//! MTi convention (see `shared::frames`), so its simulations come out of the general generator
//! with no special case; a test checks the rates and accelerations against the paper's eq. 4 and
//! eq. 10.
//!
//! ```
//! use synthetic::{Profile, Synthetic, SyntheticConfig};
//! let cfg = SyntheticConfig { profile: Profile::PaperSim1, duration_s: 1.0, ..Default::default() };
//! let samples: Vec<_> = Synthetic::new(&cfg).unwrap().collect();
//! assert_eq!(samples.len(), 100);
//! ```
//!
//! **Scenarios** ([`scenario`], [`motion`], [`sensor`], [`catalog`]): a second generator whose
//! truth is defined by the body's angular rate and its position, not by Euler angles, so it
//! goes through any attitude (loops, flips, pitch ±90°), with linear acceleration, rotor
//! vibration, bias drift and an optional magnetometer. The hard set (`flips`, `yaw-spins`,
//! `tumble`, `rotor-vibration`, `dash`, `banked-turn`, `impacts`, `bias-drift`, `mag-turns`,
//! `mag-disturbed`) and a `static` recording of known noise are named profiles; `scenario`
//! takes one from `[reader.synthetic.scenario]`. [`Generator`] runs either kind.
//!
//! ```
//! use synthetic::{Generator, Profile, SyntheticConfig};
//! let cfg = SyntheticConfig { profile: Profile::Flips, duration_s: 0.5, ..Default::default() };
//! let samples: Vec<_> = Generator::new(&cfg).unwrap().collect();
//! assert_eq!(samples.len(), 200); // the scenario's 400 Hz
//! ```

pub mod catalog;
pub mod motion;
pub mod scenario;
pub mod sensor;

pub use scenario::{ScenarioError, ScenarioSpec, ScenarioSynth, TruthSample};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use shared::frames::{body_rate_from_euler_rates, quat_from_rpy, up_in_body};
use shared::{ImuSample, SampleFlags};
use std::f64::consts::{PI, TAU};

/// Highest supported sample rate, Hz.
pub const MAX_RATE_HZ: f64 = 2000.0;

/// A named motion and noise set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// The paper's simulation 1: no vibration, accelerometer noise variance 0.0005 (m/s²)².
    PaperSim1,
    /// The paper's simulation 2: vibration, accelerometer noise variance 0.01 (m/s²)².
    #[default]
    PaperSim2,
    /// The `[reader.synthetic.custom]` motion and noise.
    Custom,
    /// The `[reader.synthetic.scenario]` motion model (body rate and position).
    Scenario,
    /// Hard set: pitch loop, 180° rolls, pitch ±90° held, barrel roll, flips (40 s).
    Flips,
    /// Hard set: full yaw turns at 360 °/s, 720 °/s spins tilted, turns while pitching (40 s).
    YawSpins,
    /// Hard set: three non-commuting rotations at once, up to ~25 rad/s (36 s).
    Tumble,
    /// Hard set: rotor tones 87–261 Hz (aliased), gyro tones, broadband vibration (40 s).
    RotorVibration,
    /// Hard set: sustained linear accelerations of 5–8 m/s² (40 s).
    Dash,
    /// Hard set: coordinated turns at 30° and 45° bank, 12 m/s (41 s).
    BankedTurn,
    /// Hard set: impacts of 5–30 g lasting 2–8 ms (36 s).
    Impacts,
    /// Hard set: gyro turn-on bias (4, −5, 3) °/s and a fast Markov drift (60 s).
    BiasDrift,
    /// Hard set, with magnetometer: full yaw turns, tilts, inverted, no disturbance (40 s).
    MagTurns,
    /// Hard set, with magnetometer: world- and body-frame magnetic disturbances (50 s).
    MagDisturbed,
    /// Hard set: hover under strong rotor vibration present from the first sample (60 s).
    VibrationStart,
    /// Hard set: 10 min of hover under strong vibration with a drifting gyro bias (600 s).
    LongHover,
    /// Hard set: coordinated turns held 40 s at 45° bank and 30 s at 30° (92 s).
    LongTurns,
    /// At rest with known gyro and accelerometer noise, for `attitude tune` (100 Hz, 1 h).
    Static,
    /// Magnetometer calibration by hand: full rolls at every pitch, hard iron 30 % of the
    /// field, soft iron ±15 % (52 s), for `attitude calibrate mag`.
    MagCalibration,
    /// `mag-turns` with the magnetometer of `mag-calibration` (40 s): its heading test.
    MagDistorted,
    /// The six-position test and four poses between, 5 s still each; accelerometer bias
    /// 0.2 m/s² and scale error 1 % per axis (70 s), for `attitude calibrate imu`.
    SixPosition,
}

impl Profile {
    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            Profile::PaperSim1 => "paper-sim1",
            Profile::PaperSim2 => "paper-sim2",
            Profile::Custom => "custom",
            Profile::Scenario => "scenario",
            Profile::Flips => "flips",
            Profile::YawSpins => "yaw-spins",
            Profile::Tumble => "tumble",
            Profile::RotorVibration => "rotor-vibration",
            Profile::Dash => "dash",
            Profile::BankedTurn => "banked-turn",
            Profile::Impacts => "impacts",
            Profile::BiasDrift => "bias-drift",
            Profile::MagTurns => "mag-turns",
            Profile::MagDisturbed => "mag-disturbed",
            Profile::VibrationStart => "vibration-start",
            Profile::LongHover => "long-hover",
            Profile::LongTurns => "long-turns",
            Profile::Static => "static",
            Profile::MagCalibration => "mag-calibration",
            Profile::MagDistorted => "mag-distorted",
            Profile::SixPosition => "six-position",
        }
    }

    /// The profiles of the hard synthetic set, in order.
    pub const HARD_SET: [Profile; 13] = [
        Profile::Flips,
        Profile::YawSpins,
        Profile::Tumble,
        Profile::RotorVibration,
        Profile::Dash,
        Profile::BankedTurn,
        Profile::Impacts,
        Profile::BiasDrift,
        Profile::MagTurns,
        Profile::MagDisturbed,
        Profile::VibrationStart,
        Profile::LongHover,
        Profile::LongTurns,
    ];

    /// The scenario a motion-model profile stands for (`scenario`: the configured one);
    /// `None` for the Euler-angle profiles (`paper-sim1`, `paper-sim2`, `custom`).
    pub fn scenario(self, configured: &ScenarioSpec) -> Option<ScenarioSpec> {
        use catalog::*;
        Some(match self {
            Profile::PaperSim1 | Profile::PaperSim2 | Profile::Custom => return None,
            Profile::Scenario => configured.clone(),
            Profile::Flips => flips(),
            Profile::YawSpins => yaw_spins(),
            Profile::Tumble => tumble(),
            Profile::RotorVibration => rotor_vibration(),
            Profile::Dash => dash(),
            Profile::BankedTurn => banked_turn(),
            Profile::Impacts => impacts(),
            Profile::BiasDrift => bias_drift(),
            Profile::MagTurns => mag_turns(),
            Profile::MagDisturbed => mag_disturbed(),
            Profile::VibrationStart => vibration_start(),
            Profile::LongHover => long_hover(),
            Profile::LongTurns => long_turns(),
            Profile::MagCalibration => mag_calibration(),
            Profile::MagDistorted => mag_distorted(),
            Profile::SixPosition => six_position(),
            Profile::Static => {
                let (gyro, acc) = static_noise();
                static_recording(gyro, acc)
            }
        })
    }

    /// Whether this profile runs the motion-model generator.
    pub fn is_scenario(self) -> bool {
        !matches!(
            self,
            Profile::PaperSim1 | Profile::PaperSim2 | Profile::Custom
        )
    }
}

/// One sinusoid `amplitude·sin(2π·frequency·t + phase)` added to one angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sinusoid {
    /// Which angle: `roll`, `pitch` or `yaw`.
    pub axis: Axis,
    /// Amplitude, degrees.
    pub amplitude_deg: f64,
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// Phase, degrees. Default 0.
    #[serde(default)]
    pub phase_deg: f64,
}

/// An attitude angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Axis {
    /// Roll (about x forward).
    Roll,
    /// Pitch (about y left; positive nose down, as the MTi).
    Pitch,
    /// Yaw (about z up).
    Yaw,
}

/// The general generator's motion and sensor model (`[reader.synthetic.custom]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionSpec {
    /// Sample rate, Hz (0 < rate ≤ 2000). Default 100.
    pub rate_hz: f64,
    /// Motion: any number of sinusoids on any angle. Default: none (level and still).
    pub motion: Vec<Sinusoid>,
    /// Accelerometer white noise, standard deviation per axis, m/s². Default 0.
    pub acc_noise_std_mps2: f64,
    /// Gyro white noise, standard deviation per axis, rad/s. Default 0.
    pub gyro_noise_std_radps: f64,
    /// Constant gyro bias per body axis, rad/s. Default 0.
    pub gyro_bias_radps: [f64; 3],
    /// Rotor vibration: amplitude of a sinusoidal specific force on every body axis, m/s².
    /// Default 0.
    pub vibration_amplitude_mps2: f64,
    /// Rotor vibration frequency, Hz. Default 80.
    pub vibration_frequency_hz: f64,
    /// Gravity magnitude, m/s². Default 9.80665.
    pub gravity_mps2: f64,
}

impl Default for MotionSpec {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            motion: Vec::new(),
            acc_noise_std_mps2: 0.0,
            gyro_noise_std_radps: 0.0,
            gyro_bias_radps: [0.0; 3],
            vibration_amplitude_mps2: 0.0,
            vibration_frequency_hz: 80.0,
            gravity_mps2: shared::frames::STANDARD_GRAVITY_MPS2,
        }
    }
}

impl MotionSpec {
    /// The paper's simulations (section 1.3): all three angles (π/18)·sin(2π·1 Hz·t); noise
    /// variances 0.0005 (gyro) and 0.0005 or 0.01 (accelerometer); a gyro bias of π/540 rad/s on
    /// each of the paper's axes (paper z = right = −body y, hence the sign).
    pub fn paper(accelerometer_noise_var: f64) -> Self {
        let amplitude_deg = (PI / 18.0).to_degrees();
        let sine = |axis, sign: f64| Sinusoid {
            axis,
            amplitude_deg: sign * amplitude_deg,
            frequency_hz: 1.0,
            phase_deg: 0.0,
        };
        let b = PI / 540.0;
        Self {
            rate_hz: 100.0,
            // roll = γ, pitch = −θ, yaw = φ.
            motion: vec![
                sine(Axis::Roll, 1.0),
                sine(Axis::Pitch, -1.0),
                sine(Axis::Yaw, 1.0),
            ],
            acc_noise_std_mps2: accelerometer_noise_var.sqrt(),
            gyro_noise_std_radps: 0.0005f64.sqrt(),
            gyro_bias_radps: [b, -b, b],
            vibration_amplitude_mps2: 0.0,
            vibration_frequency_hz: 80.0,
            gravity_mps2: shared::frames::STANDARD_GRAVITY_MPS2,
        }
    }
}

/// `[reader.synthetic]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {
    /// Which motion and noise. Default `paper-sim2`.
    pub profile: Profile,
    /// Random seed of the noise. Default 1.
    pub seed: u64,
    /// Sample rate override, Hz, 0 < rate ≤ 2000. Default: none (the profile's own rate; 100
    /// for the paper's).
    pub rate_hz: Option<f64>,
    /// How long to generate, s (finite, ≥ 0). Default 10 (a named scenario chosen with `--profile` runs for
    /// its own length unless `--duration` is given).
    pub duration_s: f64,
    /// Pace samples to real time (true, default) or emit them as fast as possible.
    pub realtime: bool,
    /// The motion of the `custom` profile.
    pub custom: MotionSpec,
    /// The motion model of the `scenario` profile (`[reader.synthetic.scenario]`). Default: at
    /// rest, noise-free, 400 Hz.
    pub scenario: ScenarioSpec,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            profile: Profile::PaperSim2,
            seed: 1,
            rate_hz: None,
            duration_s: 10.0,
            realtime: true,
            custom: MotionSpec::default(),
            scenario: ScenarioSpec::default(),
        }
    }
}

impl SyntheticConfig {
    /// The Euler-angle motion and noise this configuration stands for, rate override applied
    /// (for a scenario profile, which this generator does not run: the `custom` one).
    pub fn spec(&self) -> MotionSpec {
        let mut spec = match self.profile {
            Profile::PaperSim1 => MotionSpec::paper(0.0005),
            Profile::PaperSim2 => MotionSpec::paper(0.01),
            _ => self.custom.clone(),
        };
        if let Some(rate) = self.rate_hz {
            spec.rate_hz = rate;
        }
        spec
    }

    /// The scenario of a motion-model profile, rate override applied; `None` for the
    /// Euler-angle profiles.
    pub fn scenario_spec(&self) -> Option<ScenarioSpec> {
        let mut spec = self.profile.scenario(&self.scenario)?;
        if let Some(rate) = self.rate_hz {
            spec.rate_hz = rate;
        }
        Some(spec)
    }
}

/// A configuration value out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("synthetic.{key} = {value} is out of range: {expected}")]
pub struct SyntheticConfigError {
    /// The key.
    pub key: &'static str,
    /// The value.
    pub value: f64,
    /// What is accepted.
    pub expected: &'static str,
}

/// The generator: an iterator of samples, `seq` from 0, device time from 0.
#[derive(Debug, Clone)]
pub struct Synthetic {
    spec: MotionSpec,
    rng: ChaCha8Rng,
    next_index: u64,
    count: u64,
}

impl Synthetic {
    /// Checks the configuration and builds the generator.
    pub fn new(cfg: &SyntheticConfig) -> Result<Self, SyntheticConfigError> {
        let spec = cfg.spec();
        let err = |key, value, expected| SyntheticConfigError {
            key,
            value,
            expected,
        };
        if cfg.profile.is_scenario() {
            return Err(err(
                "profile",
                f64::NAN,
                "paper-sim1, paper-sim2 or custom here (scenario profiles run in Generator)",
            ));
        }
        if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= MAX_RATE_HZ) {
            return Err(err("rate_hz", spec.rate_hz, "0 < rate ≤ 2000 Hz"));
        }
        if !(cfg.duration_s.is_finite() && cfg.duration_s >= 0.0) {
            return Err(err("duration_s", cfg.duration_s, "finite and ≥ 0 s"));
        }
        for (key, v) in [
            ("acc_noise_std_mps2", spec.acc_noise_std_mps2),
            ("gyro_noise_std_radps", spec.gyro_noise_std_radps),
            ("gravity_mps2", spec.gravity_mps2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(err(key, v, "finite and ≥ 0"));
            }
        }
        let all_finite = spec
            .motion
            .iter()
            .flat_map(|s| [s.amplitude_deg, s.frequency_hz, s.phase_deg])
            .chain(spec.gyro_bias_radps)
            .chain([spec.vibration_amplitude_mps2, spec.vibration_frequency_hz])
            .all(f64::is_finite);
        if !all_finite {
            return Err(err(
                "custom",
                f64::NAN,
                "every motion, bias and vibration value finite",
            ));
        }
        let count = (cfg.duration_s * spec.rate_hz).round() as u64;
        Ok(Self {
            spec,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            next_index: 0,
            count,
        })
    }

    /// The motion and noise in use.
    pub fn spec(&self) -> &MotionSpec {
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

    /// Device time of sample `k`, ns.
    pub fn t_device_ns(&self, k: u64) -> u64 {
        (k as f64 * 1e9 / self.spec.rate_hz).round() as u64
    }

    /// True attitude angles and their rates at `t` seconds.
    pub fn truth(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        let mut rpy = [0.0; 3];
        let mut rpy_dot = [0.0; 3];
        for s in &self.spec.motion {
            let i = match s.axis {
                Axis::Roll => 0,
                Axis::Pitch => 1,
                Axis::Yaw => 2,
            };
            let w = TAU * s.frequency_hz;
            let arg = w * t + s.phase_deg.to_radians();
            let a = s.amplitude_deg.to_radians();
            rpy[i] += a * arg.sin();
            rpy_dot[i] += a * w * arg.cos();
        }
        (rpy, rpy_dot)
    }

    fn noise(&mut self, std: f64) -> f64 {
        if std == 0.0 {
            return 0.0;
        }
        let n: f64 = StandardNormal.sample(&mut self.rng);
        std * n
    }
}

impl Iterator for Synthetic {
    type Item = ImuSample;

    fn next(&mut self) -> Option<ImuSample> {
        if self.next_index >= self.count {
            return None;
        }
        let k = self.next_index;
        self.next_index += 1;
        let t_device_ns = self.t_device_ns(k);
        let t = t_device_ns as f64 * 1e-9;
        let (rpy, rpy_dot) = self.truth(t);
        let q = quat_from_rpy(rpy);
        let up = up_in_body(q);
        let rate = body_rate_from_euler_rates(rpy, rpy_dot);
        let g = self.spec.gravity_mps2;
        let vib =
            self.spec.vibration_amplitude_mps2 * (TAU * self.spec.vibration_frequency_hz * t).sin();
        let (acc_std, gyro_std) = (self.spec.acc_noise_std_mps2, self.spec.gyro_noise_std_radps);
        let mut acc = [0.0; 3];
        for (i, a) in acc.iter_mut().enumerate() {
            *a = g * up[i] + vib + self.noise(acc_std);
        }
        let mut gyro = [0.0; 3];
        for (i, w) in gyro.iter_mut().enumerate() {
            *w = rate[i] + self.spec.gyro_bias_radps[i] + self.noise(gyro_std);
        }
        Some(ImuSample {
            seq: k,
            t_device_ns,
            t_host_ns: 0,
            acc_mps2: acc,
            gyro_radps: gyro,
            mag_au: [0.0; 3],
            reference_q: q,
            temperature_c: 0.0,
            status_word: 0,
            flags: SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE,
            t_host_measured_ns: 0,
        })
    }
}

/// Either generator, as the configuration's profile says: an iterator of samples.
#[derive(Debug, Clone)]
pub enum Generator {
    /// The Euler-angle generator (`paper-sim1`, `paper-sim2`, `custom`).
    Euler(Box<Synthetic>),
    /// The motion-model generator (every other profile).
    Scenario(Box<ScenarioSynth>),
}

/// A synthetic configuration that cannot be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeneratorError {
    /// A value of the Euler-angle generator is out of range.
    #[error(transparent)]
    Config(#[from] SyntheticConfigError),
    /// The scenario is malformed or out of range.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
}

/// A synthetic configuration that cannot be generated is a usage error (exit 2).
impl shared::exit::ExitStatus for GeneratorError {
    fn exit_code(&self) -> Option<u8> {
        Some(shared::exit::USAGE)
    }
}

impl Generator {
    /// Builds the generator the profile asks for, for `cfg.duration_s` seconds.
    pub fn new(cfg: &SyntheticConfig) -> Result<Self, GeneratorError> {
        match cfg.scenario_spec() {
            None => Ok(Self::Euler(Box::new(Synthetic::new(cfg)?))),
            Some(spec) => Ok(Self::Scenario(Box::new(ScenarioSynth::new(
                spec,
                cfg.seed,
                cfg.duration_s,
            )?))),
        }
    }

    /// How many samples the run has.
    pub fn len(&self) -> u64 {
        match self {
            Self::Euler(g) => g.len(),
            Self::Scenario(g) => g.len(),
        }
    }

    /// Whether the run has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The sample rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        match self {
            Self::Euler(g) => g.spec().rate_hz,
            Self::Scenario(g) => g.spec().rate_hz,
        }
    }

    /// Whether the samples carry a magnetic field.
    pub fn has_mag(&self) -> bool {
        matches!(self, Self::Scenario(g) if g.spec().mag.is_some())
    }

    /// The next sample with the bias truth in it.
    pub fn next_truth(&mut self) -> Option<TruthSample> {
        let mut truth = match self {
            Self::Euler(g) => {
                let bias = g.spec().gyro_bias_radps;
                g.next().map(|sample| TruthSample {
                    sample,
                    gyro_bias_radps: bias,
                    acc_bias_mps2: [0.0; 3],
                })
            }
            Self::Scenario(g) => g.next_truth(),
        }?;
        as_device_output(&mut truth.sample);
        Some(truth)
    }
}

/// Rounds what a sample measures to `f32`, as a device delivers it: the MTi sends `Float32`
/// (Xbus), a MAVLink autopilot `float` fields. The fuser then sees exactly the kind of input a
/// real source gives it (still as `f64`), and a recording of the synthetic IMU compresses as one
/// of the device does: the 29 low mantissa bits of an `f64` computed from noise are noise to zstd
/// (BENCHMARKS.md, "Recording size").
fn as_device_output(s: &mut ImuSample) {
    let round = |v: &mut f64| *v = f64::from(*v as f32);
    s.acc_mps2.iter_mut().for_each(round);
    s.gyro_radps.iter_mut().for_each(round);
    s.mag_au.iter_mut().for_each(round);
    s.reference_q.iter_mut().for_each(round);
    round(&mut s.temperature_c);
}

impl Iterator for Generator {
    type Item = ImuSample;

    fn next(&mut self) -> Option<ImuSample> {
        self.next_truth().map(|t| t.sample)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::body_to_paper;

    /// The paper's eq. 4: body rates (paper axes) from Euler rates [θ̇, φ̇, γ̇].
    fn paper_eq4(th: f64, ga: f64, rates: [f64; 3]) -> [f64; 3] {
        let (st, ct) = th.sin_cos();
        let (sg, cg) = ga.sin_cos();
        [
            st * rates[1] + rates[2],
            sg * rates[0] + ct * cg * rates[1],
            cg * rates[0] - ct * sg * rates[1],
        ]
    }

    #[test]
    fn paper_profiles_reproduce_equations_4_and_10_exactly() {
        // GIVEN a noise-free, bias-free version of the paper's motion.
        let mut spec = MotionSpec::paper(0.0);
        spec.gyro_noise_std_radps = 0.0;
        spec.gyro_bias_radps = [0.0; 3];
        let cfg = SyntheticConfig {
            profile: Profile::Custom,
            custom: spec,
            duration_s: 2.0,
            ..Default::default()
        };
        let gen = Synthetic::new(&cfg).unwrap();
        let a = PI / 18.0;
        for s in gen {
            let t = s.t_device_ns as f64 * 1e-9;
            // The paper's truth: θ = φ = γ = a·sin(2πt).
            let ang = a * (TAU * t).sin();
            let rate = a * TAU * (TAU * t).cos();
            let w_paper = paper_eq4(ang, ang, [rate, rate, rate]);
            let g = 9.80665;
            let acc_paper = [
                g * ang.sin(),
                g * ang.cos() * ang.cos(),
                -g * ang.cos() * ang.sin(),
            ];
            let (w, f) = (body_to_paper(s.gyro_radps), body_to_paper(s.acc_mps2));
            for i in 0..3 {
                assert!(
                    (w[i] - w_paper[i]).abs() < 1e-12,
                    "t {t}: {w:?} vs {w_paper:?}"
                );
                assert!(
                    (f[i] - acc_paper[i]).abs() < 1e-12,
                    "t {t}: {f:?} vs {acc_paper:?}"
                );
            }
        }
    }

    #[test]
    fn paper_profiles_have_the_papers_noise_and_bias() {
        let sim2 = SyntheticConfig::default().spec();
        assert!((sim2.acc_noise_std_mps2.powi(2) - 0.01).abs() < 1e-15);
        assert!((sim2.gyro_noise_std_radps.powi(2) - 0.0005).abs() < 1e-15);
        let b_paper = body_to_paper(sim2.gyro_bias_radps);
        assert!(
            b_paper.iter().all(|b| (b - PI / 540.0).abs() < 1e-15),
            "{b_paper:?}"
        );
        let sim1 = SyntheticConfig {
            profile: Profile::PaperSim1,
            ..Default::default()
        };
        assert!((sim1.spec().acc_noise_std_mps2.powi(2) - 0.0005).abs() < 1e-15);
        assert_eq!(sim1.spec().rate_hz, 100.0);
    }

    #[test]
    fn same_seed_same_samples_other_seed_other_noise() {
        let cfg = SyntheticConfig {
            duration_s: 1.0,
            ..Default::default()
        };
        let a: Vec<_> = Synthetic::new(&cfg).unwrap().collect();
        let b: Vec<_> = Synthetic::new(&cfg).unwrap().collect();
        assert_eq!(a, b);
        let c: Vec<_> = Synthetic::new(&SyntheticConfig { seed: 2, ..cfg })
            .unwrap()
            .collect();
        assert_ne!(a[5].acc_mps2, c[5].acc_mps2);
    }

    #[test]
    fn rate_override_sets_count_and_device_time() {
        let cfg = SyntheticConfig {
            rate_hz: Some(1000.0),
            duration_s: 0.5,
            ..Default::default()
        };
        let v: Vec<_> = Synthetic::new(&cfg).unwrap().collect();
        assert_eq!(v.len(), 500);
        assert_eq!(v[1].t_device_ns - v[0].t_device_ns, 1_000_000);
        assert!(v.iter().enumerate().all(|(i, s)| s.seq == i as u64));
    }

    #[test]
    fn out_of_range_rate_is_rejected_by_name() {
        let cfg = SyntheticConfig {
            rate_hz: Some(5000.0),
            ..Default::default()
        };
        let e = Synthetic::new(&cfg).unwrap_err();
        assert!(e.to_string().contains("rate_hz"), "{e}");
    }
}
