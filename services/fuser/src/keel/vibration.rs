//! The accelerometer's disturbance as `keel` measures it: the power of the world-frame specific
//! force's departure from its average, sample by sample (white) and after a low-pass (what a
//! vehicle's own motion, over seconds, puts below the average's cut-off). It gives the
//! disturbance PSD the time constant and the tilt's variance are chosen on, the vibration
//! figure and `ACC_DISTURBED`; it describes the data and decides nothing else.

use nalgebra::Vector3;
use shared::frames::STANDARD_GRAVITY_MPS2;

/// The departure's power density is measured twice: sample by sample (white) and after a
/// low-pass of this time constant, s, whose output's power times twice it is the density
/// below its cut-off: a vehicle's own motion (seconds) has far more there than its white
/// share says.
pub const LOW_FREQUENCY_S: f64 = 0.5;

/// A departure of the averaged specific force's norm from g beyond this fraction marks the
/// accelerometer disturbed (a sustained acceleration, a turn).
pub const DISTURBED_NORM_FRACTION: f64 = 0.1;

/// The measure's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vibration {
    /// Power of the specific force's departure from its average, (m/s²)².
    power: f64,
    /// The departure low-passed over `LOW_FREQUENCY_S`, m/s²: what of it an average over
    /// seconds does not stop as it stops white noise.
    slow_departure: Vector3<f64>,
    /// Its power, (m/s²)².
    slow_power: f64,
}

impl Default for Vibration {
    fn default() -> Self {
        Self {
            power: 0.0,
            slow_departure: Vector3::zeros(),
            slow_power: 0.0,
        }
    }
}

impl Vibration {
    /// Sets the level to `rms_mps2` (a warm start's), the low frequencies as they are.
    pub fn set_rms(&mut self, rms_mps2: f64) {
        self.power = rms_mps2 * rms_mps2;
    }

    /// Takes in one sample's departure from the average (m/s², world frame): `slow` is the
    /// gain of the low-pass over [`LOW_FREQUENCY_S`], `power` that of the powers.
    #[inline]
    pub fn step(&mut self, departure: Vector3<f64>, slow: f64, power: f64) {
        self.slow_departure += (departure - self.slow_departure) * slow;
        self.slow_power += (self.slow_departure.norm_squared() - self.slow_power) * power;
        self.power += (departure.norm_squared() - self.power) * power;
    }

    /// The departure's power, (m/s²)².
    #[inline]
    pub fn power(&self) -> f64 {
        self.power
    }

    /// The departure, m/s² RMS.
    pub fn rms_mps2(&self) -> f64 {
        self.power.sqrt()
    }

    /// The disturbance PSD, (m/s²)²/Hz, for samples `dt` s apart: the white share, the low
    /// frequencies' (what a vehicle's own motion has), or the sensor's own `acc_psd`, whichever
    /// is the most.
    #[inline]
    pub fn psd(&self, dt: f64, acc_psd: f64) -> f64 {
        (self.power * dt)
            .max(2.0 * LOW_FREQUENCY_S * self.slow_power)
            .max(acc_psd)
    }

    /// `ACC_DISTURBED`: the departure above `threshold_mps2` RMS, or the average's norm
    /// (`average_norm`, m/s²) off g by more than [`DISTURBED_NORM_FRACTION`].
    #[inline]
    pub fn disturbed(&self, threshold_mps2: f64, average_norm: f64) -> bool {
        self.power > threshold_mps2.powi(2)
            || (average_norm / STANDARD_GRAVITY_MPS2 - 1.0).abs() > DISTURBED_NORM_FRACTION
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    fn gain(tau: f64) -> f64 {
        1.0 - (-DT / tau).exp()
    }

    /// The measure after `seconds` of departures `departure(t)`.
    fn run(departure: impl Fn(f64) -> Vector3<f64>, seconds: f64) -> Vibration {
        let mut v = Vibration::default();
        for k in 0..(seconds / DT) as usize {
            v.step(departure(k as f64 * DT), gain(LOW_FREQUENCY_S), gain(0.5));
        }
        v
    }

    #[test]
    fn a_fast_vibration_is_white_power_and_a_slow_motion_low_frequency_power() {
        // 40 Hz at 2 m/s² amplitude: its power (2 m/s²)²/2 shows sample by sample, and the
        // low-pass stops it.
        let fast = run(
            |t| Vector3::new(2.0 * (std::f64::consts::TAU * 40.0 * t).sin(), 0.0, 0.0),
            20.0,
        );
        assert!((fast.power() - 2.0).abs() < 0.3, "{fast:?}");
        assert!(fast.slow_power < 1e-3 * fast.power(), "{fast:?}");
        assert_eq!(fast.psd(DT, 0.0), fast.power() * DT);
        // A 0.2 Hz swing of the same power: the low frequencies carry it, far above its white
        // share.
        let slow = run(
            |t| Vector3::new(2.0 * (std::f64::consts::TAU * 0.2 * t).sin(), 0.0, 0.0),
            20.0,
        );
        assert!(slow.psd(DT, 0.0) > 20.0 * slow.power() * DT, "{slow:?}");
    }

    #[test]
    fn the_psd_is_never_below_the_sensors_own() {
        let quiet = run(|_| Vector3::zeros(), 5.0);
        assert_eq!(quiet.psd(DT, 4e-6), 4e-6);
    }

    #[test]
    fn disturbed_above_the_threshold_or_with_the_average_off_g() {
        let mut v = Vibration::default();
        v.set_rms(1.0);
        assert_eq!(v.rms_mps2(), 1.0);
        assert!(!v.disturbed(2.0, STANDARD_GRAVITY_MPS2));
        assert!(v.disturbed(0.5, STANDARD_GRAVITY_MPS2));
        assert!(v.disturbed(2.0, 1.11 * STANDARD_GRAVITY_MPS2));
    }
}
