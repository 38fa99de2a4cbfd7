//! Inputs a careless or hostile user gives the tools, on the real binary: a FIFO as a
//! recording, a replay speed that would never end, a CSV header of a megabyte, a recording
//! whose summary has a damaged schema, a recording the offline `fuse` made.

use crate::util::*;
use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

const WATCHDOG: Duration = Duration::from_secs(60);

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
}

/// A CSV of `n` samples at 100 Hz, level and still; row `nan_row` has a NaN specific force.
fn still_csv(path: &Path, n: usize, nan_row: Option<usize>) {
    let mut text = String::from("t_ns,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n");
    for i in 0..n {
        let z = if Some(i) == nan_row {
            "NaN".to_owned()
        } else {
            "9.80665".to_owned()
        };
        text.push_str(&format!(
            "{},0,0,{z},0,0,0\n",
            1_000_000_000 + i * 10_000_000
        ));
    }
    fs::write(path, text).unwrap();
}

#[test]
fn a_fifo_given_as_input_is_refused_at_once_by_every_offline_tool() {
    let sb = Sandbox::new("fifoinput");
    mkfifo(&sb.path("in.mcap"));
    mkfifo(&sb.path("in.csv"));
    for args in [
        &["fuse", "in.mcap", "-o", "out.mcap"][..],
        &["fuse", "in.csv", "-o", "out.csv"],
        &["summary", "in.mcap"],
        &["verify", "in.mcap"],
        &["export", "in.mcap", "-o", "out.csv"],
        &["import", "csv", "in.csv", "-o", "imp.mcap"],
        &["eval", "in.mcap"],
    ] {
        // WHEN a tool is given a FIFO (no writer: opening it would wait for ever)
        let started = Instant::now();
        let out = sb.run(args, WATCHDOG);
        // THEN it fails at once, saying what the input is
        assert!(!out.status.success(), "{args:?}");
        let err = stderr_of(&out);
        assert!(err.contains("FIFO"), "{args:?}: {err}");
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{args:?} took {:?}",
            started.elapsed()
        );
    }
}

#[test]
fn a_replay_speed_that_would_never_end_is_refused_as_bad_usage() {
    let sb = Sandbox::new("tinyspeed");
    fs::write(sb.path("r.mcap"), b"").unwrap();
    for speed in ["1e-300", "0", "2e6", "nan"] {
        let out = sb.run(
            &["run", "--source", "replay:r.mcap", "--speed", speed],
            WATCHDOG,
        );
        assert_eq!(out.status.code(), Some(2), "{speed}: {}", stderr_of(&out));
        assert!(stderr_of(&out).contains("0.001"), "{}", stderr_of(&out));
    }
    fs::write(
        sb.path("c.toml"),
        "[reader]\nsource = \"replay:r.mcap\"\n[reader.replay]\nspeed = \"1e-300\"\n",
    )
    .unwrap();
    let out = sb.run(&["config", "check", "c.toml"], WATCHDOG);
    assert_eq!(out.status.code(), Some(2), "{}", stderr_of(&out));
}

#[test]
fn a_csv_with_a_megabyte_header_is_refused_without_echoing_it() {
    let sb = Sandbox::new("bigheader");
    let header = "y".repeat(1 << 20);
    fs::write(sb.path("big.csv"), format!("{header}\n1\n")).unwrap();
    let many: Vec<String> = (0..100_000).map(|i| format!("col{i}")).collect();
    fs::write(sb.path("wide.csv"), format!("{}\n1\n", many.join(","))).unwrap();
    for input in ["big.csv", "wide.csv"] {
        let out = sb.run(&["fuse", input, "-o", "o.mcap"], WATCHDOG);
        assert!(!out.status.success());
        let err = stderr_of(&out);
        assert!(err.len() < 4000, "{input}: {} bytes of error", err.len());
        assert!(err.contains("no column"), "{input}: {err}");
    }
}

#[test]
fn the_summary_of_a_recording_the_offline_fuse_made_counts_the_rejected_samples() {
    let sb = Sandbox::new("fusedsummary");
    still_csv(&sb.path("in.csv"), 500, Some(200));
    assert_success(&sb.run(&["fuse", "in.csv", "-o", "fused.mcap"], WATCHDOG));
    let out = sb.run(&["summary", "fused.mcap", "--json"], WATCHDOG);
    assert_success(&out);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["fuser_rejected"], 1, "{summary:#}");
}

