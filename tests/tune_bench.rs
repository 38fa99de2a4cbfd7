//! `attitude tune` on synthetic static recordings of known noise, and `attitude bench`'s
//! report, both through the real binary.

use crate::util::{assert_success, AttitudeSandbox, Sandbox};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(120);
const RATE_HZ: f64 = 100.0;

/// The noise of one axis: white density N (unit/√Hz), bias instability B (unit), constant
/// bias (unit).
#[derive(Clone, Copy)]
struct AxisModel {
    n: f64,
    b: f64,
    bias: f64,
}

/// Known noise: gyro (rad/s) and accelerometer (m/s²) per axis; the accelerometer sees
/// gravity along z, slightly tilted.
const GYRO: [AxisModel; 3] = [
    AxisModel {
        n: 1.0e-3,
        b: 1.0e-3,
        bias: 0.01,
    },
    AxisModel {
        n: 1.2e-3,
        b: 0.8e-3,
        bias: -0.02,
    },
    AxisModel {
        n: 0.8e-3,
        b: 1.2e-3,
        bias: 0.005,
    },
];
const ACC: [AxisModel; 3] = [
    AxisModel {
        n: 2.0e-3,
        b: 1.0e-3,
        bias: 0.1,
    },
    AxisModel {
        n: 2.0e-3,
        b: 1.0e-3,
        bias: -0.2,
    },
    AxisModel {
        n: 3.0e-3,
        b: 1.0e-3,
        bias: 9.8,
    },
];

/// One axis at rest: constant bias + white noise of density N + flicker noise of bias
/// instability B, the latter as a sum of first-order Gauss–Markov processes with correlation
/// times every half decade from 0.1 s to 10⁴ s, each of variance B²·ln(√10)/π: between those
/// times their sum has IEEE 952's two-sided 1/f spectrum B²/(2πf), whose Allan deviation is
/// the flat 0.664·B.
struct AxisNoise {
    model: AxisModel,
    white_std: f64,
    markov: Vec<(f64, f64, f64)>, // (a, innovation std, state)
}

impl AxisNoise {
    fn new(model: AxisModel, rng: &mut ChaCha8Rng) -> Self {
        let dt = 1.0 / RATE_HZ;
        let ratio = 10f64.sqrt();
        let var = model.b * model.b * ratio.ln() / std::f64::consts::PI;
        let markov = (0..=10)
            .map(|j| {
                let tau = 0.1 * ratio.powi(j);
                let a = (-dt / tau).exp();
                let start: f64 = StandardNormal.sample(rng);
                (a, (var * (1.0 - a * a)).sqrt(), var.sqrt() * start)
            })
            .collect();
        Self {
            model,
            white_std: model.n / dt.sqrt(),
            markov,
        }
    }

    fn next(&mut self, rng: &mut ChaCha8Rng) -> f64 {
        let w: f64 = StandardNormal.sample(rng);
        let mut v = self.model.bias + self.white_std * w;
        for (a, q, x) in &mut self.markov {
            let w: f64 = StandardNormal.sample(rng);
            *x = *a * *x + *q * w;
            v += *x;
        }
        v
    }
}

/// Writes `duration_s` of the static sensor as the CSV `fuse` reads; `turn` adds a rotation
/// of 0.5 rad/s about x for 3 s in the middle.
fn write_static_csv(path: &Path, duration_s: f64, seed: u64, turn: bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gyro: Vec<AxisNoise> = GYRO.iter().map(|m| AxisNoise::new(*m, &mut rng)).collect();
    let mut acc: Vec<AxisNoise> = ACC.iter().map(|m| AxisNoise::new(*m, &mut rng)).collect();
    let n = (duration_s * RATE_HZ) as u64;
    let mut text = String::with_capacity(n as usize * 120);
    text.push_str("t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n");
    for k in 0..n {
        let t = k as f64 / RATE_HZ;
        let _ = write!(text, "{t}");
        for (i, g) in gyro.iter_mut().enumerate() {
            let mut v = g.next(&mut rng);
            if turn && i == 0 && (t - duration_s / 2.0).abs() < 1.5 {
                v += 0.5;
            }
            let _ = write!(text, ",{v:.9e}");
        }
        for a in &mut acc {
            let _ = write!(text, ",{:.9e}", a.next(&mut rng));
        }
        text.push('\n');
    }
    std::fs::write(path, text).expect("write the CSV");
}

