//! `attitude status` against real processes started by hand: every process up with its rate,
//! and one killed with SIGKILL shown down at once.

use crate::util::*;
use std::process::Child;
use std::time::{Duration, Instant};

const STOP: Duration = Duration::from_secs(30);

/// `attitude status --json` (with `extra` options) on the sandbox's prefix, parsed.
pub fn status_json(sb: &Sandbox, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["status", "--json"];
    args.extend(extra);
    let out = sb.run(&args, STOP);
    assert_success(&out);
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "status printed no JSON ({e}):\n{}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// The row of process `name`.
pub fn row<'a>(status: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    status["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no row {name} in {status:#}"))
}

/// Polls `status --json` until `done` holds for it (or the watchdog expires).
pub fn wait_for_status(
    sb: &Sandbox,
    watchdog: Duration,
    done: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let start = Instant::now();
    loop {
        let status = status_json(sb, &[]);
        if done(&status) {
            return status;
        }
        assert!(
            start.elapsed() < watchdog,
            "status never got there:\n{status:#}"
        );
    }
}

fn stop_all(children: &mut [&mut Child]) {
    for child in children.iter_mut() {
        signal(child, SIGTERM);
        let _ = wait_status(child, STOP);
    }
}

#[test]
fn status_shows_each_process_up_with_its_rate_and_a_killed_one_down_within_two_seconds() {
    // GIVEN a pipeline started by hand at 500 Hz.
    let sb = Sandbox::new("status");
    let mut logger = sb.spawn(&["logger", "--output", "s.mcap"]);
    let mut fuser = sb.spawn(&["fuser", "--wait-for-subscribers", "1"]);
    let mut reader = sb.spawn(&[
        "imu-reader",
        "--rate",
        "500",
        "--duration",
        "60",
        "--wait-for-subscribers",
        "2",
    ]);
    // WHEN status is asked.
    let all_up = |s: &serde_json::Value| {
        ["imu-reader", "fuser", "logger"]
            .iter()
            .all(|n| row(s, n)["state"] == "up" && row(s, n)["rate_hz"].is_number())
    };
    let status = wait_for_status(&sb, Duration::from_secs(20), all_up);
    // THEN each is up with its own pid, a sensible rate, CPU and memory.
    for (name, child) in [
        ("imu-reader", &reader),
        ("fuser", &fuser),
        ("logger", &logger),
    ] {
        let r = row(&status, name);
        assert_eq!(r["pid"], child.id(), "{name}: {r:#}");
        let rate = r["rate_hz"].as_f64().unwrap();
        // The logger writes samples, attitudes and health: about twice the sample rate.
        let (low, high) = if name == "logger" {
            (700.0, 1300.0)
        } else {
            (400.0, 600.0)
        };
        assert!((low..high).contains(&rate), "{name} at {rate} Hz: {r:#}");
        assert!(r["cpu_percent"].as_f64().unwrap() >= 0.0, "{r:#}");
        assert!(r["rss_bytes"].as_u64().unwrap() > 1 << 20, "{r:#}");
        assert_eq!(r["gaps"], 0, "{r:#}");
    }
    let f = row(&status, "fuser");
    assert_eq!(f["filter"], "ok", "{f:#}");
    assert!(f["latency_p99_us"].as_f64().unwrap() > 0.0, "{f:#}");
    assert!(f["queue_depth"].as_u64().unwrap() >= 1, "{f:#}");

    // WHEN the fuser is killed without warning,
    signal(&fuser, SIGKILL);
    let _ = wait_status(&mut fuser, STOP);
    let killed = Instant::now();
    // THEN status, asked at once, shows it down (with the pid it had), the others still up.
    let status = status_json(&sb, &["--interval", "0.1"]);
    let seen_after = killed.elapsed();
    let f = row(&status, "fuser");
    assert_eq!(f["state"], "down", "{status:#}");
    assert_eq!(f["pid"], fuser.id());
    assert_eq!(row(&status, "imu-reader")["state"], "up", "{status:#}");
    assert!(
        seen_after < Duration::from_secs(2),
        "down seen after {seen_after:?}"
    );
    stop_all(&mut [&mut reader, &mut logger]);
}

#[test]
fn status_of_a_prefix_with_nothing_running_shows_every_service_down_and_creates_nothing() {
    let sb = Sandbox::new("statusempty");
    let status = status_json(&sb, &["--interval", "0.1"]);
    for name in ["imu-reader", "fuser", "logger"] {
        assert_eq!(row(&status, name)["state"], "down", "{status:#}");
    }
    // A pipeline in the other flow mode starts afterwards: status made no service it would
    // find with the wrong settings.
    let out = sb.run(
        &[
            "run",
            "--duration",
            "0.5",
            "--flow",
            "as-fast-as-possible",
            "-o",
            "after.mcap",
        ],
        STOP,
    );
    assert_success(&out);
}

#[test]
fn a_process_stopped_with_sigstop_shows_stale_and_up_again_once_continued() {
    // GIVEN a fuser that reports every second.
    let sb = Sandbox::new("stale");
    let mut fuser = sb.spawn(&["fuser"]);
    wait_for_status(&sb, Duration::from_secs(20), |s| {
        row(s, "fuser")["state"] == "up"
    });
    // WHEN it is stopped, its node lives but it reports nothing: a watch of 3.3 s says stale.
    signal(&fuser, libc::SIGSTOP);
    let status = status_json(&sb, &["--interval", "1.5"]);
    assert_eq!(row(&status, "fuser")["state"], "stale", "{status:#}");
    // AND once continued it is up again (and still running: SIGCONT stops nothing).
    signal(&fuser, libc::SIGCONT);
    wait_for_status(&sb, Duration::from_secs(20), |s| {
        row(s, "fuser")["state"] == "up"
            && row(s, "fuser")["last_report_age_s"].as_f64() < Some(1.5)
    });
    signal(&fuser, SIGTERM);
    assert!(wait_status(&mut fuser, STOP).success());
}
