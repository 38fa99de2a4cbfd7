//! How steady the vertical is in the body frame. While it stays put (a hover, a vehicle
//! cruising, a sensor turned about the vertical only), the bias about the two horizontal axes
//! is what the averaged gravity observes at every sample, and it may be assumed to drift
//! faster than the rest ([`super::Params::tilt_bias_instability`]). Once the vertical moves
//! about in the body (a sensor in the hand), an axis that was horizontal becomes the
//! vertical, which only the magnetometer observes, and uncertainty put there as a fast
//! drift reaches the heading (BROAD fast combined trial: 2.8° → 4.9°).

use nalgebra::Vector3;

/// Time over which the vertical's steadiness is judged, s: the span of the bias's faster
/// drift (tens of seconds) is longer, the tilt average's (2–6 s) about as long.
pub const STEADY_VERTICAL_S: f64 = 5.0;
/// Spread of the vertical about its mean (RMS angle, rad) at which the faster drift stops:
/// a hover's wobble is a few degrees, a hand's motion tens.
pub const STEADY_VERTICAL_SPREAD_RAD: f64 = 0.175;

/// The detector's state: the body-frame vertical, low-passed over [`STEADY_VERTICAL_S`]. Its
/// norm is the mean resultant length of the directions it took, 1 − θ²/2 for an RMS spread
/// θ; its square, 1 − θ², is what is compared (no square root per sample).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SteadyVertical {
    mean: Vector3<f64>,
}

impl SteadyVertical {
    /// Takes the vertical `up` (body frame, unit) after a step of `dt` s, and returns how much
    /// of the faster drift applies: 1 for a vertical that stays put, falling to 0 at a spread
    /// of [`STEADY_VERTICAL_SPREAD_RAD`].
    #[inline]
    pub fn step(&mut self, up: Vector3<f64>, dt: f64) -> f64 {
        if self.mean == Vector3::zeros() {
            self.mean = up;
        } else {
            self.mean += (up - self.mean) * (dt / STEADY_VERTICAL_S).min(1.0);
        }
        let spread2 = STEADY_VERTICAL_SPREAD_RAD * STEADY_VERTICAL_SPREAD_RAD;
        ((self.mean.norm_squared() - (1.0 - spread2)) / spread2).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn share_after(mut up: impl FnMut(f64) -> Vector3<f64>) -> f64 {
        let mut steady = SteadyVertical::default();
        let mut share = f64::NAN;
        for k in 0..3000 {
            share = steady.step(up(k as f64 * 0.01).normalize(), 0.01);
        }
        share
    }

    #[test]
    fn a_still_vertical_and_a_turn_about_it_are_steady() {
        assert_eq!(share_after(|_| Vector3::z()), 1.0);
        // A yaw turn leaves the body-frame vertical where it is.
        let tilted = Vector3::new(0.1, 0.05, 1.0);
        assert_eq!(share_after(|_| tilted), 1.0);
    }

    #[test]
    fn a_wobble_of_a_few_degrees_keeps_most_and_a_hands_motion_none() {
        let wobble = |amplitude: f64| {
            move |t: f64| {
                let a = amplitude * (std::f64::consts::TAU * 0.7 * t).sin();
                let b = amplitude * (std::f64::consts::TAU * 0.45 * t).cos();
                Vector3::new(a.sin(), b.sin(), 1.0)
            }
        };
        let hover = share_after(wobble(3f64.to_radians()));
        assert!(hover > 0.8, "{hover}");
        let hand = share_after(wobble(30f64.to_radians()));
        assert_eq!(hand, 0.0);
    }
}
