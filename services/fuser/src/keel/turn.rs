//! A sustained acceleration or a turn, which the world-frame average of the accelerometer
//! would take for a tilt of gravity: its norm departs from g (a dash, a banked turn reads
//! g/cos(bank)), or the body-frame mean does (a turn's centripetal force is constant in the
//! body, and shows in its norm even when the world-frame average hides it: the force turns
//! with the heading, and averages out in the world).

use nalgebra::Vector3;
use shared::frames::STANDARD_GRAVITY_MPS2;

/// An average whose norm departs from g by more than this fraction is not gravity alone: a
/// sustained acceleration (a banked turn reads g/cos(bank), a dash adds its own).
pub const SUSTAINED_ACCELERATION_FRACTION: f64 = 0.05;

/// What the detector says of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Motion {
    /// The world-frame average's norm departs from g: a sustained acceleration.
    pub sustained: bool,
    /// A sustained acceleration, or the body-frame mean above g: a turn (whose centripetal
    /// force the average's direction would carry).
    pub turning: bool,
}

/// Whether an average of norm `norm` (m/s²) shows a sustained acceleration.
#[inline]
pub fn sustained_acceleration(norm: f64) -> bool {
    (norm / STANDARD_GRAVITY_MPS2 - 1.0).abs() > SUSTAINED_ACCELERATION_FRACTION
}

/// The detector's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnDetector {
    /// The specific force in the body frame, low-passed (over `acc_time_constant_s`), m/s²:
    /// vibration averages out of it; rotation only shortens it.
    body_mean: Vector3<f64>,
}

impl Default for TurnDetector {
    fn default() -> Self {
        Self {
            body_mean: Vector3::zeros(),
        }
    }
}

impl TurnDetector {
    /// Takes in the specific force `acc` (body frame, m/s²) with the low-pass `gain`, and says
    /// what the world-frame average of norm `average_norm` (m/s²) and the body mean show.
    #[inline]
    pub fn step(&mut self, acc: Vector3<f64>, gain: f64, average_norm: f64) -> Motion {
        self.body_mean += (acc - self.body_mean) * gain;
        let sustained = sustained_acceleration(average_norm);
        let turning = sustained
            || self.body_mean.norm_squared()
                > (STANDARD_GRAVITY_MPS2 * (1.0 + SUSTAINED_ACCELERATION_FRACTION)).powi(2);
        Motion { sustained, turning }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = STANDARD_GRAVITY_MPS2;

    fn settle(acc: Vector3<f64>, average_norm: f64) -> Motion {
        let mut d = TurnDetector::default();
        let mut m = d.step(acc, 0.01, average_norm);
        for _ in 0..2000 {
            m = d.step(acc, 0.01, average_norm);
        }
        m
    }

    #[test]
    fn at_rest_there_is_neither_a_sustained_acceleration_nor_a_turn() {
        let m = settle(Vector3::new(0.0, 1.0, G * 0.99f64.sqrt()), G);
        assert_eq!(
            m,
            Motion {
                sustained: false,
                turning: false
            }
        );
    }

    #[test]
    fn a_turn_whose_world_average_reads_g_is_a_turn_by_its_body_mean() {
        // A coordinated 45° turn: 1.41 g along body z, which the world frame averages to g.
        let m = settle(Vector3::new(0.0, 0.0, G * std::f64::consts::SQRT_2), G);
        assert!(!m.sustained && m.turning, "{m:?}");
    }

    #[test]
    fn an_average_off_g_is_a_sustained_acceleration_and_a_turn() {
        let m = settle(Vector3::new(0.0, 0.0, G), 1.06 * G);
        assert!(m.sustained && m.turning, "{m:?}");
        assert!(!sustained_acceleration(1.04 * G) && sustained_acceleration(0.94 * G));
    }
}
