//! What the sensors add to the truth: white noise, turn-on bias, bias drift (first-order
//! Gauss–Markov, bias instability, random walk), rotor vibration and the magnetometer's field
//! with its disturbances.
//!
//! Noise is given as the densities an Allan-variance analysis reads (independent of the sample
//! rate): white noise density N (per-sample std = N·√rate), bias instability B (the Allan
//! deviation's flat floor is √(2 ln 2/π)·B ≈ 0.664·B), random walk K (the bias's std grows as
//! K·√t). Bias instability is flicker (1/f) noise, made as the sum of first-order Gauss–Markov
//! processes with correlation times spaced three per decade, each of variance B²·ln(r)/π
//! (r = the spacing ratio), whose two-sided power spectral density adds up to B²/(2πf) in the
//! band; the Allan deviation is within about 5 % of the floor from 3× the shortest to a tenth of
//! the longest correlation time.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use shared::frames::V3;
use std::f64::consts::{PI, TAU};

use super::motion::Frame;

/// The Allan deviation floor of bias instability B is this times B.
pub const FLICKER_FLOOR_FACTOR: f64 = 0.664_282_636_459_745_2; // √(2·ln 2/π)

/// Noise and bias of one three-axis sensor. Units: rad/s for a gyro, m/s² for an accelerometer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// White noise density, unit/√Hz (gyro: angle random walk, rad/s/√Hz = rad/√s;
    /// accelerometer: velocity random walk, m/s²/√Hz = m/s/√s). Default 0.
    pub noise_density: f64,
    /// Turn-on bias per body axis, unit. Default 0.
    pub bias: V3,
    /// Random part of the turn-on bias, std per axis drawn from the seed, unit. Default 0.
    pub bias_std: f64,
    /// First-order Gauss–Markov bias drift: stationary std, unit. Default 0.
    pub markov_std: f64,
    /// Its correlation time, s (> 0). Default 60.
    pub markov_tau_s: f64,
    /// Bias instability B, unit (flicker noise between the two correlation times below).
    /// Default 0.
    pub bias_instability: f64,
    /// Shortest and longest correlation time of the flicker noise, s. Default [1, 1000].
    pub bias_instability_tau_s: [f64; 2],
    /// Bias random walk K, unit/√s (gyro: rate random walk). Default 0.
    pub random_walk: f64,
    /// Scale error per body axis, a fraction: the sensor reads (1 + e)·the truth. Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub scale_error: V3,
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            noise_density: 0.0,
            bias: [0.0; 3],
            bias_std: 0.0,
            markov_std: 0.0,
            markov_tau_s: 60.0,
            bias_instability: 0.0,
            bias_instability_tau_s: [1.0, 1000.0],
            random_walk: 0.0,
            scale_error: [0.0; 3],
        }
    }
}

impl SensorModel {
    /// Checks the values; `name` says which sensor in the message.
    pub fn check(&self, name: &'static str) -> Result<(), String> {
        let nonneg = [
            ("noise_density", self.noise_density),
            ("bias_std", self.bias_std),
            ("markov_std", self.markov_std),
            ("bias_instability", self.bias_instability),
            ("random_walk", self.random_walk),
        ];
        for (key, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name}.{key} = {v} must be finite and ≥ 0"));
            }
        }
        if !self
            .scale_error
            .iter()
            .all(|e| e.is_finite() && e.abs() <= 0.5)
        {
            return Err(format!(
                "{name}.scale_error = {:?} must be finite, each from −0.5 to 0.5",
                self.scale_error
            ));
        }
        if !self.bias.iter().all(|b| b.is_finite()) {
            return Err(format!("{name}.bias = {:?} must be finite", self.bias));
        }
        if !(self.markov_tau_s.is_finite() && self.markov_tau_s > 0.0) {
            return Err(format!(
                "{name}.markov_tau_s = {} must be finite and > 0",
                self.markov_tau_s
            ));
        }
        let [lo, hi] = self.bias_instability_tau_s;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
            return Err(format!(
                "{name}.bias_instability_tau_s = [{lo}, {hi}] must be finite with 0 < min ≤ max"
            ));
        }
        Ok(())
    }

    /// The flicker noise's Gauss–Markov poles: (correlation time s, stationary std).
    fn flicker_poles(&self) -> Vec<(f64, f64)> {
        if self.bias_instability == 0.0 {
            return Vec::new();
        }
        let [lo, hi] = self.bias_instability_tau_s;
        let decades = (hi / lo).log10();
        let n = (3.0 * decades).ceil().max(1.0) as usize + 1;
        let ratio = if n > 1 {
            (hi / lo).powf(1.0 / (n - 1) as f64)
        } else {
            1.0
        };
        // With a single pole (lo = hi) use the spacing the band would have had at 3 per decade.
        let spacing = if n > 1 { ratio } else { 10f64.powf(1.0 / 3.0) };
        let std = self.bias_instability * (spacing.ln() / PI).sqrt();
        (0..n).map(|k| (lo * ratio.powi(k as i32), std)).collect()
    }
}

