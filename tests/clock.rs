//! The clock sync of the samples' measurement times, seen by `attitude status` on a running
//! pipeline: the synthetic source (device time is the host's pacing: no skew) and an emulated
//! MTi whose clock runs fast, behind a 16 ms latency timer.

use crate::status::{row, wait_for_status};
use crate::util::*;
use imu_reader::mti::emulator::{Delivery, Emulator, EmulatorConfig};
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
    let mut reader = sb.spawn(&["imu-reader", "--rate", "400", "--duration", "60"]);
    // WHEN status is asked after the fit converged
    let clock = converged_clock(&sb);
    // THEN it shows no skew (device time is the host's own pacing) and a small jitter
    let skew = clock["skew_ppm"].as_f64().expect("skew");
    assert!(skew.abs() < 50.0, "{clock:#}");
    let p99 = clock["jitter_p99_us"].as_f64().expect("jitter");
    assert!((0.0..5_000.0).contains(&p99), "{clock:#}");
    assert!(clock["jitter_p50_us"].as_f64().expect("p50") <= p99);
    signal(&reader, SIGTERM);
    assert!(wait_status(&mut reader, STOP).success());
}

#[test]
fn status_shows_the_skew_and_the_burst_jitter_of_an_emulated_mti() {
    // GIVEN the reader on an MTi at 400 Hz whose clock runs 100 ppm fast, in 16 ms bursts
    let sb = Sandbox::new("clockmti");
    let emu = Emulator::start(EmulatorConfig {
        clock_skew_ppm: 100.0,
        delivery: Delivery::LatencyTimer(Duration::from_millis(16)),
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let port = emu.port().display().to_string();
    let mut reader = sb.spawn(&[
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
    // WHEN status is asked after the fit converged
    let clock = converged_clock(&sb);
    // THEN it shows the device's skew and a jitter up to the timer's period
    let skew = clock["skew_ppm"].as_f64().expect("skew");
    assert!((skew - 100.0).abs() < 20.0, "{clock:#}");
    let p99 = clock["jitter_p99_us"].as_f64().expect("jitter");
    assert!((8_000.0..40_000.0).contains(&p99), "{clock:#}");
    signal(&reader, SIGTERM);
    assert!(wait_status(&mut reader, STOP).success());
}
