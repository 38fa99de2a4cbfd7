//! `attitude run`: the whole pipeline on the synthetic IMU, read back from its recording.

use crate::util::*;
use shared::{Attitude, ImuSample};
use std::time::Duration;

fn assert_contiguous(seqs: impl Iterator<Item = u64>) -> u64 {
    let mut n = 0;
    for (i, s) in seqs.enumerate() {
        assert_eq!(s, i as u64, "seq not contiguous at index {i}");
        n += 1;
    }
    n
}

/// What the filter the recording names, with the parameters it records, computes offline
/// (`run` gives keel the paper profiles' noise, so not the defaults).
fn offline(rec: &recording::Recording, samples: &[ImuSample]) -> Vec<Attitude> {
    let mut f = fuser::filter::FilterConfig::from_entries(&rec.metadata["fuser"])
        .expect("filter config")
        .build()
        .expect("filter");
    fuser::fuse_offline(f.as_mut(), samples)
}

#[test]
fn run_at_1khz_records_every_sample_with_its_attitude_bit_for_bit() {
    // GIVEN the pipeline in real time at 1 kHz for 3 s.
    let sb = Sandbox::new("run1khz");
    let mut args = synthetic_run("3");
    args.extend(["--output", "s.mcap", "--summary-json", "sum.json"]);
    let out = sb.run(&args, Duration::from_secs(60));
    assert_success(&out);
    // THEN every sample was logged with its attitude, no gap, and a summary was printed.
    let rec = recording::reader::read_recording(&sb.path("s.mcap")).expect("read recording");
    assert!(rec.complete, "recording not finished: {:?}", rec.note);
    assert_eq!(rec.samples.len(), 3000);
    assert_eq!(assert_contiguous(rec.samples.iter().map(|s| s.seq)), 3000);
    assert_eq!(assert_contiguous(rec.attitudes.iter().map(|a| a.seq)), 3000);
    // (The default, compact channels: each sample and estimate once, the pose at 50 Hz, the
    // filter's internal state at 10 Hz.)
    assert_eq!(rec.counts.get("/imu/sample"), Some(&3000));
    assert_eq!(rec.counts.get("/attitude/estimate"), Some(&3000));
    assert!(rec
        .counts
        .get("/attitude/detail")
        .is_some_and(|&n| (29..=31).contains(&n)));
    assert!(rec
        .counts
        .get("/attitude/pose")
        .is_some_and(|&n| (149..=151).contains(&n)));
    assert_eq!(rec.counts.get("/imu/data"), None);
    // AND the attitude stream is bit for bit what the same filter computes offline.
    let again = offline(&rec, &rec.samples);
    for (i, (live, off)) in rec.attitudes.iter().zip(&again).enumerate() {
        assert!(same_attitude(live, off), "first mismatch at sample {i}");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    for word in ["samples", "gaps", "latency", "p99", "filter", "inclination"] {
        assert!(stdout.contains(word), "summary lacks {word:?}:\n{stdout}");
    }
    let sum = read_json(&sb.path("sum.json"));
    assert_eq!(sum["samples_read"], 3000);
    assert_eq!(sum["samples_fused"], 3000);
    assert_eq!(sum["imu_logged"]["gaps"], 0);
    assert!(sum["latency"]["p99_us"].as_f64().unwrap() > 0.0);
    // AND the session metadata says how it was made.
    assert_eq!(rec.metadata["imu-reader"]["profile"], "paper-sim2");
    assert_eq!(rec.metadata["fuser"]["filter"], "keel");
}

#[test]
fn run_at_2khz_with_the_default_filter_loses_no_sample_and_verifies() {
    // GIVEN the pipeline in real time (live flow: a consumer that falls behind loses samples)
    // at the highest rate, 2 kHz, for 3 s, with the default filter. A gap needs a stage to
    // stall for 2 s (the 4096-deep queues); on the loaded 2-core VM the worst latency
    // measured was 15 ms with this debug build and 122 ms with the release build.
    let sb = Sandbox::new("run2khz");
    let out = sb.run(
        &[
            "run",
            "--rate",
            "2000",
            "--duration",
            "3",
            "--output",
            "s.mcap",
            "--summary-json",
            "sum.json",
        ],
        Duration::from_secs(60),
    );
    assert_success(&out);
    // THEN every sample was read, fused and logged, with no gap anywhere.
    let sum = read_json(&sb.path("sum.json"));
    assert_eq!(sum["samples_read"], 6000);
    assert_eq!(sum["samples_fused"], 6000);
    assert_eq!(sum["imu_logged"]["recorded"], 6000);
    assert_eq!(sum["imu_logged"]["gaps"], 0);
    assert_eq!(sum["attitude_logged"]["recorded"], 6000);
    assert_eq!(sum["attitude_logged"]["gaps"], 0);
    assert_eq!(sum["fuser_input_gaps"], 0);
    let rec = recording::reader::read_recording(&sb.path("s.mcap")).expect("read recording");
    assert_eq!(rec.metadata["fuser"]["filter"], "keel");
    assert_eq!(assert_contiguous(rec.attitudes.iter().map(|a| a.seq)), 6000);
    // AND the live attitudes are what the same filter computes offline, bit for bit.
    let again = offline(&rec, &rec.samples);
    for (i, (live, off)) in rec.attitudes.iter().zip(&again).enumerate() {
        assert!(same_attitude(live, off), "first mismatch at sample {i}");
    }
}

/// The paper's filter on one of its simulations; `extra` may set its parameters (without, the
/// profile's own accelerometer noise applies, as in the paper).
fn paper_simulation(profile: &str, extra: &[&str], seed: u64) -> serde_json::Value {
    let sb = Sandbox::new(profile);
    let seed = seed.to_string();
    let mut args = vec![
        "run",
        "--profile",
        profile,
        "--seed",
        &seed,
        "--duration",
        "60",
        "--as-fast-as-possible",
        "--flow",
        "as-fast-as-possible",
        "--filter",
        "paper",
        "--output",
        "s.mcap",
        "--summary-json",
        "sum.json",
    ];
    args.extend_from_slice(extra);
    let out = sb.run(&args, Duration::from_secs(120));
    assert_success(&out);
    let sum = read_json(&sb.path("sum.json"));
    assert_eq!(sum["imu_logged"]["recorded"], 6000, "{sum}");
    assert_eq!(sum["attitude_logged"]["recorded"], 6000, "{sum}");
    assert_eq!(sum["attitude_logged"]["gaps"], 0);
    sum
}

fn rmse(sum: &serde_json::Value, solution: &str, angle: &str) -> f64 {
    sum["accuracy"][solution][angle]["rmse_deg"]
        .as_f64()
        .expect("rmse")
}

fn assert_no_drift(sum: &serde_json::Value, angle: &str) {
    let e = &sum["accuracy"]["filter"][angle];
    let (a, b) = (
        e["first_half_rmse_deg"].as_f64().unwrap(),
        e["second_half_rmse_deg"].as_f64().unwrap(),
    );
    assert!(
        b <= 1.2 * a,
        "{angle} drifts: first half {a}°, second half {b}°"
    );
}

#[test]
fn paper_simulation_1_through_the_pipeline_meets_the_papers_results() {
    for seed in 1..=3 {
        // The profile sets the filter's accelerometer noise to the simulation's 0.0005 (m/s²)²,
        // and the result is the paper's (0.14° pitch, 0.21° roll, by an independent
        // implementation) within 10 %.
        let sum = paper_simulation("paper-sim1", &[], seed);
        for (angle, paper) in [("pitch", 0.14), ("roll", 0.21)] {
            let e = rmse(&sum, "filter", angle);
            assert!(
                (e - paper).abs() <= 0.1 * paper,
                "seed {seed} {angle}: {e}° against the paper's {paper}°"
            );
        }
        for angle in ["pitch", "roll"] {
            assert!(
                rmse(&sum, "filter", angle) < 0.5,
                "seed {seed} {angle}: {sum}"
            );
            assert_no_drift(&sum, angle);
            // The gyro alone drifts.
            let g = &sum["accuracy"]["gyro_only"][angle];
            assert!(
                g["second_half_rmse_deg"].as_f64().unwrap()
                    > 1.5 * g["first_half_rmse_deg"].as_f64().unwrap()
            );
        }
    }
}

#[test]
fn paper_simulation_2_through_the_pipeline_beats_the_accelerometer_alone() {
    for seed in 1..=3 {
        let sum = paper_simulation("paper-sim2", &["--acc-noise-var", "0.01"], seed);
        for angle in ["pitch", "roll"] {
            let f = rmse(&sum, "filter", angle);
            assert!(f < 0.5, "seed {seed} {angle}: {sum}");
            assert_no_drift(&sum, angle);
            assert!(
                f < 0.7 * rmse(&sum, "accelerometer_only", angle),
                "seed {seed} {angle}: {sum}"
            );
            assert!(rmse(&sum, "gyro_only", angle) > 2.0 * f);
        }
    }
}

#[test]
fn two_pipelines_with_different_prefixes_never_see_each_other() {
    let (a, b) = (Sandbox::new("twinA"), Sandbox::new("twinB"));
    let args_a = [
        "run",
        "--rate",
        "500",
        "--duration",
        "2",
        "--output",
        "s.mcap",
    ];
    let args_b = [
        "run",
        "--rate",
        "200",
        "--duration",
        "2",
        "--output",
        "s.mcap",
    ];
    let (ca, cb) = (
        a.command(&args_a)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
        b.command(&args_b)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let (oa, ob) = (
        wait_output(ca, Duration::from_secs(60)),
        wait_output(cb, Duration::from_secs(60)),
    );
    assert_success(&oa);
    assert_success(&ob);
    let ra = recording::reader::read_recording(&a.path("s.mcap")).unwrap();
    let rb = recording::reader::read_recording(&b.path("s.mcap")).unwrap();
    assert_eq!((ra.samples.len(), rb.samples.len()), (1000, 400));
    assert_eq!((ra.attitudes.len(), rb.attitudes.len()), (1000, 400));
}

#[test]
fn a_misspelt_configuration_key_is_a_clear_error_with_exit_code_2() {
    let sb = Sandbox::new("badcfg");
    std::fs::write(sb.path("bad.toml"), "[fuser]\nfilterr = \"paper\"\n").unwrap();
    let out = sb.run(&["run", "--config", "bad.toml"], Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("filterr") && err.contains("bad.toml"), "{err}");
}

#[test]
fn an_out_of_range_rate_is_refused_and_named() {
    let sb = Sandbox::new("badrate");
    let out = sb.run(&["imu-reader", "--rate", "5000"], Duration::from_secs(30));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rate_hz"), "{err}");
}

#[test]
fn on_a_paper_profile_run_gives_keel_and_paper_the_profiles_noise_unless_told_otherwise() {
    // GIVEN the paper's simulation 1 (σ² = 5e-4 for both sensors, 100 Hz)
    let sb = Sandbox::new("papernoise");
    let base = [
        "run",
        "--profile",
        "paper-sim1",
        "--duration",
        "1",
        "--flow",
        "as-fast-as-possible",
        "--as-fast-as-possible",
    ];
    // WHEN it runs with the defaults, and again with keel's accelerometer noise given
    let (_, rec) = sb.run_recording(&base, "a.mcap", Duration::from_secs(120));
    let mut told = base.to_vec();
    told.extend(["-P", "keel.acc_noise_density=0.01"]);
    let (_, told_rec) = sb.run_recording(&told, "b.mcap", Duration::from_secs(120));
    let mut paper = base.to_vec();
    paper.extend(["--filter", "paper"]);
    let (_, paper_rec) = sb.run_recording(&paper, "c.mcap", Duration::from_secs(120));
    // THEN both filters got the profile's figures (keel's per √Hz: σ/√100 = 0.002236), and
    // a value given on the command line wins.
    let value = |rec: &recording::Recording, key: &str| -> f64 {
        rec.metadata["fuser"][key].parse().expect(key)
    };
    assert!((value(&paper_rec, "paper.acc_noise_var") - 5e-4).abs() < 1e-12);
    for key in ["keel.acc_noise_density", "keel.gyro_noise_density"] {
        assert!(
            (value(&rec, key) - 0.05f64.sqrt() / 100.0).abs() < 1e-9,
            "{key}"
        );
    }
    assert_eq!(value(&told_rec, "keel.acc_noise_density"), 0.01);
    assert!((value(&told_rec, "keel.gyro_noise_density") - 0.05f64.sqrt() / 100.0).abs() < 1e-9);
}