/// The evolving bias of one sensor (three axes), stepped once per sample.
#[derive(Debug, Clone)]
pub struct BiasProcess {
    turn_on: V3,
    /// (discrete factor e^(−dt/τ), innovation std, state per axis) for the Markov drift and
    /// every flicker pole.
    markov: Vec<(f64, f64, V3)>,
    walk_std: f64,
    walk: V3,
}

impl BiasProcess {
    /// Draws the turn-on bias and the processes' stationary start from `rng`.
    pub fn new(model: &SensorModel, dt: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut turn_on = model.bias;
        for b in &mut turn_on {
            *b += model.bias_std * normal(rng);
        }
        let mut poles = Vec::new();
        if model.markov_std > 0.0 {
            poles.push((model.markov_tau_s, model.markov_std));
        }
        poles.extend(model.flicker_poles());
        let markov = poles
            .into_iter()
            .map(|(tau, std)| {
                let phi = (-dt / tau).exp();
                let state = std::array::from_fn(|_| std * normal(rng));
                (phi, std * (1.0 - phi * phi).sqrt(), state)
            })
            .collect();
        Self {
            turn_on,
            markov,
            walk_std: model.random_walk * dt.sqrt(),
            walk: [0.0; 3],
        }
    }

    /// The bias now.
    pub fn value(&self) -> V3 {
        let mut b = self.turn_on;
        for (_, _, s) in &self.markov {
            add_to(&mut b, s, 1.0);
        }
        add_to(&mut b, &self.walk, 1.0);
        b
    }

    /// Advances by one sample period.
    pub fn step(&mut self, rng: &mut ChaCha8Rng) {
        for (phi, std, s) in &mut self.markov {
            for x in s.iter_mut() {
                *x = *phi * *x + *std * normal(rng);
            }
        }
        if self.walk_std > 0.0 {
            for x in &mut self.walk {
                *x += self.walk_std * normal(rng);
            }
        }
    }
}

/// One rotor tone: a sinusoid per body axis, its frequency optionally wandering (rotor speed
/// changes) as f(t) = f₀ + Δf·sin(2πt/period).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tone {
    /// Centre frequency f₀, Hz.
    pub frequency_hz: f64,
    /// Amplitude per body axis (m/s² on the accelerometer, rad/s on the gyro).
    pub amplitude: V3,
    /// Phase per body axis, degrees. Default 0.
    #[serde(default)]
    pub phase_deg: V3,
    /// Frequency wander Δf, Hz. Default 0.
    #[serde(default)]
    pub wander_hz: f64,
    /// Period of the wander, s. Default 10.
    #[serde(default = "default_wander_period")]
    pub wander_period_s: f64,
}

fn default_wander_period() -> f64 {
    10.0
}

