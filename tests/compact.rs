//! Compact recordings: the default channels keep every bit `verify` and `replay` need at a
//! fraction of the size; the `ros` profile, explicit topics and `export` bring back the
//! standard messages at full rate; recordings made before the change still read.

use crate::util::*;
use recording::estimate::has_detail;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(120);

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A recording made by the binary of the main branch before compact recordings: 200 samples
/// at 1 kHz of `attitude run` (every channel at full rate).
fn old_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/before-compact.mcap")
}

#[test]
fn a_default_recording_at_1khz_is_at_most_150_bytes_a_sample_and_verifies_bit_for_bit() {
    // GIVEN a default recording of 6 s at 1 kHz through the three processes, and one of every
    // channel at full rate (the ros profile, as recordings were before)
    let sb = Sandbox::new("compactsize");
    for (name, extra) in [("s.mcap", None), ("ros.mcap", Some("--ros"))] {
        let mut args = unpaced_synthetic_run("6");
        // The level a recording made in flight has: unpaced, the logger would compress at its
        // faster unpaced level.
        args.extend(["--output", name, "--compression-level", "6"]);
        args.extend(extra);
        assert_success(&sb.run(&args, WATCHDOG));
    }
    let rec = sb.read_recording("s.mcap");
    assert_eq!(rec.samples.len(), 6000);
    // THEN it holds every sample and every estimate at full rate, the pose at 50 Hz, the
    // filter's internal state at 10 Hz, no duplicate
    let counts = &rec.counts;
    assert_eq!(counts["/imu/sample"], 6000);
    assert_eq!(counts["/attitude/estimate"], 6000);
    assert_eq!(rec.attitudes.len(), 6000);
    let poses = counts["/attitude/pose"];
    assert!((299..=301).contains(&poses), "{poses}");
    let details = counts["/attitude/detail"];
    assert!((59..=61).contains(&details), "{details}");
    let detailed = rec.attitudes.iter().filter(|a| has_detail(a)).count();
    assert_eq!(detailed as u64, counts["/attitude/detail"]);
    // (the first attitude, where the filter initialises, always has its detail)
    assert!(has_detail(&rec.attitudes[0]));
    for topic in ["/imu/data", "/attitude", "/imu/reference", "/imu/mag"] {
        assert!(!counts.contains_key(topic), "{topic}: {counts:?}");
    }
    // AND says so in its session metadata
    let session = &rec.metadata["session"];
    assert_eq!(session["profile"], "compact");
    assert_eq!(
        session["topics"],
        "/imu/sample,/attitude/pose,/attitude/detail,/diagnostics,/attitude/estimate"
    );
    assert_eq!(session["pose_rate_hz"], "50");
    assert_eq!(session["detail_rate_hz"], "10");
    // AND it is at most 150 bytes a sample, under half of every channel (see BENCHMARKS.md
    // "Recording size")
    let size = |name| std::fs::metadata(sb.path(name)).unwrap().len() as f64 / 6000.0;
    let (compact, ros) = (size("s.mcap"), size("ros.mcap"));
    assert!(compact <= 150.0, "{compact:.1} B/sample");
    assert!(compact <= 0.5 * ros, "{compact:.1} vs {ros:.1} B/sample");
    // AND verifies bit for bit: every estimate, and the internal state where it was recorded
    let out = sb.run(&["verify", "s.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(stdout(&out).contains("6000 of 6000"), "{}", stdout(&out));
    assert!(
        stdout(&out).contains(&format!("of the {detailed} recorded with their detail")),
        "{}",
        stdout(&out)
    );

    // AND an export to MCAP brings back every channel at full rate, the internal state of
    // every attitude recomputed (and checked against every recorded field on the way)
    let out = sb.run(&["export", "s.mcap", "-o", "full.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("warning"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let full = sb.read_recording("full.mcap");
    for topic in ["/imu/data", "/imu/sample", "/imu/reference"] {
        assert_eq!(full.counts[topic], 6000, "{topic}");
    }
    for topic in [
        "/attitude",
        "/attitude/pose",
        "/attitude/estimate",
        "/attitude/detail",
    ] {
        assert_eq!(full.counts[topic], 6000, "{topic}");
    }
    assert_eq!(full.samples, rec.samples);
    assert_eq!(full.attitudes.len(), rec.attitudes.len());
    assert!(full.attitudes.iter().all(has_detail));
    for (a, f) in rec.attitudes.iter().zip(&full.attitudes) {
        assert!(same_attitude(a, f), "seq {}", a.seq);
    }
    assert_eq!(full.metadata["session"]["profile"], "ros");
    assert_eq!(full.metadata["fuser"], rec.metadata["fuser"]);
    // AND the export verifies too
    assert_success(&sb.run(&["verify", "full.mcap"], WATCHDOG));
}

#[test]
fn the_ros_profile_and_explicit_topics_choose_the_channels_and_are_recorded() {
    let sb = Sandbox::new("profiles");
    for (extra, name) in [
        (vec!["--ros"], "ros.mcap"),
        (
            vec!["--topics", "/imu/sample,/attitude/detail,/imu/data"],
            "t.mcap",
        ),
    ] {
        let mut args = unpaced_synthetic_run("1");
        args.extend(["--output", name]);
        args.extend(extra);
        assert_success(&sb.run(&args, WATCHDOG));
    }
    let ros = sb.read_recording("ros.mcap");
    for topic in [
        "/imu/data",
        "/imu/sample",
        "/imu/reference",
        "/attitude",
        "/attitude/pose",
        "/attitude/detail",
    ] {
        assert_eq!(ros.counts[topic], 1000, "{topic}");
    }
    assert_eq!(ros.metadata["session"]["profile"], "ros");
    let t = sb.read_recording("t.mcap");
    let topics: Vec<&str> = t.counts.keys().map(String::as_str).collect();
    assert_eq!(topics, ["/attitude/detail", "/imu/data", "/imu/sample"]);
    assert_eq!(t.metadata["session"]["profile"], "topics");
    assert_eq!(
        t.metadata["session"]["topics"],
        "/imu/data,/imu/sample,/attitude/detail"
    );
    // AND an unknown topic is refused before anything starts, naming the key
    let out = sb.run(
        &[
            "run",
            "--duration",
            "1",
            "--topics",
            "/imu/nope",
            "-o",
            "x.mcap",
        ],
        WATCHDOG,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("logger.topics"));
    assert!(!sb.path("x.mcap").exists());
}

#[test]
fn a_recording_made_before_compact_recordings_still_verifies_exports_evaluates_and_replays() {
    let sb = Sandbox::new("oldformat");
    std::fs::copy(old_fixture(), sb.path("old.mcap")).unwrap();
    let old = sb.read_recording("old.mcap");
    assert!(
        old.complete && old.counts["/imu/data"] == 200,
        "{:?}",
        old.counts
    );
    let out = sb.run(&["verify", "old.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(stdout(&out).contains("200 of 200"), "{}", stdout(&out));
    assert_success(&sb.run(&["export", "old.mcap", "-o", "old.csv"], WATCHDOG));
    assert_eq!(
        std::fs::read_to_string(sb.path("old.csv"))
            .unwrap()
            .lines()
            .count(),
        201
    );
    assert_success(&sb.run(&["eval", "old.mcap"], WATCHDOG));
    assert_success(&sb.run(&["summary", "old.mcap"], WATCHDOG));
    let out = sb.run(
        &[
            "run",
            "--source",
            "replay:old.mcap",
            "--speed",
            "max",
            // The filter it was made with (the default then, `keel` in its metadata).
            "--filter",
            "keel-v1",
            "-o",
            "again.mcap",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let again = sb.read_recording("again.mcap");
    assert_eq!(again.samples.len(), 200);
    assert_eq!(again.attitudes.len(), 200);
    for (a, b) in again.attitudes.iter().zip(&old.attitudes) {
        assert!(same_attitude(a, b), "seq {}", a.seq);
    }
}

#[test]
fn summary_of_a_recording_is_the_one_run_printed() {
    // GIVEN a run and its JSON summary
    let sb = Sandbox::new("summarycmd");
    let mut args = unpaced_synthetic_run("2");
    args.extend(["--output", "s.mcap", "--summary-json", "run.json"]);
    assert_success(&sb.run(&args, WATCHDOG));
    // WHEN the summary is asked of the recording afterwards
    let out = sb.run(&["summary", "s.mcap", "--json"], WATCHDOG);
    assert_success(&out);
    // THEN it is the same summary
    let later: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(later, read_json(&sb.path("run.json")));
}
