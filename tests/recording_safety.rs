//! An existing recording is only replaced by one that holds data, never by a failed start.

use crate::util::*;
use std::time::Duration;

const STOP: Duration = Duration::from_secs(60);

/// `run` over `output` on an MTi that is not plugged in, stopped with SIGTERM 2 s later: a run
/// that never records a sample.
fn run_that_records_nothing(sb: &Sandbox, output: &str, extra: &[&str]) {
    let mut args = vec![
        "run",
        "--source",
        "mti",
        "--port",
        "/dev/attitude-no-such-port",
        "--output",
        output,
    ];
    args.extend_from_slice(extra);
    let run = sb.spawn(&args);
    std::thread::sleep(Duration::from_secs(2));
    signal(&run, SIGTERM);
    let _ = wait_output(run, STOP);
}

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
    // WHEN a run over it is stopped before any sample came,
    run_that_records_nothing(&sb, "keep.mcap", &[]);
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
    run_that_records_nothing(&sb, "s.mcap", &["--split-size", "1MiB"]);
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

/// A small file system of its own (tmpfs), unmounted at the end. Needs root (CAP_SYS_ADMIN):
/// elsewhere the test is skipped, unless ATTITUDE_REQUIRE_DISK_FULL_TEST says it must run.
struct SmallDisk {
    dir: std::path::PathBuf,
}

impl SmallDisk {
    fn mount(dir: std::path::PathBuf, size: &str) -> Option<Self> {
        std::fs::create_dir_all(&dir).unwrap();
        let ok = std::process::Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size}"),
                "attitude-test",
            ])
            .arg(&dir)
            .status()
            .is_ok_and(|s| s.success());
        if !ok && std::env::var_os("ATTITUDE_REQUIRE_DISK_FULL_TEST").is_some() {
            panic!("cannot mount a tmpfs for the disk-full test (needs root)");
        }
        ok.then_some(Self { dir })
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.dir)
            .status();
    }
}

#[test]
fn a_full_disk_pauses_the_recording_the_fuser_goes_on_and_logging_resumes_with_space() {
    // GIVEN a recording disk with about 400 kB free (a second or two of recording),
    let sb = Sandbox::new("diskfull");
    let Some(disk) = SmallDisk::mount(sb.path("disk"), "3m") else {
        eprintln!("skipped: no tmpfs (not root)");
        return;
    };
    let ballast = disk.dir.join("ballast");
    std::fs::write(&ballast, vec![0u8; 2_700_000]).unwrap();
    // WHEN a 10 s run at 1 kHz records onto it, and space comes back 5 s in,
    let output = disk.dir.join("s.mcap");
    let output_arg = output.to_string_lossy().into_owned();
    let mut args = synthetic_run("10");
    args.extend(["--output", &output_arg]);
    let run = sb.spawn_captured(&args);
    std::thread::sleep(Duration::from_secs(5));
    std::fs::remove_file(&ballast).unwrap();
    let out = wait_output(run, STOP);
    // THEN the run goes to its end, the logger having said the disk was full,
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_success(&out);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains("recording paused") && stderr.contains("No space left"),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let resumed = disk.dir.join("s.resumed1.mcap");
    assert!(
        stdout.contains(&*resumed.to_string_lossy()),
        "the summary names the continuation: {stdout}"
    );
    // AND the first file keeps its complete chunks, the continuation the rest of the run,
    let first = recording::read_recording(&output).unwrap();
    let second = recording::read_recording(&resumed).unwrap();
    assert!(!first.samples.is_empty());
    assert!(second.complete);
    assert_eq!(second.samples.last().unwrap().seq, 9999);
    let gap = second.samples[0].seq - first.samples.last().unwrap().seq - 1;
    assert!(gap > 0, "some samples could not be written");
    eprintln!("fault-matrix: disk full ~4 s | samples not recorded {gap} | fused 10000 of 10000");
    // AND the fuser never noticed: it fused every sample,
    let final_of = |role: shared::ProcessRole| {
        second
            .health
            .iter()
            .rev()
            .find(|h| h.role == role as u32 && h.final_report == 1)
            .copied()
            .unwrap_or_else(|| panic!("final report of {role:?}"))
    };
    assert_eq!(final_of(shared::ProcessRole::Fuser).samples_out, 10_000);
    // AND the logger counted what it dropped (at least the samples lost between the files).
    assert!(final_of(shared::ProcessRole::Logger).rejected >= gap);
    drop(disk);
}