impl Tone {
    fn at(&self, t: f64) -> V3 {
        // Phase = ∫2π·f(t)dt, so a wandering tone stays continuous.
        let fm = 1.0 / self.wander_period_s;
        let phase =
            TAU * self.frequency_hz * t + self.wander_hz / fm * (1.0 - (TAU * fm * t).cos());
        std::array::from_fn(|k| self.amplitude[k] * (phase + self.phase_deg[k].to_radians()).sin())
    }

    fn finite(&self) -> bool {
        [self.frequency_hz, self.wander_hz]
            .iter()
            .chain(&self.amplitude)
            .chain(&self.phase_deg)
            .all(|v| v.is_finite())
            && self.wander_period_s.is_finite()
            && self.wander_period_s > 0.0
    }
}

/// Rotor vibration: tones (sampled, so aliased by the sample rate as a real sensor's are) and
/// broadband noise, from `start_s` on (motors on).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vibration {
    /// When the vibration starts, s. Default 0.
    pub start_s: f64,
    /// Tones on the accelerometer, m/s².
    pub acc_tones: Vec<Tone>,
    /// Tones on the gyro, rad/s.
    pub gyro_tones: Vec<Tone>,
    /// Broadband vibration on the accelerometer: std per sample and axis, m/s² (wider than
    /// any Nyquist band, so aliased in full at every rate). Default 0.
    pub acc_broadband_std_mps2: f64,
    /// Broadband vibration on the gyro: std per sample and axis, rad/s. Default 0.
    pub gyro_broadband_std_radps: f64,
}

impl Vibration {
    /// Checks the values.
    pub fn check(&self) -> Result<(), String> {
        if !self.start_s.is_finite() {
            return Err("vibration.start_s must be finite".into());
        }
        if !self
            .acc_tones
            .iter()
            .chain(&self.gyro_tones)
            .all(Tone::finite)
        {
            return Err("vibration: every tone value must be finite (wander_period_s > 0)".into());
        }
        for (key, v) in [
            ("acc_broadband_std_mps2", self.acc_broadband_std_mps2),
            ("gyro_broadband_std_radps", self.gyro_broadband_std_radps),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("vibration.{key} = {v} must be finite and ≥ 0"));
            }
        }
        Ok(())
    }

    /// The tones' sum at `t` (zero before the start): (accelerometer, gyro).
    pub fn tones_at(&self, t: f64) -> (V3, V3) {
        let sum = |tones: &[Tone]| {
            let mut v = [0.0; 3];
            if t >= self.start_s {
                for tone in tones {
                    let x = tone.at(t - self.start_s);
                    for k in 0..3 {
                        v[k] += x[k];
                    }
                }
            }
            v
        };
        (sum(&self.acc_tones), sum(&self.gyro_tones))
    }

    /// Whether broadband vibration is on at `t`.
    pub fn on(&self, t: f64) -> bool {
        t >= self.start_s
    }
}

/// An extra magnetic field over a stretch of time (steel, a motor, a power line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagDisturbance {
    /// Start, s.
    pub start_s: f64,
    /// Length, s (> 0), ramps included.
    pub duration_s: f64,
    /// The extra field at full strength, a.u.
    pub field_au: V3,
    /// `world` (fixed in ENU: a steel structure nearby) or `body` (moves with the sensor: a
    /// payload, motor currents). Default `world`.
    #[serde(default = "world")]
    pub frame: Frame,
    /// Raised-cosine ramp in and out, s (at most half the duration). Default 0.5.
    #[serde(default = "default_ramp")]
    pub ramp_s: f64,
}

fn world() -> Frame {
    Frame::World
}

fn default_ramp() -> f64 {
    0.5
}

impl MagDisturbance {
    /// Strength from 0 to 1 at `t`.
    pub fn envelope(&self, t: f64) -> f64 {
        let tau = t - self.start_s;
        if tau <= 0.0 || tau >= self.duration_s {
            return 0.0;
        }
        let ramp = self.ramp_s.min(0.5 * self.duration_s);
        let edge = tau.min(self.duration_s - tau);
        if ramp <= 0.0 || edge >= ramp {
            1.0
        } else {
            0.5 * (1.0 - (PI * edge / ramp).cos())
        }
    }
}

