//! The default filter never goes blind: through sustained vibration and motion its error does
//! not grow with time, and vibration present from the first sample does not throw it off.

use fuser::filter::FilterConfig;
use shared::frames::inclination_between;
use synthetic::{Generator, Profile, SyntheticConfig};

/// Inclination RMSE (degrees) per `window_s` of the profile at `rate_hz`, with the default
/// filter.
fn windowed_inclination_rmse(
    profile: Profile,
    seed: u64,
    rate_hz: f64,
    duration_s: f64,
    window_s: f64,
) -> Vec<f64> {
    windowed_inclination_rmse_with(
        &FilterConfig::default(),
        profile,
        seed,
        rate_hz,
        duration_s,
        window_s,
    )
}

/// [`windowed_inclination_rmse`] with the filter `filter`.
fn windowed_inclination_rmse_with(
    filter: &FilterConfig,
    profile: Profile,
    seed: u64,
    rate_hz: f64,
    duration_s: f64,
    window_s: f64,
) -> Vec<f64> {
    let cfg = SyntheticConfig {
        profile,
        seed,
        rate_hz: Some(rate_hz),
        duration_s,
        realtime: false,
        ..Default::default()
    };
    let mut filter = filter.build().unwrap();
    let mut sums: Vec<(f64, usize)> = Vec::new();
    for s in Generator::new(&cfg).unwrap() {
        let a = filter.step(&s);
        let w = (s.t_device_ns as f64 * 1e-9 / window_s) as usize;
        if sums.len() <= w {
            sums.resize(w + 1, (0.0, 0));
        }
        let e = inclination_between(a.q, s.reference_q).to_degrees();
        sums[w].0 += e * e;
        sums[w].1 += 1;
    }
    sums.iter()
        .filter(|(_, n)| *n > 0)
        .map(|(se, n)| (se / *n as f64).sqrt())
        .collect()
}

#[test]
fn a_ten_minute_vibrating_hover_with_a_drifting_bias_has_no_error_growing_with_time() {
    for seed in [1, 2] {
        let per_minute = windowed_inclination_rmse(Profile::LongHover, seed, 100.0, 600.0, 60.0);
        eprintln!("seed {seed}: inclination RMSE per minute {per_minute:.2?}");
        assert_eq!(per_minute.len(), 10);
        assert!(
            per_minute[9] <= 1.5 * per_minute[1],
            "seed {seed}: minute 10 {:.2}° against minute 2 {:.2}°",
            per_minute[9],
            per_minute[1]
        );
        for (m, e) in per_minute.iter().enumerate() {
            assert!(*e < 4.0, "seed {seed}, minute {}: {e:.2}°", m + 1);
        }
    }
}

/// The hover's bias drifts by tenths of a degree per second within tens of seconds: keel's
/// faster drift about the horizontal axes (`tilt_bias_instability`) follows it, where the
/// slow bias model alone lets it through the average into the tilt (2.0–2.3° against
/// 1.4–1.5° over the whole flight, measured at 100 and 400 Hz on two seeds).
#[test]
fn a_bias_drifting_in_a_hover_is_followed_instead_of_tilting_the_estimate() {
    let mut slow = FilterConfig::default();
    slow.keel.tilt_bias_instability = 0.0;
    for seed in [1, 2] {
        let rmse = |cfg: &FilterConfig| {
            let w =
                windowed_inclination_rmse_with(cfg, Profile::LongHover, seed, 100.0, 600.0, 60.0);
            (w.iter().map(|e| e * e).sum::<f64>() / w.len() as f64).sqrt()
        };
        let (default, slow) = (rmse(&FilterConfig::default()), rmse(&slow));
        eprintln!(
            "seed {seed}: {default:.2}° with the faster horizontal drift, {slow:.2}° without"
        );
        assert!(
            default < 0.8 * slow,
            "seed {seed}: {default:.2}° against {slow:.2}°"
        );
    }
}

#[test]
fn vibration_from_the_first_sample_does_not_throw_the_estimate_off() {
    for rate in [100.0, 400.0] {
        let per_5s = windowed_inclination_rmse(Profile::VibrationStart, 1, rate, 60.0, 5.0);
        eprintln!("{rate} Hz: inclination RMSE per 5 s {per_5s:.2?}");
        // A single sample points tens of degrees off; the mean of the first ones does not, and
        // once the bias is learnt (no rest phase tells it here) the error is that of a hover.
        for (w, e) in per_5s.iter().enumerate() {
            let bound = if w < 3 { 6.0 } else { 2.5 };
            assert!(
                *e < bound,
                "{rate} Hz, {}–{} s: {e:.2}°",
                5 * w,
                5 * (w + 1)
            );
        }
    }
}
