//! Damaged inputs never pass as good: every damaged chunk is reported on stderr with its byte
//! offset and what was lost, and the exit status says so (`--allow-damaged` accepts); an
//! output that is the input by inode is refused; a failed write leaves nothing behind; `eval`
//! with nothing to compare says so.

use crate::util::*;
use std::path::Path;
use std::process::Output;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(120);

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A recording made offline: `secs` s of paper sim 2 at 1 kHz, fused (samples, attitudes,
/// fuser metadata), in chunks of 1 s.
fn fused_recording(sb: &Sandbox, name: &str, secs: &str) {
    let raw = format!("{name}.raw.mcap");
    let out = sb.run(
        &[
            "synth",
            "--profile",
            "paper-sim2",
            "--rate",
            "1000",
            "--duration",
            secs,
            "-o",
            &raw,
        ],
        WATCHDOG,
    );
    assert_success(&out);
    assert_success(&sb.run(&["fuse", &raw, "-o", name], WATCHDOG));
}

/// The top-level records of an MCAP file: (offset, opcode, length of the body).
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() - 8 {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((at, bytes[at], len));
        at += 9 + len;
    }
    out
}

/// Counts the data rows of a CSV file.
fn rows(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count() - 1
}

#[test]
fn a_flipped_byte_in_a_chunk_is_reported_with_its_offset_by_every_tool_and_fails_unless_allowed() {
    // GIVEN a closed recording of 4 s with one byte flipped inside its third chunk
    let sb = Sandbox::new("damagedchunk");
    fused_recording(&sb, "good.mcap", "4");
    let mut bytes = std::fs::read(sb.path("good.mcap")).unwrap();
    let chunks: Vec<_> = records(&bytes)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .collect();
    assert!(chunks.len() >= 4, "{chunks:?}");
    let (offset, _, len) = chunks[2];
    bytes[offset + 9 + len / 2] ^= 0x40;
    std::fs::write(sb.path("bad.mcap"), &bytes).unwrap();
    let needle = format!("damaged at byte {offset}");

    // WHEN each tool reads it
    for args in [
        vec!["export", "bad.mcap", "-o", "x.csv"],
        vec!["fuse", "bad.mcap", "-o", "y.mcap"],
        vec!["fuse", "bad.mcap", "-o", "y.csv"],
        vec!["eval", "bad.mcap"],
        vec!["plot", "bad.mcap", "-o", "p.png"],
        vec!["verify", "bad.mcap"],
        vec!["summary", "bad.mcap"],
    ] {
        let out = sb.run(&args, WATCHDOG);
        let err = stderr(&out);
        // THEN it names the damaged chunk by its offset and what was lost, and fails
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(&needle), "{args:?}: {err}");
        assert!(
            err.contains("lost") && err.contains("--allow-damaged"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // AND no output, and nothing half-written, was left behind
    let left: Vec<String> = std::fs::read_dir(sb.path("."))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with("good.mcap") && n != "bad.mcap")
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // AND with --allow-damaged the tools go on with what could be read, still saying what
    // was lost
    let out = sb.run(
        &["export", "bad.mcap", "-o", "x.csv", "--allow-damaged"],
        WATCHDOG,
    );
    assert_success(&out);
    assert!(stderr(&out).contains(&needle), "{}", stderr(&out));
    let kept = rows(&sb.path("x.csv"));
    assert!(kept > 2000 && kept < 4000, "{kept}");
    for args in [
        vec!["fuse", "bad.mcap", "-o", "y.mcap", "--allow-damaged"],
        vec!["eval", "bad.mcap", "--allow-damaged"],
        vec!["plot", "bad.mcap", "-o", "p.png", "--allow-damaged"],
    ] {
        let out = sb.run(&args, WATCHDOG);
        assert_success(&out);
        assert!(stderr(&out).contains(&needle), "{args:?}: {}", stderr(&out));
    }

    // AND the replay source refuses it too: the run fails and says why
    let out = sb.run(
        &[
            "run",
            "--source",
            "replay:bad.mcap",
            "--speed",
            "max",
            "-o",
            "replayed.mcap",
        ],
        WATCHDOG,
    );
    let err = stderr(&out);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains(&needle) && err.contains("--allow-damaged"),
        "{err}"
    );
}