/// The magnetometer: Earth's field plus disturbances, seen in the body frame, plus noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MagModel {
    /// Earth's field in ENU, a.u. Default (0, 0.454, −0.891): north and down, |B| = 1,
    /// inclination 63° (central Europe).
    pub field_enu_au: V3,
    /// White noise, std per sample and axis, a.u. Default 0.005.
    pub noise_std_au: f64,
    /// Disturbances. Default none.
    pub disturbances: Vec<MagDisturbance>,
    /// Hard iron: a field fixed in the body (the vehicle's magnets and steel), added after the
    /// soft iron, a.u. Default [0, 0, 0].
    #[serde(skip_serializing_if = "is_zero")]
    pub hard_iron_au: V3,
    /// Soft iron: the matrix (row-major) that the vehicle's metal multiplies the outside field
    /// by, in the body frame. Default the identity.
    #[serde(skip_serializing_if = "is_identity")]
    pub soft_iron: [[f64; 3]; 3],
    /// The motors' currents: a body-frame field proportional to the thrust, a.u. at the thrust
    /// of a hover (the specific force along body z, over g; 0 in free fall). Default [0, 0, 0].
    #[serde(skip_serializing_if = "is_zero")]
    pub motor_current_au: V3,
}

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn is_zero(v: &V3) -> bool {
    *v == [0.0; 3]
}

fn is_identity(m: &[[f64; 3]; 3]) -> bool {
    *m == IDENTITY
}

impl Default for MagModel {
    fn default() -> Self {
        let inc = 63f64.to_radians();
        Self {
            field_enu_au: [0.0, inc.cos(), -inc.sin()],
            noise_std_au: 0.005,
            disturbances: Vec::new(),
            hard_iron_au: [0.0; 3],
            soft_iron: IDENTITY,
            motor_current_au: [0.0; 3],
        }
    }
}

impl MagModel {
    /// Checks the values.
    pub fn check(&self) -> Result<(), String> {
        if !(self.field_enu_au.iter().all(|v| v.is_finite())
            && self.noise_std_au.is_finite()
            && self.noise_std_au >= 0.0)
        {
            return Err("mag: field_enu_au must be finite and noise_std_au finite and ≥ 0".into());
        }
        let distortion = self
            .hard_iron_au
            .iter()
            .chain(self.soft_iron.as_flattened())
            .chain(&self.motor_current_au);
        if !distortion.clone().all(|v| v.is_finite() && v.abs() <= 1e6) {
            return Err(
                "mag: hard_iron_au, soft_iron and motor_current_au must be finite (|value| ≤ 1e6)"
                    .into(),
            );
        }
        for (i, d) in self.disturbances.iter().enumerate() {
            let ok = d.start_s.is_finite()
                && d.duration_s.is_finite()
                && d.duration_s > 0.0
                && d.ramp_s.is_finite()
                && d.ramp_s >= 0.0
                && d.field_au.iter().all(|v| v.is_finite());
            if !ok {
                return Err(format!(
                    "mag.disturbances[{i}]: values must be finite, duration_s > 0, ramp_s ≥ 0"
                ));
            }
        }
        Ok(())
    }

    /// The field the sensor reads of `body` (the outside field in the body frame, a.u.) at a
    /// thrust of `thrust` hovers: soft iron, hard iron and the motors' currents.
    pub fn distort(&self, body: V3, thrust: f64) -> V3 {
        if self.hard_iron_au == [0.0; 3]
            && self.soft_iron == IDENTITY
            && self.motor_current_au == [0.0; 3]
        {
            // Bit for bit the field as before the distortion existed.
            return body;
        }
        let m = &self.soft_iron;
        std::array::from_fn(|i| {
            m[i][0] * body[0]
                + m[i][1] * body[1]
                + m[i][2] * body[2]
                + self.hard_iron_au[i]
                + self.motor_current_au[i] * thrust
        })
    }