fn rel(got: f64, want: f64) -> f64 {
    (got - want).abs() / want
}

fn json_of(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}):\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

#[test]
fn tune_recovers_the_known_noise_of_a_synthetic_static_recording_and_prints_the_settings() {
    // GIVEN 40 min at rest at 100 Hz with known white noise and bias instability per axis
    let sb = Sandbox::new("tuneknown");
    write_static_csv(&sb.path("static.csv"), 2400.0, 42, false);

    // WHEN tune reads it (JSON, and a plot)
    let out = sb.run(
        &["tune", "static.csv", "--json", "--plot", "allan.png"],
        WATCHDOG,
    );
    assert_success(&out);
    let j = json_of(&out);

    // THEN the angle and velocity random walks are within 10 %, the bias instability within
    // 25 %, on every axis
    for (sensor, models) in [("gyro", &GYRO), ("acc", &ACC)] {
        let axes = j[sensor].as_array().expect("three axes");
        assert_eq!(axes.len(), 3);
        for (a, m) in axes.iter().zip(models.iter()) {
            let axis = a["axis"].as_str().unwrap();
            let n = a["white_density"].as_f64().unwrap();
            assert!(rel(n, m.n) < 0.10, "{sensor} {axis}: N {n} vs {}", m.n);
            if sensor == "gyro" {
                let b = a["bias_instability"].as_f64().expect("gyro floor reached");
                assert!(rel(b, m.b) < 0.25, "{sensor} {axis}: B {b} vs {}", m.b);
            }
            assert!(!a["curve"].as_array().unwrap().is_empty());
        }
    }
    // … and the settings for both filters are the worst axis of each.
    let worst = |sensor: &str, key: &str| {
        j[sensor]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a[key].as_f64().unwrap())
            .fold(0.0, f64::max)
    };
    for filter in ["keel", "mekf"] {
        let s = &j["fuser"][filter];
        assert_eq!(
            s["gyro_noise_density"].as_f64(),
            Some(worst("gyro", "white_density"))
        );
        assert_eq!(
            s["gyro_bias_instability"].as_f64(),
            Some(worst("gyro", "bias_instability"))
        );
        assert_eq!(
            s["acc_noise_density"].as_f64(),
            Some(worst("acc", "white_density"))
        );
    }
    let png = std::fs::read(sb.path("allan.png")).expect("the plot");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 1400);

    // The table's settings paste as TOML with exactly the keys the filters take.
    let out = sb.run(&["tune", "static.csv"], WATCHDOG);
    assert_success(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    let toml_part = &text[text.find("[fuser.").expect("a [fuser.…] table")..];
    let cfg: toml::Table = toml::from_str(toml_part).expect("the settings are TOML");
    let fuser = cfg["fuser"].as_table().unwrap();
    assert_eq!(fuser.keys().collect::<Vec<_>>(), ["keel", "mekf"]);
    for filter in ["keel", "mekf"] {
        let t = fuser[filter].as_table().unwrap();
        let mut keys: Vec<&String> = t.keys().collect();
        keys.sort();
        assert_eq!(
            keys,
            [
                "acc_noise_density",
                "gyro_bias_instability",
                "gyro_noise_density"
            ]
        );
        let n = t["gyro_noise_density"].as_float().unwrap();
        assert!(rel(n, 1.2e-3) < 0.10, "worst gyro N {n}");
        let b = t["gyro_bias_instability"].as_float().unwrap();
        assert!(rel(b, 1.2e-3) < 0.25, "worst gyro B {b}");
        let v = t["acc_noise_density"].as_float().unwrap();
        assert!(rel(v, 3.0e-3) < 0.10, "worst acc N {v}");
    }
}

