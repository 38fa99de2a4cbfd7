//! Rest detection: the gyro and the accelerometer steady for long enough, so that the gyro's
//! mean is its bias.

use nalgebra::Vector3;

/// What the rest test compares against (the [`Params`](super::Params) of the same names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestThresholds {
    /// Largest deviation of the gyro from its mean, rad/s.
    pub gyro_radps: f64,
    /// Largest deviation of the accelerometer from its mean, m/s².
    pub acc_mps2: f64,
    /// How long the test must hold, s.
    pub min_s: f64,
}

/// Per-step gains of the detector's low-passes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestGains {
    /// Of the means the signals are compared with.
    pub mean: f64,
    /// Of the smoothing before the test (1 = none).
    pub smooth: f64,
}

/// The detector's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestDetector {
    gyro_smooth: Vector3<f64>,
    acc_smooth: Vector3<f64>,
    gyro_mean: Vector3<f64>,
    acc_mean: Vector3<f64>,
    /// Variance of the raw gyro about its mean, (rad/s)² per axis.
    gyro_var: f64,
    /// Seconds the test has held.
    rest_s: f64,
}

impl RestDetector {
    /// A detector starting from a first sample.
    pub fn new(gyro: Vector3<f64>, acc: Vector3<f64>) -> Self {
        Self {
            gyro_smooth: gyro,
            acc_smooth: acc,
            gyro_mean: gyro,
            acc_mean: acc,
            gyro_var: 0.0,
            rest_s: 0.0,
        }
    }

    /// The mean gyro (the bias, once at rest), rad/s.
    pub fn gyro_mean(&self) -> Vector3<f64> {
        self.gyro_mean
    }

    /// The spread of the raw gyro about its mean, (rad/s)² per axis: the noise of a bias
    /// observation, vibration included.
    pub fn gyro_var(&self) -> f64 {
        self.gyro_var
    }

    /// Forgets a rest phase in progress (a sample without an accelerometer).
    pub fn interrupt(&mut self) {
        self.rest_s = 0.0;
    }

    /// One sample `dt_s` after the last. `explained` says whether a mean rate is one the
    /// current bias estimate could explain (a steady spin about the vertical is steady too, but
    /// not rest). Returns whether the sensor has been at rest for `min_s`.
    pub fn step(
        &mut self,
        gyro: Vector3<f64>,
        acc: Vector3<f64>,
        dt_s: f64,
        gains: RestGains,
        th: &RestThresholds,
        explained: impl Fn(&Vector3<f64>) -> bool,
    ) -> bool {
        self.gyro_smooth += (gyro - self.gyro_smooth) * gains.smooth;
        self.acc_smooth += (acc - self.acc_smooth) * gains.smooth;
        self.gyro_mean += (self.gyro_smooth - self.gyro_mean) * gains.mean;
        self.acc_mean += (self.acc_smooth - self.acc_mean) * gains.mean;
        self.gyro_var +=
            ((gyro - self.gyro_mean).norm_squared() / 3.0 - self.gyro_var) * gains.mean;
        let steady = (self.gyro_smooth - self.gyro_mean).norm_squared() <= th.gyro_radps.powi(2)
            && (self.acc_smooth - self.acc_mean).norm_squared() <= th.acc_mps2.powi(2)
            && explained(&self.gyro_mean);
        self.rest_s = if steady { self.rest_s + dt_s } else { 0.0 };
        self.rest_s >= th.min_s && dt_s > 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TH: RestThresholds = RestThresholds {
        gyro_radps: 0.035,
        acc_mps2: 0.5,
        min_s: 1.5,
    };

    fn run(gyro: impl Fn(f64) -> Vector3<f64>, seconds: f64) -> (bool, RestDetector) {
        let dt = 0.01;
        let gains = RestGains {
            mean: 1.0 - (-dt / 0.5f64).exp(),
            smooth: 1.0,
        };
        let acc = Vector3::new(0.0, 0.0, 9.81);
        let mut d = RestDetector::new(gyro(0.0), acc);
        let mut rest = false;
        for k in 0..(seconds / dt) as usize {
            rest = d.step(gyro(k as f64 * dt), acc, dt, gains, &TH, |_| true);
        }
        (rest, d)
    }

    #[test]
    fn a_still_sensor_is_at_rest_after_the_minimum_time_and_its_mean_is_the_bias() {
        let bias = Vector3::new(0.01, -0.02, 0.03);
        assert!(!run(|_| bias, 1.4).0);
        let (rest, d) = run(|_| bias, 3.0);
        assert!(rest);
        assert!((d.gyro_mean() - bias).norm() < 1e-12);
    }

    #[test]
    fn a_slow_swing_is_not_rest() {
        let swing = |t: f64| Vector3::new(0.3 * (3.0 * t).sin(), 0.0, 0.0);
        assert!(!run(swing, 10.0).0);
    }
}
