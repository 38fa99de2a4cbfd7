//! The clock sync of the samples' measurement times, seen by `attitude status` on a running
//! pipeline: the synthetic source (device time is the host's pacing: no skew) and an emulated
//! MTi whose clock runs fast, behind a 16 ms latency timer.

use crate::mti::{bursty_emulator, clock_timing};
use crate::status::{row, wait_for_status};
use crate::util::*;
use std::time::Duration;

const STOP: Duration = Duration::from_secs(30);

/// Waits until `status` shows the reader's clock sync converged: its `clock` object.
fn converged_clock(sb: &Sandbox) -> serde_json::Value {
    let status = wait_for_status(sb, Duration::from_secs(40), |s| {
        row(s, "imu-reader")["clock"]["converged"] == true
    });
    row(&status, "imu-reader")["clock"].clone()
}

#[test]
fn status_shows_the_clock_sync_of_the_synthetic_source_converged_without_skew() {
    // GIVEN the reader alone on the synthetic source in real time
    let sb = Sandbox::new("clocksynth");
    let reader = sb.spawn(&["imu-reader", "--rate", "400", "--duration", "60"]);
    // WHEN status is asked after the fit converged
    let clock = converged_clock(&sb);
    // THEN it shows no skew (device time is the host's own pacing) and a small jitter
    let skew = clock["skew_ppm"].as_f64().expect("skew");
    assert!(skew.abs() < 50.0, "{clock:#}");
    let p99 = clock["jitter_p99_us"].as_f64().expect("jitter");
    // (The reader's wake-ups on a machine shared with other tests: up to milliseconds.)
    assert!((0.0..100_000.0).contains(&p99), "{clock:#}");
    assert!(clock["jitter_p50_us"].as_f64().expect("p50") <= p99);
    signal(&reader, SIGTERM);
    assert_success(&wait_output(reader, STOP));
}

#[test]
fn status_shows_the_skew_and_the_burst_jitter_of_an_emulated_mti() {
    // GIVEN the reader on an MTi at 400 Hz whose clock runs 100 ppm fast, in 16 ms bursts
    let _timing = clock_timing();
    let sb = Sandbox::new("clockmti");
    let emu = bursty_emulator(100.0);
    let port = emu.port().display().to_string();
    let reader = sb.spawn(&[
        "imu-reader",
        "--source",
        "mti",
        "--port",
        &port,
        "--rate",
        "400",
        "--duration",
        "60",
    ]);
    // WHEN status is asked once the fit converged and its window is full (10 s)
    converged_clock(&sb);
    std::thread::sleep(Duration::from_secs(7));
    let clock = row(&crate::status::status_json(&sb, &[]), "imu-reader")["clock"].clone();
    // THEN it shows the device's skew and a jitter up to the timer's period
    assert_eq!(clock["converged"], true, "{clock:#}");
    let skew = clock["skew_ppm"].as_f64().expect("skew");
    assert!((skew - 100.0).abs() < 30.0, "{clock:#}");
    let p99 = clock["jitter_p99_us"].as_f64().expect("jitter");
    assert!((8_000.0..40_000.0).contains(&p99), "{clock:#}");
    signal(&reader, SIGTERM);
    assert_success(&wait_output(reader, STOP));
}