fn assert_refused(out: &std::process::Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr:\n{err}");
    for needle in needles {
        assert!(err.contains(needle), "{needle:?} not in:\n{err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn tune_refuses_a_recording_that_moves_and_says_which_sensor_moved_when() {
    let sb = Sandbox::new("tunemoves");
    write_static_csv(&sb.path("turned.csv"), 300.0, 7, true);
    let out = sb.run(&["tune", "turned.csv"], WATCHDOG);
    assert_refused(&out, &["not a static recording", "gyro's x axis"]);
    // The turn is at 148.5–151.5 s; the 1-s windows wholly inside it start at 149 and 150 s.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("t ≈ 149 s") || err.contains("t ≈ 150 s"),
        "{err}"
    );
}

#[test]
fn tune_refuses_a_recording_too_short_for_the_floor_and_says_how_long_is_needed() {
    let sb = Sandbox::new("tuneshort");
    write_static_csv(&sb.path("short.csv"), 60.0, 8, false);
    let out = sb.run(&["tune", "short.csv"], WATCHDOG);
    assert_refused(
        &out,
        &[
            "too short for a bias-instability estimate",
            "Record at least",
        ],
    );
    // A handful of samples: too short for any Allan point.
    write_static_csv(&sb.path("tiny.csv"), 0.3, 9, false);
    let out = sb.run(&["tune", "tiny.csv"], WATCHDOG);
    assert_refused(&out, &["too short", "samples are needed"]);
}

#[test]
fn bench_json_reports_every_filter_and_only_the_ones_named() {
    let sb = Sandbox::new("benchjson");
    let out = sb.run(&["bench", "--samples", "20000", "--json"], WATCHDOG);
    assert_success(&out);
    let j = json_of(&out);
    assert_eq!(j["samples"].as_u64(), Some(20_000));
    let repeats = j["repeats"].as_u64().expect("repeats") as usize;
    assert!(j["build"].is_string() && j["cpu"].is_string());
    let filters = j["filters"].as_array().expect("filters");
    let names: Vec<&str> = filters
        .iter()
        .map(|f| f["filter"].as_str().unwrap())
        .collect();
    let every: Vec<&str> = <fuser::filter::FilterKind as clap::ValueEnum>::value_variants()
        .iter()
        .map(|k| k.name())
        .collect();
    assert_eq!(names, every);
    for f in filters {
        for key in [
            "samples_per_s",
            "ns_per_step",
            "ns_per_step_min",
            "ns_per_step_max",
            "core_percent_at_2khz",
        ] {
            let v = f[key].as_f64().unwrap_or_else(|| panic!("{key} in {f}"));
            assert!(v.is_finite() && v > 0.0, "{key} = {v}");
        }
        let ns = f["ns_per_step"].as_f64().unwrap();
        let per_s = f["samples_per_s"].as_f64().unwrap();
        assert!(
            rel(ns * per_s, 1e9) < 1e-9,
            "ns/step and samples/s disagree"
        );
        assert!(f["ns_per_step_min"].as_f64().unwrap() <= ns);
        assert!(f["ns_per_step_max"].as_f64().unwrap() >= ns);
        assert_eq!(f["passes_ns_per_step"].as_array().unwrap().len(), repeats);
    }

    let out = sb.run(
        &[
            "bench",
            "--filter",
            "paper",
            "--samples",
            "2000",
            "--repeats",
            "3",
            "--json",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let j = json_of(&out);
    assert_eq!(j["filters"].as_array().unwrap().len(), 1);
    assert_eq!(j["filters"][0]["filter"], "paper");
    assert_eq!(j["repeats"].as_u64(), Some(3));

    let out = sb.run(&["bench", "--filter", "no-such-filter"], WATCHDOG);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("possible values"));
}
