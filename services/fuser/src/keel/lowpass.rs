//! The second-order (Butterworth-damped) low-pass that `keel` averages the accelerometer with,
//! and the warm-up that starts it from the mean of the first samples.
//!
//! Second order because it must pass a tilt that changes over seconds yet stop the motion of a
//! hand or a vehicle (whose velocity stays bounded, so its acceleration averages out): at ten
//! times the cut-off a first-order filter still passes a tenth, this one a hundredth.

use nalgebra::{SVector, UnitQuaternion};

/// The filter's step for one time constant and step length: the transition of the error
/// state `(y − x, ẏ)` over a step with the input `x` held, `Φ = exp(A·dt)` for
/// `ÿ = ω²·(x − y) − 2ζω·ẏ` with ζ = 1/√2 (Butterworth) and ω = √2/τ (cut-off √2/(2π·τ) Hz),
/// whose poles are −1/τ ± i/τ.
///
/// The state is the average and its rate times the time constant (`τ·ẏ`), not the delay line
/// of a difference equation, so the time constant may change from one sample to the next
/// without a transient: the average goes on from where it is, only faster or slower. The rate
/// is kept scaled by τ because that is its natural size (`(x − y)/τ`): when the time constant
/// grows fortyfold at once (a disturbance ends a clean stretch), a rate left at its old size
/// would carry the average away for seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPassCoeffs {
    phi: [[f64; 2]; 2],
}

impl LowPassCoeffs {
    /// The step for a time constant `tau_s` and a step of `dt_s` seconds. A step of 0 (or a
    /// time constant that is not a positive number) passes the input through.
    pub fn new(tau_s: f64, dt_s: f64) -> Self {
        let x = dt_s / tau_s;
        if !(x.is_finite() && x > 0.0) {
            return Self::PASS_THROUGH;
        }
        let (s, c) = x.sin_cos();
        let decay = (-x).exp();
        // Φ for the state (y − x, τ·ẏ): diag(1, τ)·exp(A·dt)·diag(1, 1/τ).
        Self {
            phi: [
                [decay * (c + s), decay * s],
                [-decay * s * 2.0, decay * (c - s)],
            ],
        }
    }

    /// Output = input.
    pub const PASS_THROUGH: Self = Self {
        phi: [[0.0, 0.0], [0.0, 0.0]],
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

/// A low-pass of an `N`-vector. For its first `warm_up_s` seconds it outputs the plain mean
/// of what it has seen and then starts from that mean at rest, so a first sample far off
/// (vibration, a bump) weighs no more than any other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass<const N: usize> {
    /// The average.
    output: SVector<f64, N>,
    /// Its rate of change times the time constant (same unit as the average).
    scaled_rate: SVector<f64, N>,
    /// `None` once running.
    warm_up: Option<WarmUp<N>>,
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
            output: SVector::zeros(),
            scaled_rate: SVector::zeros(),
            warm_up: Some(WarmUp {
                sum: SVector::zeros(),
                count: 0.0,
                seconds: 0.0,
            }),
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

    /// Filters one sample `x` taken `dt_s` after the last, with a warm-up of `warm_up_s`.
    pub fn step(
        &mut self,
        x: SVector<f64, N>,
        c: &LowPassCoeffs,
        dt_s: f64,
        warm_up_s: f64,
    ) -> SVector<f64, N> {
        if let Some(w) = &mut self.warm_up {
            w.sum += x;
            w.count += 1.0;
            w.seconds += dt_s;
            self.output = w.sum / w.count;
            if w.seconds >= warm_up_s {
                self.warm_up = None;
            }
            return self.output;
        }
        let error = self.output - x;
        let [[p00, p01], [p10, p11]] = c.phi;
        self.output = x + error * p00 + self.scaled_rate * p01;
        self.scaled_rate = error * p10 + self.scaled_rate * p11;
        self.output
    }
}

impl LowPass<3> {
    /// Turns everything the filter holds by `r`: its input was a vector in a frame that has
    /// just been turned by `r` (the estimate's world frame, corrected), so the average goes on
    /// as if every past sample had been seen in the corrected frame.
    pub fn rotate(&mut self, r: &UnitQuaternion<f64>) {
        self.output = r * self.output;
        self.scaled_rate = r * self.scaled_rate;
        if let Some(w) = &mut self.warm_up {
            w.sum = r * w.sum;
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
            let y = f.step(
                Vector1::new((std::f64::consts::TAU * 10.0 * fc * t).sin()),
                &c,
                dt,
                tau,
            );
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
    fn no_step_passes_the_input_and_a_tiny_time_constant_follows_it() {
        assert_eq!(LowPassCoeffs::new(1.0, 0.0), LowPassCoeffs::PASS_THROUGH);
        let c = LowPassCoeffs::new(1e-6, 0.01);
        assert!(c.phi.iter().flatten().all(|v| v.abs() < 1e-100));
    }

    #[test]
    fn a_change_of_time_constant_continues_the_average_without_a_jump() {
        let (dt, x) = (0.01, Vector1::new(1.0));
        let mut f = LowPass::<1>::new();
        f.step(Vector1::new(0.0), &LowPassCoeffs::PASS_THROUGH, dt, 0.0);
        let slow = LowPassCoeffs::new(5.0, dt);
        let fast = LowPassCoeffs::new(0.05, dt);
        let mut y = 0.0;
        for k in 0..400 {
            let c = if k % 2 == 0 { &slow } else { &fast };
            y = f.step(x, c, dt, 0.0)[0];
            // Never far beyond the input, though the time constant changes a hundredfold at
            // every sample (a delay line's coefficients changed so can diverge).
            assert!((0.0..=1.2).contains(&y), "step {k}: {y}");
        }
        assert!((y - 1.0).abs() < 1e-3, "{y}");
    }
}
