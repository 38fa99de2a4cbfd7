//! The second-order Butterworth low-pass that `keel` averages the accelerometer with, and the
//! warm-up that starts it from the mean of the first samples.
//!
//! Second order because it must pass a tilt that changes over seconds yet stop the motion of a
//! hand or a vehicle (whose velocity stays bounded, so its acceleration averages out): at ten
//! times the cut-off a first-order filter still passes a tenth, this one a hundredth.

use nalgebra::{SVector, UnitQuaternion, Vector3};

/// The filter's coefficients for one time constant and step (direct form II transposed, a0 = 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPassCoeffs {
    b0: f64,
    b1: f64,
    b2: f64,
    a1: f64,
    a2: f64,
}

impl LowPassCoeffs {
    /// A Butterworth filter whose step response settles, without overshooting much, over
    /// `tau_s` seconds: cut-off √2/(2π·τ) Hz, sampled every `dt_s` seconds (bilinear
    /// transform with pre-warping). A cut-off at or beyond Nyquist passes the input through.
    pub fn new(tau_s: f64, dt_s: f64) -> Self {
        let fc = std::f64::consts::SQRT_2 / (2.0 * std::f64::consts::PI * tau_s);
        let x = std::f64::consts::PI * fc * dt_s;
        if !(x.is_finite() && x > 0.0 && x < 0.49 * std::f64::consts::PI) {
            return Self::PASS_THROUGH;
        }
        let c = x.tan();
        let d = c * c + std::f64::consts::SQRT_2 * c + 1.0;
        let b0 = c * c / d;
        Self {
            b0,
            b1: 2.0 * b0,
            b2: b0,
            a1: 2.0 * (c * c - 1.0) / d,
            a2: (1.0 - std::f64::consts::SQRT_2 * c + c * c) / d,
        }
    }

    /// Output = input.
    pub const PASS_THROUGH: Self = Self {
        b0: 1.0,
        b1: 0.0,
        b2: 0.0,
        a1: 0.0,
        a2: 0.0,
    };
}

/// The samples seen before the filter runs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WarmUp<const N: usize> {
    sum: SVector<f64, N>,
    count: f64,
    /// Device time they span, s.
    seconds: f64,
}

/// A low-pass of an `N`-vector. For its first `tau_s` seconds it outputs the plain mean of
/// what it has seen and then starts from that mean as if it had always been there, so a first
/// sample far off (vibration, a bump) weighs no more than any other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass<const N: usize> {
    state: [SVector<f64, N>; 2],
    /// `None` once running.
    warm_up: Option<WarmUp<N>>,
    output: SVector<f64, N>,
}

impl<const N: usize> Default for LowPass<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> LowPass<N> {
    /// A filter that has seen nothing.
    pub fn new() -> Self {
        Self {
            state: [SVector::zeros(); 2],
            warm_up: Some(WarmUp {
                sum: SVector::zeros(),
                count: 0.0,
                seconds: 0.0,
            }),
            output: SVector::zeros(),
        }
    }

    /// Whether it has seen no sample yet.
    pub fn is_empty(&self) -> bool {
        self.warm_up.is_some_and(|w| w.count == 0.0)
    }

    /// Whether the warm-up is over.
    pub fn is_running(&self) -> bool {
        self.warm_up.is_none()
    }

    /// The last output.
    pub fn output(&self) -> SVector<f64, N> {
        self.output
    }

    /// Filters one sample `x` taken `dt_s` after the last, with a warm-up of `tau_s`.
    pub fn step(
        &mut self,
        x: SVector<f64, N>,
        c: &LowPassCoeffs,
        dt_s: f64,
        tau_s: f64,
    ) -> SVector<f64, N> {
        if let Some(w) = &mut self.warm_up {
            w.sum += x;
            w.count += 1.0;
            w.seconds += dt_s;
            let mean = w.sum / w.count;
            self.output = mean;
            if w.seconds >= tau_s {
                // The steady state of the filter at a constant input `mean`.
                self.state = [mean * (1.0 - c.b0), mean * (c.b2 - c.a2)];
                self.warm_up = None;
            }
            return self.output;
        }
        let y = x * c.b0 + self.state[0];
        self.state[0] = x * c.b1 - y * c.a1 + self.state[1];
        self.state[1] = x * c.b2 - y * c.a2;
        self.output = y;
        y
    }
}

impl LowPass<3> {
    /// Turns everything the filter holds by `r`: its input was a vector in a frame that has
    /// just been turned by `r` (the estimate's world frame, corrected), so the average goes on
    /// as if every past sample had been seen in the corrected frame.
    pub fn rotate(&mut self, r: &UnitQuaternion<f64>) {
        let turn = |v: &mut Vector3<f64>| *v = r * *v;
        turn(&mut self.state[0]);
        turn(&mut self.state[1]);
        turn(&mut self.output);
        if let Some(w) = &mut self.warm_up {
            turn(&mut w.sum);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    #[test]
    fn a_constant_passes_unchanged_and_a_step_settles_over_the_time_constant() {
        let (dt, tau) = (0.005, 1.5);
        let c = LowPassCoeffs::new(tau, dt);
        let mut f = LowPass::<1>::new();
        for _ in 0..((tau / dt) as usize + 10) {
            f.step(Vector1::new(2.0), &c, dt, tau);
        }
        assert!(f.is_running());
        assert!((f.output()[0] - 2.0).abs() < 1e-12);
        // A step to 3: a quarter of the way at a fifth of τ at most, within 5 % after 2.5τ.
        let mut t = 0.0;
        while t < 2.5 * tau {
            let y = f.step(Vector1::new(3.0), &c, dt, tau)[0];
            t += dt;
            if (t - 0.2 * tau).abs() < dt / 2.0 {
                assert!(y < 2.25, "{y}");
            }
        }
        assert!((f.output()[0] - 3.0).abs() < 0.05, "{}", f.output()[0]);
    }

    #[test]
    fn motion_ten_times_faster_than_the_cut_off_is_stopped_to_about_a_hundredth() {
        let (dt, tau) = (0.001, 1.0);
        let fc = std::f64::consts::SQRT_2 / (2.0 * std::f64::consts::PI * tau);
        let c = LowPassCoeffs::new(tau, dt);
        let mut f = LowPass::<1>::new();
        let mut peak: f64 = 0.0;
        for k in 0..(30.0 / dt) as usize {
            let t = k as f64 * dt;
            let y = f.step(Vector1::new((std::f64::consts::TAU * 10.0 * fc * t).sin()), &c, dt, tau);
            if t > 15.0 {
                peak = peak.max(y[0].abs());
            }
        }
        assert!(peak < 0.012 && peak > 0.008, "{peak}");
    }

    #[test]
    fn the_warm_up_outputs_the_mean_of_what_it_has_seen() {
        let c = LowPassCoeffs::new(1.0, 0.1);
        let mut f = LowPass::<1>::new();
        // The first sample comes with no step before it (dt 0) and weighs as much as the next.
        assert_eq!(f.step(Vector1::new(10.0), &c, 0.0, 1.0)[0], 10.0);
        assert_eq!(f.step(Vector1::new(0.0), &c, 0.1, 1.0)[0], 5.0);
        assert!(!f.is_running());
    }

    #[test]
    fn a_time_constant_below_the_sampling_step_passes_the_input() {
        assert_eq!(LowPassCoeffs::new(1e-6, 0.01), LowPassCoeffs::PASS_THROUGH);
        assert_eq!(LowPassCoeffs::new(1.0, 0.0), LowPassCoeffs::PASS_THROUGH);
    }
}
