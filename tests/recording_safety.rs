//! An existing recording is only replaced by one that holds data, never by a failed start.

use crate::util::*;
use std::time::Duration;

const STOP: Duration = Duration::from_secs(60);

fn leftovers(sb: &Sandbox) -> Vec<String> {
    std::fs::read_dir(sb.dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn a_run_stopped_before_its_first_sample_leaves_the_existing_recording_as_it_was() {
    // GIVEN a recording worth keeping, and an MTi that is not plugged in.
    let sb = Sandbox::new("keepold");
    std::fs::write(sb.path("keep.mcap"), b"precious").unwrap();
    let run = sb.spawn(&[
        "run",
        "--source",
        "mti",
        "--port",
        "/dev/attitude-no-such-port",
        "--output",
        "keep.mcap",
    ]);
    // WHEN the run is stopped before any sample came,
    std::thread::sleep(Duration::from_secs(2));
    signal(&run, SIGTERM);
    let _ = wait_output(run, STOP);
    // THEN the old recording is untouched and no half-made file is left beside it.
    assert_eq!(std::fs::read(sb.path("keep.mcap")).unwrap(), b"precious");
    assert_eq!(leftovers(&sb), Vec::<String>::new());
}

#[test]
fn a_run_that_records_replaces_the_existing_recording_at_its_first_chunk() {
    let sb = Sandbox::new("replaceold");
    std::fs::write(sb.path("s.mcap"), b"older").unwrap();
    let (_, rec) = sb.run_recording(&synthetic_run("1"), "s.mcap", STOP);
    assert_eq!(rec.samples.len(), 1000);
    assert_eq!(leftovers(&sb), Vec::<String>::new());
}

#[test]
fn no_overwrite_refuses_an_existing_recording_before_anything_starts() {
    let sb = Sandbox::new("nooverwrite");
    std::fs::write(sb.path("keep.mcap"), b"precious").unwrap();
    let mut args = synthetic_run("1");
    args.extend(["--output", "keep.mcap", "--no-overwrite"]);
    let out = sb.run(&args, STOP);
    assert_eq!(out.status.code(), Some(4));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("keep.mcap"), "{err}");
    assert_eq!(std::fs::read(sb.path("keep.mcap")).unwrap(), b"precious");
}

#[test]
fn the_parts_of_an_older_split_recording_outlive_a_run_that_recorded_nothing() {
    // GIVEN three parts of an older split recording,
    let sb = Sandbox::new("keepparts");
    for i in 0..3 {
        std::fs::write(sb.path(&format!("s_{i:03}.mcap")), b"older part").unwrap();
    }
    // WHEN a split run over it is stopped before its first sample,
    let run = sb.spawn(&[
        "run",
        "--source",
        "mti",
        "--port",
        "/dev/attitude-no-such-port",
        "--output",
        "s.mcap",
        "--split-size",
        "1MiB",
    ]);
    std::thread::sleep(Duration::from_secs(2));
    signal(&run, SIGTERM);
    let _ = wait_output(run, STOP);
    // THEN every old part is still there, unchanged.
    for i in 0..3 {
        assert_eq!(
            std::fs::read(sb.path(&format!("s_{i:03}.mcap"))).unwrap(),
            b"older part",
            "part {i}"
        );
    }
    assert_eq!(leftovers(&sb), Vec::<String>::new());
}
