//! Each service alone, started in any order; a late subscriber just starts receiving; a
//! SIGKILLed logger leaves every complete chunk readable; harmless signals stop nothing.

use crate::util::*;
use std::process::Child;
use std::time::Duration;

const STOP: Duration = Duration::from_secs(30);

#[test]
fn services_started_alone_in_any_order_find_each_other() {
    // GIVEN the fuser first, then the logger, then the reader (the reverse of `run`).
    let sb = Sandbox::new("anyorder");
    let fuser = sb.spawn(&["fuser"]);
    std::thread::sleep(Duration::from_millis(300));
    let logger = sb.spawn(&["logger", "--output", "s.mcap"]);
    std::thread::sleep(Duration::from_millis(300));
    // WHEN the reader waits for both subscribers and then runs 2 s at 200 Hz.
    let reader = sb.run(
        &[
            "imu-reader",
            "--rate",
            "200",
            "--duration",
            "2",
            "--wait-for-subscribers",
            "2",
        ],
        STOP,
    );
    assert_success(&reader);
    // THEN the logger has every sample and its attitude.
    stop_and_expect_everything(&sb, fuser, logger, 400);
}

/// Stops the fuser, then the logger, with SIGTERM (as `run` does, so nothing queued is lost)
/// and checks that `s.mcap` is complete with `samples` samples and as many attitudes.
fn stop_and_expect_everything(sb: &Sandbox, mut fuser: Child, mut logger: Child, samples: usize) {
    std::thread::sleep(Duration::from_millis(200));
    signal(&fuser, SIGTERM);
    assert!(wait_status(&mut fuser, STOP).success());
    signal(&logger, SIGTERM);
    assert!(wait_status(&mut logger, STOP).success());
    let rec = recording::reader::read_recording(&sb.path("s.mcap")).unwrap();
    assert!(rec.complete);
    assert_eq!(rec.samples.len(), samples);
    assert_eq!(rec.attitudes.len(), samples);
}

#[test]
fn a_late_logger_simply_starts_receiving() {
    // GIVEN a reader already publishing in real time, and a fuser.
    let sb = Sandbox::new("late");
    let mut fuser = sb.spawn(&["fuser"]);
    let mut reader = sb.spawn(&[
        "imu-reader",
        "--rate",
        "200",
        "--duration",
        "4",
        "--wait-for-subscribers",
        "1",
    ]);
    std::thread::sleep(Duration::from_millis(1500));
    // WHEN a logger joins mid-run.
    let mut logger = sb.spawn(&["logger", "--output", "late.mcap"]);
    assert!(wait_status(&mut reader, STOP).success());
    std::thread::sleep(Duration::from_millis(200));
    signal(&fuser, SIGTERM);
    assert!(wait_status(&mut fuser, STOP).success());
    signal(&logger, SIGTERM);
    assert!(wait_status(&mut logger, STOP).success());
    // THEN it recorded a contiguous tail of the stream that did not start at 0.
    let rec = recording::reader::read_recording(&sb.path("late.mcap")).unwrap();
    let first = rec.samples.first().expect("some samples").seq;
    assert!(first > 0, "the late logger saw the start");
    for (i, s) in rec.samples.iter().enumerate() {
        assert_eq!(s.seq, first + i as u64);
    }
    assert_eq!(rec.samples.last().unwrap().seq, 799);
    // AND its session metadata still names the source (history for late subscribers).
    assert_eq!(rec.metadata["imu-reader"]["source"], "synthetic");
}

