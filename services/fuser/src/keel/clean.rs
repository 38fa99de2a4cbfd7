//! Whether the accelerometer is *clean*: it shows nothing but its own white noise (a vehicle at
//! rest, a sensor turned in place), so that the average need only take that noise out and may
//! be short. The first sample that departs from the average by more than the noise allows ends
//! it at once, and is taken in at that distance only.

/// The accelerometer shows only its own noise while the departure's power stays within this
/// factor of what `acc_noise_density` gives (the power is itself a noisy average of a
/// chi-square variable, and the sensor's noise is known only roughly).
pub const CLEAN_POWER_FACTOR: f64 = 10.0;
/// ... and while the power of its norm's departure (one axis of the noise) stays within this
/// factor of the noise's: the estimate's own errors do not enter it, so it can be strict.
pub const CLEAN_NORM_FACTOR: f64 = 2.0;
/// While the accelerometer is clean, a sample departing from the average by more than this
/// many of its noise's standard deviations (all axes together) is a disturbance beginning:
/// it is taken in at that distance, and the time constant returns to the disturbed floor at
/// once rather than over seconds.
pub const CLEAN_DEPARTURE_SIGMAS: f64 = 5.0;
/// The noise power is summed over the accelerometer's three axes; the norm's departure is one.
pub const ACC_AXES: f64 = 3.0;

/// The detector's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CleanDetector {
    /// Power of the specific force's norm's departure from the average's, (m/s²)²: what the
    /// attitude estimate cannot touch (a rotation keeps the norm), so it tells a clean
    /// accelerometer from a disturbed one whatever the estimate's error.
    norm_power: f64,
    /// Whether the accelerometer was clean at the last sample.
    clean: bool,
}

impl CleanDetector {
    /// The largest squared departure from the average (m/s²)² a sample is taken in with, for
    /// a departure of `departure2` (m/s²)² and the sensor's noise power `noise_power` over one
    /// step (summed over the axes): `Some` of the noise's limit when the accelerometer was
    /// clean and this sample departs beyond it (a disturbance begins), else `None` (the caller's
    /// own limit holds).
    #[inline]
    pub fn disturbance_limit2(&self, departure2: f64, noise_power: f64) -> Option<f64> {
        let clean_limit2 = CLEAN_DEPARTURE_SIGMAS * CLEAN_DEPARTURE_SIGMAS * noise_power;
        (self.clean && departure2 > clean_limit2).then_some(clean_limit2)
    }

    /// Takes in the departure of one sample's norm from the average's (m/s²), low-passed with
    /// `gain`.
    #[inline]
    pub fn observe_norm(&mut self, norm_departure: f64, gain: f64) {
        self.norm_power += (norm_departure * norm_departure - self.norm_power) * gain;
    }

    /// Decides for this sample, and remembers for the next: clean unless a disturbance began
    /// (`disturbance_began`, from [`CleanDetector::disturbance_limit2`]), the norm's or the
    /// whole departure's power (`vibration_power`) exceeds the noise's (`noise_power`) by their
    /// factors, or the average shows a sustained acceleration.
    #[inline]
    pub fn decide(
        &mut self,
        disturbance_began: bool,
        vibration_power: f64,
        noise_power: f64,
        sustained: bool,
    ) -> bool {
        self.clean = !disturbance_began
            && self.norm_power <= CLEAN_NORM_FACTOR * noise_power / ACC_AXES
            && vibration_power <= CLEAN_POWER_FACTOR * noise_power
            && !sustained;
        self.clean
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Noise power per step of an accelerometer of 2e-3 m/s²/√Hz at 100 Hz, (m/s²)².
    const NOISE_POWER: f64 = ACC_AXES * 2e-3 * 2e-3 / 0.01;

    fn settled(norm_departure: f64, vibration_power: f64) -> (CleanDetector, bool) {
        let mut d = CleanDetector::default();
        let mut clean = false;
        for _ in 0..1000 {
            d.observe_norm(norm_departure, 0.02);
            clean = d.decide(false, vibration_power, NOISE_POWER, false);
        }
        (d, clean)
    }

    #[test]
    fn an_accelerometer_showing_its_own_noise_is_clean() {
        let sigma = (NOISE_POWER / ACC_AXES).sqrt();
        assert!(settled(sigma, NOISE_POWER).1);
    }

    #[test]
    fn vibration_or_a_norm_departing_beyond_the_noise_is_not_clean() {
        assert!(!settled(0.0, 20.0 * NOISE_POWER).1);
        assert!(!settled(3.0 * (NOISE_POWER / ACC_AXES).sqrt(), NOISE_POWER).1);
    }

    #[test]
    fn a_sustained_acceleration_is_not_clean() {
        let (mut d, clean) = settled(0.0, 0.0);
        assert!(clean);
        assert!(!d.decide(false, 0.0, NOISE_POWER, true));
    }

    #[test]
    fn a_sample_beyond_the_noise_ends_the_clean_state_and_is_limited_to_it() {
        let (mut d, _) = settled(0.0, 0.0);
        let limit2 = CLEAN_DEPARTURE_SIGMAS.powi(2) * NOISE_POWER;
        assert_eq!(d.disturbance_limit2(0.5 * limit2, NOISE_POWER), None);
        assert_eq!(
            d.disturbance_limit2(2.0 * limit2, NOISE_POWER),
            Some(limit2)
        );
        assert!(!d.decide(true, 0.0, NOISE_POWER, false));
        // No longer clean: the next departure is the caller's to limit.
        assert_eq!(d.disturbance_limit2(2.0 * limit2, NOISE_POWER), None);
    }
}