/// Byte offsets of the records of the summary section of an MCAP file: (offset, opcode).
fn summary_records(bytes: &[u8]) -> Vec<(usize, u8)> {
    // Footer: opcode 0x02, length, summary_start, summary_offset_start, summary_crc; then the
    // magic (8 bytes).
    let footer = bytes.len() - 8 - (1 + 8 + 8 + 8 + 4);
    assert_eq!(bytes[footer], 0x02, "footer");
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
    let mut at = u64_at(footer + 9);
    let mut out = Vec::new();
    while at < footer {
        out.push((at, bytes[at]));
        at += 9 + u64_at(at + 1);
    }
    out
}

#[test]
fn a_flipped_byte_in_a_schema_of_the_summary_leaves_a_file_with_intact_chunks_readable() {
    let sb = Sandbox::new("summaryschema");
    still_csv(&sb.path("in.csv"), 1000, None);
    assert_success(&sb.run(&["fuse", "in.csv", "-o", "rec.mcap"], WATCHDOG));
    let path = sb.path("rec.mcap");
    let mut bytes = fs::read(&path).unwrap();
    // GIVEN one byte of the first schema name of the summary section flipped
    let (schema, _) = summary_records(&bytes)
        .into_iter()
        .find(|(_, op)| *op == 0x03)
        .expect("a schema record in the summary");
    // Schema: opcode, length (8), id (2), name length (4), name.
    bytes[schema + 9 + 2 + 4 + 3] ^= 0x20;
    fs::write(&path, &bytes).unwrap();
    // WHEN it is read with --allow-damaged THEN every sample is there, and the damaged copy
    // is reported
    let out = sb.run(
        &["summary", "rec.mcap", "--json", "--allow-damaged"],
        WATCHDOG,
    );
    assert_success(&out);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["imu_logged"]["recorded"], 1000, "{summary:#}");
    assert!(stderr_of(&out).contains("schema"), "{}", stderr_of(&out));
    let out = sb.run(
        &["fuse", "rec.mcap", "--allow-damaged", "-o", "again.csv"],
        WATCHDOG,
    );
    assert_success(&out);
    // AND without it the damage is refused, named
    let out = sb.run(&["summary", "rec.mcap"], WATCHDOG);
    assert_eq!(out.status.code(), Some(1), "{}", stderr_of(&out));
    assert!(stderr_of(&out).contains("--allow-damaged"));
}

#[test]
fn every_bad_command_line_value_exits_2() {
    let sb = Sandbox::new("exitcodes");
    still_csv(&sb.path("in.csv"), 100, None);
    for args in [
        &["fuse", "in.csv", "-P", "x=-1", "-o", "o.mcap"][..],
        &["fuse", "in.csv", "-P", "x=nan", "-o", "o.mcap"],
        &[
            "fuse",
            "in.csv",
            "-P",
            "keel.acc_noise_density=-1",
            "-o",
            "o.mcap",
        ],
        &[
            "fuse",
            "in.csv",
            "-P",
            "keel.acc_noise_density=nan",
            "-o",
            "o.mcap",
        ],
        &["fuse", "in.csv", "-o", "y.txt"],
        &["export", "in.txt", "-o", "o.csv"],
    ] {
        let out = sb.run(args, WATCHDOG);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr_of(&out));
    }
}

/// The files in /dev/shm whose names carry `prefix` (iceoryx2's and our lock files).
fn shm_files_of(prefix: &str) -> Vec<String> {
    fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(prefix))
        .collect()
}

#[test]
fn a_run_that_stops_cleanly_leaves_nothing_of_its_prefix_in_shared_memory() {
    let sb = Sandbox::new("leftovers");
    let (_, rec) = sb.run_recording(
        &["run", "--rate", "200", "--duration", "1"],
        "l.mcap",
        WATCHDOG,
    );
    assert_eq!(rec.samples.len(), 200);
    assert_eq!(shm_files_of(&sb.prefix), Vec::<String>::new());
    // AND the prefix works again at once.
    let (_, rec) = sb.run_recording(
        &["run", "--rate", "200", "--duration", "1"],
        "m.mcap",
        WATCHDOG,
    );
    assert_eq!(rec.samples.len(), 200);
    assert_eq!(shm_files_of(&sb.prefix), Vec::<String>::new());
}