#[test]
fn a_logger_killed_with_sigkill_leaves_every_complete_chunk_readable() {
    // GIVEN a logger recording a 1 kHz stream with 1 s chunks,
    let sb = Sandbox::new("sigkill");
    // WHEN it is killed without warning.
    record_then_sigkill_logger(&sb, "k.mcap", Duration::from_millis(3800));
    // THEN the file reads back up to its last complete chunk: about 2–3 s of contiguous samples.
    let rec = recording::reader::read_recording(&sb.path("k.mcap")).unwrap();
    assert!(!rec.complete);
    assert!(
        rec.samples.len() >= 1500,
        "only {} samples recovered",
        rec.samples.len()
    );
    for (i, s) in rec.samples.iter().enumerate() {
        assert_eq!(s.seq, i as u64);
    }
    assert!(rec.note.is_some());
}

#[test]
fn reader_and_fuser_run_with_real_time_scheduling_when_the_system_allows_it() {
    let sb = Sandbox::new("realtime");
    std::fs::write(
        sb.path("rt.toml"),
        "[reader.realtime]\ncpus = [0]\n[fuser.realtime]\npriority = 10\ncpus = [0]\n",
    )
    .unwrap();
    // Whether this machine lets a process use SCHED_FIFO (root, CAP_SYS_NICE or rtprio).
    let allowed = std::thread::spawn(|| shared::realtime::apply(Some(10), &[]).is_ok())
        .join()
        .unwrap();
    let out = sb.run(
        &[
            "run",
            "--config",
            "rt.toml",
            "--rate",
            "500",
            "--duration",
            "1",
            "-o",
            "rt.mcap",
        ],
        STOP,
    );
    if allowed {
        assert_success(&out);
        let rec = recording::reader::read_recording(&sb.path("rt.mcap")).unwrap();
        assert_eq!(rec.attitudes.len(), 500);
    } else {
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("CAP_SYS_NICE"), "{stderr}");
    }
    // A priority out of range is refused, naming the key.
    std::fs::write(sb.path("bad.toml"), "[fuser.realtime]\npriority = 95\n").unwrap();
    let out = sb.run(&["run", "--config", "bad.toml", "--duration", "0.2"], STOP);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("fuser.realtime") && stderr.contains("95"),
        "{stderr}"
    );
}

#[test]
fn a_service_that_cannot_join_its_pipeline_exits_with_code_3_and_says_why() {
    // GIVEN a reader publishing in the default (live) flow, its services made.
    let sb = Sandbox::new("exitipc");
    let mut reader = sb.spawn(&[
        "imu-reader",
        "--rate",
        "200",
        "--duration",
        "20",
        "--wait-for-subscribers",
        "1",
    ]);
    std::thread::sleep(Duration::from_millis(1000));
    // WHEN a logger of the same prefix comes with the other flow mode.
    let out = sb.run(
        &["logger", "--flow", "as-fast-as-possible", "-o", "x.mcap"],
        STOP,
    );
    signal(&reader, SIGTERM);
    let _ = wait_status(&mut reader, STOP);
    // THEN it exits with the IPC code, naming the flow mode as the thing to check.
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("flow"), "{err}");
}

/// Sends `sig` to `child`, then `then` after `gap` (e.g. SIGSTOP, then SIGCONT).
/// What `strace -p` or a debugger does to a process: attach (it stops, its blocking calls are
/// interrupted), wait a moment, detach (it continues).
fn ptrace_attach_detach(child: &std::process::Child, hold: Duration) {
    let pid = child.id() as libc::pid_t;
    // SAFETY: ptrace and waitpid on our own child; the status is a plain integer.
    unsafe {
        assert_eq!(
            libc::ptrace(libc::PTRACE_ATTACH, pid, 0, 0),
            0,
            "ptrace attach: {}",
            std::io::Error::last_os_error()
        );
        let mut status = 0;
        libc::waitpid(pid, &mut status, libc::__WALL);
        std::thread::sleep(hold);
        assert_eq!(libc::ptrace(libc::PTRACE_DETACH, pid, 0, 0), 0);
    }
}

fn signal_pair(child: &std::process::Child, sig: i32, then: i32, gap: Duration) {
    signal(child, sig);
    std::thread::sleep(gap);
    signal(child, then);
}

