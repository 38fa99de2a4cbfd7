//! `keel`'s warm start: the part of its state that outlives a run ([`crate::warm`]), out and
//! back in. Kept apart from the filter's math: exporting reads the state, importing writes it
//! once, right after the first sample initialised the filter.

use super::heading::HeadingMonitor;
use super::Keel;
use crate::error_state::{ATT, BIAS};
use crate::warm::WarmState;

impl Keel {
    /// The state a restart can take over: the gyro bias and its covariance block, the learnt
    /// magnetic reference, the vibration level.
    pub fn export_warm_state(&self) -> WarmState {
        let p = &self.state.core.p;
        let (norm, dip) = match self.state.heading.reference() {
            Some((n, d)) => (Some(n), Some(d)),
            None => (None, None),
        };
        WarmState {
            gyro_bias_radps: self.state.core.bias.into(),
            gyro_bias_cov: std::array::from_fn(|i| {
                std::array::from_fn(|j| p[(BIAS + i, BIAS + j)])
            }),
            mag_norm: norm,
            mag_dip_rad: dip,
            vibration_mps2: self.vibration_mps2(),
        }
    }

    /// Takes over a saved state (already aged by the caller): the bias and its covariance
    /// block (uncorrelated with the attitude, which the first sample set), the magnetic
    /// reference, the vibration level.
    pub fn import_warm_state(&mut self, w: &WarmState) {
        let core = &mut self.state.core;
        core.bias = w.gyro_bias_radps.into();
        for i in 0..3 {
            for j in 0..3 {
                core.p[(BIAS + i, BIAS + j)] = w.gyro_bias_cov[i][j];
                core.p[(ATT + i, BIAS + j)] = 0.0;
                core.p[(BIAS + j, ATT + i)] = 0.0;
            }
        }
        if let (Some(n), Some(d)) = (w.mag_norm, w.mag_dip_rad) {
            self.state.heading = HeadingMonitor::with_reference(n, d);
        }
        self.state.vibration.set_rms(w.vibration_mps2);
    }

    /// How a saved bias ages: its random walk ((rad/s)²/s, from `gyro_bias_instability` over
    /// `bias_time_constant_s`) and the cold start's variance ((rad/s)²), which it never exceeds.
    pub fn warm_bias_growth(&self) -> (f64, f64) {
        (
            self.coeffs.bias_var_rate,
            self.params.initial_bias_sigma * self.params.initial_bias_sigma,
        )
    }
}

#[cfg(test)]
mod tests {
    use crate::filter::{Filter, FilterConfig};
    use shared::frames::inclination_between;
    use shared::{ImuSample, SampleFlags};

    const RATE_HZ: f64 = 200.0;
    /// A turn-on bias of 4 °/s on x, and some on y and z.
    const BIAS: [f64; 3] = [0.0698, -0.03, 0.02];

    /// A roll swing of ±20° at 0.5 Hz (after `still_s` at rest), with the gyro bias.
    fn sample(k: u64, still_s: f64) -> ImuSample {
        let t = k as f64 / RATE_HZ;
        let w = std::f64::consts::PI;
        let (roll, rate) = if t < still_s {
            (0.0, 0.0)
        } else {
            let tau = t - still_s;
            (0.35 * (w * tau).sin(), 0.35 * w * (w * tau).cos())
        };
        let g = 9.80665;
        let q = [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0];
        ImuSample {
            seq: k,
            t_device_ns: (k as f64 * 1e9 / RATE_HZ) as u64,
            gyro_radps: [rate + BIAS[0], BIAS[1], BIAS[2]],
            acc_mps2: [0.0, g * roll.sin(), g * roll.cos()],
            reference_q: q,
            flags: SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE,
            ..ImuSample::default()
        }
    }

    fn worst_inclination_deg(f: &mut dyn Filter, seconds: f64) -> f64 {
        (0..(seconds * RATE_HZ) as u64)
            .map(|k| {
                let s = sample(k, 0.0);
                inclination_between(f.step(&s).q, s.reference_q).to_degrees()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_warm_started_keel_starts_with_the_bias_it_saved_and_stays_level() {
        // GIVEN a keel that learnt the bias at rest for 20 s.
        let cfg = FilterConfig::default();
        let mut first = cfg.build().unwrap();
        for k in 0..(20.0 * RATE_HZ) as u64 {
            first.step(&sample(k, 1e9));
        }
        let saved = first.warm_state().unwrap();
        for (got, want) in saved.gyro_bias_radps.iter().zip(BIAS) {
            assert!((got - want).abs() < 2e-3, "{saved:?}");
        }
        // WHEN a new one starts in motion from it, and another cold.
        let mut warm = cfg.build().unwrap();
        assert!(warm.set_warm_start(saved));
        let a = warm.step(&sample(0, 0.0));
        assert_eq!(a.gyro_bias_radps, saved.gyro_bias_radps);
        let warm_worst = worst_inclination_deg(warm.as_mut(), 10.0);
        let mut cold = cfg.build().unwrap();
        let cold_worst = worst_inclination_deg(cold.as_mut(), 10.0);
        // THEN the warm one stays within half a degree, the cold one does not (it learns the bias
        // in motion, 4 °/s off meanwhile).
        assert!(warm_worst < 0.5, "warm {warm_worst}° cold {cold_worst}°");
        assert!(
            cold_worst > 0.5 && cold_worst > 4.0 * warm_worst,
            "warm {warm_worst}° cold {cold_worst}°"
        );
    }

    #[test]
    fn the_exported_state_goes_back_in_bit_for_bit() {
        let cfg = FilterConfig::default();
        let mut f = cfg.build().unwrap();
        assert!(
            f.warm_state().is_none(),
            "nothing learnt before the first sample"
        );
        for k in 0..2000 {
            f.step(&sample(k, 5.0));
        }
        let saved = f.warm_state().unwrap();
        let mut g = cfg.build().unwrap();
        g.set_warm_start(saved);
        g.step(&sample(0, 5.0));
        let back = g.warm_state().unwrap();
        assert_eq!(back.gyro_bias_radps, saved.gyro_bias_radps);
        assert_eq!(back.mag_norm, saved.mag_norm);
        // One step of prediction grows the covariance only by the bias random walk.
        for i in 0..3 {
            assert!((back.gyro_bias_cov[i][i] - saved.gyro_bias_cov[i][i]).abs() < 1e-9);
        }
    }

    #[test]
    fn filters_without_a_warm_start_say_so() {
        for filter in [
            crate::filter::FilterKind::Mekf,
            crate::filter::FilterKind::Paper,
        ] {
            let mut f = FilterConfig {
                filter,
                ..Default::default()
            }
            .build()
            .unwrap();
            assert!(!f.set_warm_start(crate::warm::WarmState::default()));
            f.step(&sample(0, 1.0));
            assert!(f.warm_state().is_none());
        }
    }
}