#[test]
fn no_random_bit_flip_loses_rows_without_a_message() {
    // GIVEN a small closed recording, and the rows an export of it gives
    let sb = Sandbox::new("bitflips");
    fused_recording(&sb, "good.mcap", "3");
    assert_success(&sb.run(&["export", "good.mcap", "-o", "good.csv"], WATCHDOG));
    let full = rows(&sb.path("good.csv"));
    let bytes = std::fs::read(sb.path("good.mcap")).unwrap();
    // WHEN single bits are flipped at 40 pseudo-random places (a fixed seed)
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut outcomes = (0, 0);
    for i in 0..40 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let at = (x % bytes.len() as u64) as usize;
        let mut flipped = bytes.clone();
        flipped[at] ^= 1 << (x >> 61);
        let name = format!("f{i}.mcap");
        std::fs::write(sb.path(&name), &flipped).unwrap();
        let csv = format!("f{i}.csv");
        let out = sb.run(&["export", &name, "-o", &csv], WATCHDOG);
        let err = stderr(&out);
        // THEN the export either keeps every row, or fails saying what is wrong: never
        // fewer rows with status 0
        assert!(!err.contains("panicked"), "flip at {at}: {err}");
        if out.status.success() {
            assert_eq!(
                rows(&sb.path(&csv)),
                full,
                "flip at byte {at}: rows lost silently"
            );
            outcomes.0 += 1;
        } else {
            assert!(err.contains("error:"), "flip at {at}: {err}");
            assert!(!sb.path(&csv).exists(), "flip at {at}: an output was left");
            outcomes.1 += 1;
        }
        let _ = std::fs::remove_file(sb.path(&name));
        let _ = std::fs::remove_file(sb.path(&csv));
    }
    // (Most of the file is chunk data, so most flips are caught.)
    assert!(outcomes.1 > 20, "{outcomes:?}");
}

#[test]
fn an_output_that_is_the_input_by_a_hard_link_is_refused_and_the_input_kept() {
    // GIVEN a recording and hard links to it under other names
    let sb = Sandbox::new("hardlink");
    fused_recording(&sb, "in.mcap", "1");
    let before = std::fs::read(sb.path("in.mcap")).unwrap();
    std::fs::hard_link(sb.path("in.mcap"), sb.path("link.mcap")).unwrap();
    std::fs::hard_link(sb.path("in.mcap"), sb.path("link.csv")).unwrap();
    std::fs::hard_link(sb.path("in.mcap"), sb.path("link.png")).unwrap();
    // WHEN a tool is told to write over one of them
    for args in [
        vec!["fuse", "in.mcap", "-o", "link.mcap"],
        vec!["fuse", "in.mcap", "-o", "link.csv"],
        vec!["export", "in.mcap", "-o", "link.csv"],
        vec!["export", "in.mcap", "-o", "link.mcap"],
        vec!["plot", "in.mcap", "-o", "link.png"],
        vec![
            "run",
            "--source",
            "replay:in.mcap",
            "--speed",
            "max",
            "-o",
            "link.mcap",
        ],
    ] {
        let out = sb.run(&args, WATCHDOG);
        let err = stderr(&out);
        // THEN it refuses, naming the input, and the input is untouched
        assert_ne!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(
            err.contains("is the input") || err.contains("is also"),
            "{args:?}: {err}"
        );
        assert_eq!(
            std::fs::read(sb.path("in.mcap")).unwrap(),
            before,
            "{args:?}"
        );
    }
}

#[test]
fn eval_with_no_estimate_matching_a_reference_says_so_instead_of_printing_zero_errors() {
    // GIVEN an estimate, and a reference whose device times all fall between its samples'
    let sb = Sandbox::new("evalnone");
    fused_recording(&sb, "est.mcap", "1");
    let mut csv = String::from("t_ns,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,q_w,q_x,q_y,q_z\n");
    for k in 0..500u64 {
        csv.push_str(&format!(
            "{},0,0,0,0,0,9.81,1,0,0,0\n",
            k * 1_000_000 + 500_000
        ));
    }
    std::fs::write(sb.path("ref.csv"), csv).unwrap();
    // WHEN it is evaluated against it
    let out = sb.run(&["eval", "est.mcap", "--against", "ref.csv"], WATCHDOG);
    let err = stderr(&out);
    // THEN it fails, saying that nothing could be compared, and prints no table of zeros
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("0 of 1000 estimates"), "{err}");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("0.000"));
}
