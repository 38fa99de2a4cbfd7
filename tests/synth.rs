//! `attitude synth`: the hard set and single profiles written to files, and read back by the
//! offline tools.

use crate::util::*;
use shared::SampleFlags;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(120);

fn json_of(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn synth_writes_the_hard_set_with_a_manifest_that_fuse_and_eval_read() {
    let sb = Sandbox::new("synth_set");
    let out = sb.run(
        &[
            "synth",
            "--set",
            "hard",
            "--out-dir",
            "set",
            "--seed",
            "5",
            "--duration",
            "3",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let manifest = read_json(&sb.path("set/manifest.json"));
    assert_eq!(manifest["set"], "hard");
    let files = manifest["files"].as_array().expect("files");
    assert_eq!(files.len(), 13 * 3);
    for f in files {
        let name = f["file"].as_str().unwrap();
        let text = std::fs::read_to_string(sb.path(&format!("set/{name}"))).unwrap();
        let rate = f["rate_hz"].as_f64().unwrap();
        assert_eq!(f["samples"].as_f64().unwrap(), 3.0 * rate, "{name}");
        assert_eq!(text.lines().count() as f64, 3.0 * rate + 1.0, "{name}");
        let header = text.lines().next().unwrap();
        let mag = f["scenario"].as_str().unwrap().starts_with("mag-");
        assert_eq!(f["mag"], mag, "{name}");
        assert_eq!(header.contains("mag_x"), mag, "{name}");
        assert!(header.ends_with(
            "true_bias_x,true_bias_y,true_bias_z,true_acc_bias_x,true_acc_bias_y,true_acc_bias_z"
        ));
        assert_eq!(f["seed"], 5);
    }

    // fuse and eval read a file as it is; the gyro alone follows the truth through the
    // flips (so the gyro and the truth quaternion agree end to end), the accelerometer alone
    // follows the vertical up to the mild rotor hum (about 0.3 m/s², 2°).
    assert_success(&sb.run(&["fuse", "set/flips_400hz.csv", "-o", "est.csv"], WATCHDOG));
    let out = sb.run(
        &[
            "eval",
            "est.csv",
            "--against",
            "set/flips_400hz.csv",
            "--json",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let eval = json_of(&out);
    assert_eq!(eval["compared"], 1200);
    let incl = |who: &str| {
        eval["accuracy"][who]["inclination"]["rmse_deg"]
            .as_f64()
            .unwrap()
    };
    assert!(incl("gyro_only") < 1.0, "{eval}");
    assert!(incl("accelerometer_only") < 3.0, "{eval}");

    // A magnetometer file keeps its field through an import.
    assert_success(&sb.run(
        &[
            "import",
            "csv",
            "set/mag-disturbed_100hz.csv",
            "-o",
            "m.mcap",
        ],
        WATCHDOG,
    ));
    let rec = recording::read_recording(&sb.path("m.mcap")).unwrap();
    assert_eq!(rec.samples.len(), 300);
    assert!(rec.samples.iter().all(|s| s.has(SampleFlags::MAG)));
    let field = rec.samples[0].mag_au;
    let norm = field.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!((norm - 1.0).abs() < 0.05, "{field:?}");
}

#[test]
fn the_same_seed_writes_the_same_bytes_and_another_seed_other_ones() {
    let sb = Sandbox::new("synth_seed");
    for (file, seed) in [("a.csv", "3"), ("b.csv", "3"), ("c.csv", "4")] {
        let args = [
            "synth",
            "--profile",
            "tumble",
            "--rate",
            "100",
            "--duration",
            "2",
            "--seed",
            seed,
            "-o",
            file,
        ];
        assert_success(&sb.run(&args, WATCHDOG));
    }
    let read = |f: &str| std::fs::read(sb.path(f)).unwrap();
    assert_eq!(read("a.csv"), read("b.csv"));
    assert_ne!(read("a.csv"), read("c.csv"));
}

#[test]
fn synth_static_writes_a_recording_with_the_noise_density_asked_for() {
    let sb = Sandbox::new("synth_static");
    let args = [
        "synth",
        "--profile",
        "static",
        "--duration",
        "60",
        "--gyro-noise-density",
        "2e-3",
        "--gyro-bias-instability",
        "0",
        "--gyro-random-walk",
        "0",
        "-o",
        "static.mcap",
    ];
    assert_success(&sb.run(&args, WATCHDOG));
    let rec = recording::read_recording(&sb.path("static.mcap")).unwrap();
    assert_eq!(rec.samples.len(), 6000);
    assert_eq!(rec.metadata["imu-reader"]["source"], "synthetic");
    // White noise of density N at 100 Hz: per-sample std N·√100.
    let x: Vec<f64> = rec.samples.iter().map(|s| s.gyro_radps[0]).collect();
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let std = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
    assert!((std / 0.02 - 1.0).abs() < 0.05, "{std}");
    let bad = sb.run(
        &[
            "synth",
            "--profile",
            "paper-sim2",
            "--gyro-noise-density",
            "1",
            "-o",
            "p.csv",
        ],
        WATCHDOG,
    );
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("scenario profiles"));
}