#[test]
fn harmless_signals_stop_no_service_and_lose_no_sample() {
    // GIVEN the three services alone (as systemd runs them), a 4 s stream at 200 Hz.
    let sb = Sandbox::new("harmless");
    let mut fuser = sb.spawn(&["fuser"]);
    let mut logger = sb.spawn(&["logger", "--output", "s.mcap"]);
    std::thread::sleep(Duration::from_millis(300));
    let mut reader = sb.spawn(&[
        "imu-reader",
        "--rate",
        "200",
        "--duration",
        "4",
        "--wait-for-subscribers",
        "2",
    ]);
    std::thread::sleep(Duration::from_millis(1000));
    // WHEN each gets a SIGCONT, a Ctrl-Z (SIGTSTP, then SIGCONT), a SIGSTOP/SIGCONT and a
    // ptrace attach/detach, as a shell's job control, strace, a debugger or an operator would.
    for child in [&fuser, &logger, &reader] {
        signal(child, libc::SIGCONT);
        std::thread::sleep(Duration::from_millis(50));
        signal_pair(
            child,
            libc::SIGTSTP,
            libc::SIGCONT,
            Duration::from_millis(100),
        );
        signal_pair(
            child,
            libc::SIGSTOP,
            libc::SIGCONT,
            Duration::from_millis(100),
        );
        ptrace_attach_detach(child, Duration::from_millis(100));
    }
    // THEN none of them has stopped,
    std::thread::sleep(Duration::from_millis(300));
    assert!(fuser.try_wait().unwrap().is_none(), "the fuser stopped");
    assert!(logger.try_wait().unwrap().is_none(), "the logger stopped");
    assert!(wait_status(&mut reader, STOP).success());
    // AND the recording has every sample and its attitude (a stop of 100 ms is 20 samples,
    // far inside the queues).
    stop_and_expect_everything(&sb, fuser, logger, 800);
}

#[test]
fn a_harmless_signal_to_run_does_not_stop_the_pipeline() {
    // GIVEN `attitude run` for 3 s at 1 kHz.
    let sb = Sandbox::new("harmlessrun");
    let mut args = synthetic_run("3");
    args.extend(["--output", "s.mcap"]);
    let run = sb.spawn(&args);
    // WHEN its parent process gets a SIGCONT and a Ctrl-Z/SIGCONT a second in,
    std::thread::sleep(Duration::from_millis(1000));
    signal(&run, libc::SIGCONT);
    signal_pair(
        &run,
        libc::SIGTSTP,
        libc::SIGCONT,
        Duration::from_millis(100),
    );
    // THEN the run goes to its end and records all of it.
    let out = wait_output(run, STOP);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rec = recording::reader::read_recording(&sb.path("s.mcap")).unwrap();
    assert_eq!(rec.samples.len(), 3000);
}

#[test]
fn a_bad_value_is_refused_with_exit_2_before_the_recording_is_touched() {
    // GIVEN a recording worth keeping.
    let sb = Sandbox::new("typo");
    std::fs::write(sb.path("keep.mcap"), b"precious").unwrap();
    // WHEN `run` is given an impossible value, of the reader, of the selected filter or of
    // another filter's section,
    for bad in [
        &["--rate", "0"][..],
        &["--duration", "nan"],
        &["-P", "keel.acc_noise_density=0"],
        &["--acc-noise-var", "0"],
        &["-P", "limits.max_gyro_radps=-1"],
    ] {
        let mut args = vec!["run", "--output", "keep.mcap"];
        args.extend_from_slice(bad);
        let out = sb.run(&args, STOP);
        // THEN it exits 2 (bad usage) naming the value, and the recording is as it was.
        assert_eq!(
            out.status.code(),
            Some(2),
            "{bad:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(
            std::fs::read(sb.path("keep.mcap")).unwrap(),
            b"precious",
            "{bad:?}"
        );
    }
}
