//! The default filter never goes blind: through sustained vibration and motion its error does
//! not grow with time, and vibration present from the first sample does not throw it off.

use fuser::filter::FilterConfig;
use shared::frames::inclination_between;
use synthetic::{Generator, Profile, ScenarioSpec, SyntheticConfig};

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

/// A hand moving the sensor about for 90 s with its orientation nearly held (a few degrees of
/// tilt, a slow 20° yaw): the vertical gyro bias, which the averaged gravity does not see,
/// stays where it was (0 here) instead of taking up the hand's accelerations through the
/// tilt corrections. (It walked to −0.9 °/s, a yaw drift of 50° a minute without a
/// magnetometer, while the horizontal biases stayed within 0.06 °/s.)
#[test]
fn a_hand_moving_the_sensor_does_not_walk_the_vertical_bias_off() {
    let mut pushes = Vec::new();
    let mut t = 2.0;
    let mut k = 0u32;
    while t < 88.0 {
        // A fixed sequence of directions and lengths, spread over the sphere.
        let (a, b) = (f64::from(k) * 2.399_963, f64::from(k % 7) / 7.0 * 2.0 - 0.9);
        let (duration, peak) = (0.4 + 0.1 * f64::from(k % 8), 3.0 + f64::from(k % 10));
        let r = (1.0 - b * b).sqrt();
        pushes.push(format!(
            "{{ kind = \"push\", start_s = {t:.3}, duration_s = {duration:.3}, accel_mps2 = [{:.3}, {:.3}, {:.3}], shape = \"full-sine\" }}",
            peak * r * a.cos(),
            peak * r * a.sin(),
            peak * b
        ));
        t += duration + 0.3 * f64::from(k % 3);
        k += 1;
    }
    let spec = format!(
        r#"rate_hz = 286.0
initial_rpy_deg = [5.0, -8.0, 30.0]
rotation = [{{ duration_s = 90.0, rotations = [
  {{ axis = [1.0, 0.0, 0.0], profile = {{ kind = "oscillation", amplitude_deg = 4.0, frequency_hz = 0.37 }} }},
  {{ axis = [0.0, 1.0, 0.0], profile = {{ kind = "oscillation", amplitude_deg = 3.0, frequency_hz = 0.23 }} }},
  {{ axis = [0.0, 0.0, 1.0], profile = {{ kind = "oscillation", amplitude_deg = 20.0, frequency_hz = 0.05 }} }}] }}]
translation = [{}]
"#,
        pushes.join(", ")
    );
    let cfg = SyntheticConfig {
        profile: Profile::Scenario,
        duration_s: 90.0,
        realtime: false,
        scenario: toml::from_str::<ScenarioSpec>(&spec).unwrap(),
        ..Default::default()
    };
    let mut filter = FilterConfig::default().build().unwrap();
    let mut worst = [0.0f64; 3];
    for s in Generator::new(&cfg).unwrap() {
        let a = filter.step(&s);
        if s.t_device_ns as f64 * 1e-9 > 10.0 {
            for (w, b) in worst.iter_mut().zip(a.gyro_bias_radps) {
                *w = w.max(b.abs().to_degrees());
            }
        }
    }
    eprintln!("largest bias estimate after 10 s (°/s, true 0): {worst:.3?}");
    assert!(worst[2] < 0.05, "vertical: {:.3} °/s", worst[2]);
    assert!(worst[0] < 0.2 && worst[1] < 0.2, "horizontal: {worst:.3?}");
}