    /// The disturbance fields at `t`: (world frame, body frame), a.u.
    pub fn disturbance_at(&self, t: f64) -> (V3, V3) {
        let (mut world, mut body) = ([0.0; 3], [0.0; 3]);
        for d in &self.disturbances {
            let e = d.envelope(t);
            if e == 0.0 {
                continue;
            }
            let target = match d.frame {
                Frame::World => &mut world,
                Frame::Body => &mut body,
            };
            add_to(target, &d.field_au, e);
        }
        (world, body)
    }
}

/// `target += scale·v`.
fn add_to(target: &mut V3, v: &V3, scale: f64) {
    for (t, x) in target.iter_mut().zip(v) {
        *t += scale * x;
    }
}

/// A standard normal draw.
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Overlapping Allan deviation of a rate signal sampled every `dt`, at cluster size `m`.
    fn allan(x: &[f64], dt: f64, m: usize) -> f64 {
        let mut theta = vec![0.0; x.len() + 1];
        for i in 0..x.len() {
            theta[i + 1] = theta[i] + x[i] * dt;
        }
        let tau = m as f64 * dt;
        let n = theta.len() - 2 * m;
        let sum: f64 = (0..n)
            .map(|k| (theta[k + 2 * m] - 2.0 * theta[k + m] + theta[k]).powi(2))
            .sum();
        (sum / (2.0 * tau * tau * n as f64)).sqrt()
    }

    fn simulate(model: &SensorModel, rate: f64, seconds: f64, seed: u64) -> Vec<f64> {
        let dt = 1.0 / rate;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut bias = BiasProcess::new(model, dt, &mut rng);
        let std = model.noise_density * rate.sqrt();
        (0..(seconds * rate) as usize)
            .map(|_| {
                let v = bias.value()[0] + std * normal(&mut rng);
                bias.step(&mut rng);
                v
            })
            .collect()
    }

    #[test]
    fn white_noise_density_is_the_allan_deviation_at_one_second() {
        let model = SensorModel {
            noise_density: 2e-3,
            ..Default::default()
        };
        let x = simulate(&model, 100.0, 2000.0, 7);
        let adev = allan(&x, 0.01, 100);
        assert!((adev / 2e-3 - 1.0).abs() < 0.05, "{adev}");
    }

    #[test]
    fn bias_instability_gives_the_flicker_floor_between_its_correlation_times() {
        let model = SensorModel {
            bias_instability: 1e-3,
            bias_instability_tau_s: [0.1, 1000.0],
            ..Default::default()
        };
        let x = simulate(&model, 20.0, 4000.0, 3);
        for m in [40, 200] {
            let adev = allan(&x, 0.05, m);
            let floor = FLICKER_FLOOR_FACTOR * 1e-3;
            assert!((adev / floor - 1.0).abs() < 0.2, "m {m}: {adev} vs {floor}");
        }
    }

    #[test]
    fn random_walk_grows_the_allan_deviation_as_the_square_root_of_tau() {
        // Rate random walk K: σ(τ) = K·√(τ/3).
        let model = SensorModel {
            random_walk: 1e-4,
            ..Default::default()
        };
        let x = simulate(&model, 10.0, 40000.0, 5);
        let tau = 300.0;
        let adev = allan(&x, 0.1, 3000);
        let expected = 1e-4 * (tau / 3.0f64).sqrt();
        assert!((adev / expected - 1.0).abs() < 0.25, "{adev} vs {expected}");
    }

    #[test]
    fn a_disturbance_ramps_in_holds_and_ramps_out() {
        let d = MagDisturbance {
            start_s: 10.0,
            duration_s: 4.0,
            field_au: [0.5, 0.0, 0.0],
            frame: Frame::World,
            ramp_s: 1.0,
        };
        assert_eq!(d.envelope(9.0), 0.0);
        assert!((d.envelope(10.5) - 0.5).abs() < 1e-12);
        assert_eq!(d.envelope(12.0), 1.0);
        assert!((d.envelope(13.5) - 0.5).abs() < 1e-12);
        assert_eq!(d.envelope(14.5), 0.0);
    }
}
