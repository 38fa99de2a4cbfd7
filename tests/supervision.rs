//! Faults under supervision (`attitude run`, `attitude launch`): a service killed mid-run is
//! restarted and the others go on; a restarted reader is a new session the fuser starts again
//! from; a killed supervisor takes its children with it; SIGTERM stops in order, losing nothing.

use crate::util::*;
use shared::AttitudeStatus;
use std::process::Child;
use std::time::{Duration, Instant};

const STOP: Duration = Duration::from_secs(60);

/// The children of `parent` that run service `name` (`attitude NAME …`).
fn service_pids(parent: u32, name: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // After the command name in parentheses: state, then the parent's pid.
        let Some(after) = stat.rsplit_once(')').map(|(_, a)| a) else {
            continue;
        };
        let ppid: Option<u32> = after.split_whitespace().nth(1).and_then(|p| p.parse().ok());
        if ppid != Some(parent) {
            continue;
        }
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let arg1 = cmdline.split(|b| *b == 0).nth(1).unwrap_or_default();
        if arg1 == name.as_bytes() {
            pids.push(pid);
        }
    }
    pids
}

/// Waits until `parent` has exactly one child running `name`, and gives its pid.
fn wait_for_service(parent: u32, name: &str) -> u32 {
    let start = Instant::now();
    loop {
        if let [pid] = service_pids(parent, name)[..] {
            return pid;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no {name} process under {parent}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid this test found as a child of its own child.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

fn alive(pid: u32) -> bool {
    // Zombies count as gone: they have stopped running.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .and_then(|(_, a)| a.split_whitespace().next().map(|st| st != "Z"))
        })
        .unwrap_or(false)
}

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn launch(sb: &Sandbox, extra: &[&str]) -> Child {
    let mut args = vec!["launch", "--rate", "1000", "--output", "s.mcap"];
    args.extend_from_slice(extra);
    sb.spawn(&args)
}

#[test]
fn a_fuser_killed_mid_run_is_restarted_and_the_run_goes_to_its_end() {
    // GIVEN a 6 s run at 1 kHz.
    let sb = Sandbox::new("killfuser");
    let mut args = synthetic_run("6");
    args.extend(["--output", "s.mcap"]);
    let run = sb.spawn_captured(&args);
    let started = Instant::now();
    // WHEN its fuser is killed with SIGKILL 2 s in,
    let fuser = wait_for_service(run.id(), "fuser");
    std::thread::sleep(Duration::from_secs(2));
    kill(fuser, libc::SIGKILL);
    let out = wait_output(run, STOP);
    // THEN the run still goes to its end and succeeds, naming the restart,
    assert!(out.status.success(), "{}", stderr_of(&out));
    assert!(started.elapsed() >= Duration::from_secs(6));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("fuser restarted 1 time") && stdout.contains("SIGKILL"),
        "{stdout}"
    );
    // AND the reader and logger noticed nothing: every sample is recorded,
    let rec = sb.read_recording("s.mcap");
    assert!(rec.complete);
    assert_eq!(rec.samples.len(), 6000);
    assert!(rec
        .samples
        .iter()
        .enumerate()
        .all(|(i, s)| s.seq == i as u64));
    // AND the attitudes resume after a short, counted gap (the restarted filter starts from the
    // sample it first sees).
    let seqs: Vec<u64> = rec.attitudes.iter().map(|a| a.seq).collect();
    let gaps: Vec<(u64, u64)> = seqs
        .windows(2)
        .filter(|w| w[1] != w[0] + 1)
        .map(|w| (w[0], w[1]))
        .collect();
    assert_eq!(gaps.len(), 1, "one gap in the attitudes: {gaps:?}");
    let (before, after) = gaps[0];
    eprintln!(
        "fault-matrix: fuser SIGKILL | attitudes lost {} (of 6000, counted as one gap) | samples lost 0",
        after - before - 1
    );
    assert!(
        (1500..2800).contains(&before),
        "killed about 2 s in: {before}"
    );
    assert!(after - before < 2000, "back within 2 s: {before} → {after}");
    assert_eq!(*seqs.last().unwrap(), 5999, "fused to the end");
    let first_after = rec.attitudes.iter().find(|a| a.seq == after).unwrap();
    assert!(first_after.status.contains(AttitudeStatus::INITIALISED));
}

#[test]
fn a_logger_killed_mid_run_continues_the_session_in_a_new_file() {
    // GIVEN a 5 s run at 1 kHz.
    let sb = Sandbox::new("killlogger");
    let mut args = synthetic_run("5");
    args.extend(["--output", "s.mcap"]);
    let run = sb.spawn_captured(&args);
    // WHEN its logger is killed with SIGKILL 2 s in,
    let logger = wait_for_service(run.id(), "logger");
    std::thread::sleep(Duration::from_secs(2));
    kill(logger, libc::SIGKILL);
    let out = wait_output(run, STOP);
    // THEN the run succeeds, and the fuser never stopped: every attitude was published,
    assert!(out.status.success(), "{}", stderr_of(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("logger restarted 1 time"), "{stdout}");
    assert!(stdout.contains("s.restart1.mcap"), "{stdout}");
    // AND the first file keeps what the killed logger had closed, the new file the rest,
    let first = sb.read_recording("s.mcap");
    let second = sb.read_recording("s.restart1.mcap");
    assert!(!first.complete && second.complete);
    assert!(!first.samples.is_empty() && !second.samples.is_empty());
    // AND what fell between them is one span of seq, counted: nothing else is missing.
    let last_first = first.samples.last().unwrap().seq;
    let first_second = second.samples.first().unwrap().seq;
    assert!(first_second > last_first);
    let lost = first_second - last_first - 1;
    eprintln!("fault-matrix: logger SIGKILL | samples not recorded {lost} (one seq gap between the files) | attitudes published 5000 of 5000");
    assert!(
        lost < 2500,
        "lost {lost} samples, expected well under 2.5 s"
    );
    assert_eq!(
        first.samples.len() as u64 + lost + second.samples.len() as u64,
        5000
    );
    assert!(second.samples.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    assert_eq!(second.samples.last().unwrap().seq, 4999);
    // The fuser's own final report, in the second file, says it fused every sample.
    let fuser_final = second
        .health
        .iter()
        .rev()
        .find(|h| h.role == shared::ProcessRole::Fuser as u32 && h.final_report == 1)
        .expect("the fuser's final report");
    assert_eq!(fuser_final.samples_out, 5000);
}

#[test]
fn a_killed_reader_starts_a_new_session_that_the_fuser_starts_again_from() {
    // GIVEN a launched pipeline on a 1 kHz synthetic IMU in motion (paper-sim2).
    let sb = Sandbox::new("killreader");
    let mut launched = launch(&sb, &["--profile", "paper-sim2", "--duration", "60"]);
    // WHEN its reader is killed with SIGKILL 1.5 s in, is restarted, and the pipeline is
    // stopped 2 s later,
    let reader = wait_for_service(launched.id(), "imu-reader");
    std::thread::sleep(Duration::from_millis(1500));
    kill(reader, libc::SIGKILL);
    let restarted = {
        let start = Instant::now();
        loop {
            match service_pids(launched.id(), "imu-reader")[..] {
                [pid] if pid != reader => break pid,
                _ => {
                    assert!(start.elapsed() < Duration::from_secs(10), "no restart");
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        }
    };
    assert!(alive(restarted));
    std::thread::sleep(Duration::from_secs(2));
    signal(&launched, SIGTERM);
    let status = wait_status(&mut launched, STOP);
    assert!(status.success(), "launch ended with {status}");
    // THEN the recording holds two sessions, the second starting again at seq 0,
    let rec = sb.read_recording("s.mcap");
    assert!(rec.complete);
    let restart_at = rec
        .samples
        .windows(2)
        .position(|w| w[1].seq < w[0].seq)
        .expect("seq goes back once")
        + 1;
    let second: Vec<_> = rec.samples[restart_at..].to_vec();
    let outage_ms = (second[0].t_host_ns - rec.samples[restart_at - 1].t_host_ns) as f64 * 1e-6;
    eprintln!("fault-matrix: reader SIGKILL | no samples for {outage_ms:.0} ms until the restarted reader's first");
    assert_eq!(second[0].seq, 0);
    assert!(
        second.len() > 1000,
        "{} samples after the restart",
        second.len()
    );
    // AND the fuser started again from the new session's first sample,
    let boundary = rec
        .attitudes
        .iter()
        .position(|a| a.status.contains(AttitudeStatus::NEW_SESSION))
        .expect("an attitude marks the new session");
    let after = &rec.attitudes[boundary..];
    assert_eq!(after[0].seq, 0);
    assert!(after[0].status.contains(AttitudeStatus::INITIALISED));
    // with time advancing on every later sample (before, every one was TIME_NOT_ADVANCING),
    assert!(after[1..]
        .iter()
        .all(|a| !a.status.contains(AttitudeStatus::TIME_NOT_ADVANCING)));
    // AND its estimate stays as good as in the first session (roll and pitch against truth).
    let worst = |attitudes: &[shared::Attitude], samples: &[shared::ImuSample]| {
        let mut worst = 0.0f64;
        for (a, s) in attitudes.iter().zip(samples).skip(200) {
            assert_eq!(a.seq, s.seq);
            let truth = shared::frames::rpy_from_quat(s.reference_q);
            for (estimate, truth) in a.rpy_rad.iter().zip(truth).take(2) {
                worst = worst.max((estimate - truth).abs().to_degrees());
            }
        }
        worst
    };
    let second_attitudes = &after[..after.len().min(second.len())];
    let err = worst(second_attitudes, &second);
    assert!(
        err < 3.0,
        "worst roll/pitch error after the restart {err:.2}°"
    );
    // AND the fuser counted the new session in its health.
    let fuser_sessions = rec
        .health
        .iter()
        .filter(|h| h.role == shared::ProcessRole::Fuser as u32)
        .map(|h| h.reconnects)
        .max();
    assert_eq!(fuser_sessions, Some(1));
}

#[test]
fn a_killed_supervisor_takes_its_children_with_it_and_the_recording_is_closed() {
    // GIVEN a launched pipeline.
    let sb = Sandbox::new("killlaunch");
    let mut launched = launch(&sb, &["--duration", "60"]);
    let pids: Vec<u32> = ["logger", "fuser", "imu-reader"]
        .iter()
        .map(|name| wait_for_service(launched.id(), name))
        .collect();
    std::thread::sleep(Duration::from_millis(1500));
    // WHEN the supervisor is killed with SIGKILL,
    signal(&launched, SIGKILL);
    let _ = wait_status(&mut launched, STOP);
    // THEN every child stops within seconds, none lives on under init,
    let start = Instant::now();
    while pids.iter().any(|p| alive(*p)) {
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "children still running: {:?}",
            pids.iter().filter(|p| alive(**p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // AND the logger, stopped by SIGTERM, closed its file.
    let rec = sb.read_recording("s.mcap");
    assert!(rec.complete, "the recording was not closed");
    assert!(rec.samples.len() > 500);
}

#[test]
fn sigterm_stops_a_launched_pipeline_in_order_losing_no_sample() {
    // GIVEN a launched pipeline at 1 kHz.
    let sb = Sandbox::new("launchterm");
    let mut launched = launch(&sb, &["--duration", "60"]);
    wait_for_service(launched.id(), "imu-reader");
    std::thread::sleep(Duration::from_secs(2));
    // WHEN it gets SIGTERM (systemctl stop, Ctrl-C),
    signal(&launched, SIGTERM);
    let status = wait_status(&mut launched, STOP);
    // THEN it exits 0, and every sample the reader published has its attitude, recorded.
    assert!(status.success(), "{status}");
    let rec = sb.read_recording("s.mcap");
    assert!(rec.complete);
    assert!(rec.samples.len() > 1500);
    assert!(rec
        .samples
        .iter()
        .enumerate()
        .all(|(i, s)| s.seq == i as u64));
    assert_eq!(rec.attitudes.len(), rec.samples.len());
    let reader_final = rec
        .health
        .iter()
        .find(|h| h.role == shared::ProcessRole::ImuReader as u32 && h.final_report == 1)
        .expect("the reader's final report");
    assert_eq!(reader_final.samples_out, rec.samples.len() as u64);
}

#[test]
fn a_service_that_keeps_dying_is_given_up_and_the_run_says_so() {
    // GIVEN a run whose policy allows one restart,
    let sb = Sandbox::new("giveup");
    std::fs::write(
        sb.path("p.toml"),
        "[supervisor]\nmax_restarts = 1\nrestart_backoff_s = 0.05\n",
    )
    .unwrap();
    let mut args = synthetic_run("30");
    args.extend(["--output", "s.mcap", "--config", "p.toml"]);
    let run = sb.spawn_captured(&args);
    let started = Instant::now();
    // WHEN its fuser is killed, and killed again once restarted,
    let first = wait_for_service(run.id(), "fuser");
    std::thread::sleep(Duration::from_millis(500));
    kill(first, libc::SIGKILL);
    let second = loop {
        match service_pids(run.id(), "fuser")[..] {
            [pid] if pid != first => break pid,
            _ => std::thread::sleep(Duration::from_millis(10)),
        }
    };
    std::thread::sleep(Duration::from_millis(300));
    kill(second, libc::SIGKILL);
    // THEN the run ends early with a failure naming the service given up,
    let out = wait_output(run, STOP);
    assert_eq!(out.status.code(), Some(1), "{}", stderr_of(&out));
    assert!(started.elapsed() < Duration::from_secs(20));
    let err = stderr_of(&out);
    assert!(err.contains("fuser was given up after 1 restarts"), "{err}");
    // AND what was recorded is closed and kept.
    let rec = sb.read_recording("s.mcap");
    assert!(rec.complete && !rec.samples.is_empty());
}

#[test]
fn an_output_in_a_missing_directory_is_refused_before_anything_starts() {
    let sb = Sandbox::new("nodir");
    let out = sb.run(
        &[
            "run",
            "--rate",
            "200",
            "--duration",
            "30",
            "--output",
            "no/such/dir/s.mcap",
        ],
        STOP,
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr_of(&out));
    let err = stderr_of(&out);
    assert!(err.contains("no/such/dir"), "{err}");
}

#[test]
fn install_units_writes_units_systemd_accepts() {
    let sb = Sandbox::new("units");
    let dir = sb.path("units");
    let dir_arg = dir.to_string_lossy().into_owned();
    let config = sb.path("vehicle.toml");
    std::fs::write(&config, "").unwrap();
    let config_arg = config.to_string_lossy().into_owned();
    let out = sb.run(
        &[
            "install-units",
            "--dir",
            &dir_arg,
            "--unit-config",
            &config_arg,
            "--user",
            "root",
        ],
        STOP,
    );
    assert!(out.status.success(), "{}", stderr_of(&out));
    let names: Vec<String> = ["attitude.target", "attitude-logger.service"]
        .into_iter()
        .chain(["attitude-fuser.service", "attitude-imu-reader.service"])
        .map(String::from)
        .collect();
    for name in &names {
        assert!(dir.join(name).is_file(), "{name}");
    }
    // systemd's own check, where the machine has it.
    if let Ok(verify) = std::process::Command::new("systemd-analyze")
        .arg("verify")
        .args(names[1..].iter().map(|n| dir.join(n)))
        .output()
    {
        let text = String::from_utf8_lossy(&verify.stderr);
        let complaints: Vec<&str> = text
            .lines()
            .filter(|l| l.contains("attitude-") && !l.contains("attitude.target"))
            .collect();
        assert!(complaints.is_empty(), "{text}");
    }
    // A second install with other options does not silently replace the first.
    let out = sb.run(
        &[
            "install-units",
            "--dir",
            &dir_arg,
            "--unit-config",
            &config_arg,
            "--user",
            "nobody",
        ],
        STOP,
    );
    assert!(!out.status.success());
    assert!(stderr_of(&out).contains("--force"), "{}", stderr_of(&out));
    // The units follow a configuration: one that is not there is refused (exit 2).
    let out = sb.run(
        &[
            "install-units",
            "--dir",
            &dir_arg,
            "--unit-config",
            "/nonexistent/vehicle.toml",
        ],
        STOP,
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr_of(&out));
}

#[test]
fn a_stalled_logger_slows_nothing_and_counts_what_it_lost() {
    // GIVEN a 10 s run at 1 kHz (live flow: a slow consumer loses the oldest samples),
    let sb = Sandbox::new("slowlogger");
    let mut args = synthetic_run("10");
    args.extend(["--output", "s.mcap"]);
    let run = sb.spawn_captured(&args);
    // WHEN its logger is stopped (SIGSTOP) for 6 s, longer than its 4 s queues,
    let logger = wait_for_service(run.id(), "logger");
    std::thread::sleep(Duration::from_millis(1500));
    kill(logger, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(6));
    kill(logger, libc::SIGCONT);
    let out = wait_output(run, STOP);
    assert!(out.status.success(), "{}", stderr_of(&out));
    let rec = sb.read_recording("s.mcap");
    let of = |role: shared::ProcessRole| {
        rec.health
            .iter()
            .filter(move |h| h.role == role as u32)
            .copied()
    };
    // THEN the fuser fused every sample, never waiting for the logger: no report of it shows a
    // latency anywhere near the stall (a fuser blocked by the logger would show seconds),
    let fuser_final = of(shared::ProcessRole::Fuser)
        .find(|h| h.final_report == 1)
        .expect("the fuser's final report");
    assert_eq!(fuser_final.samples_out, 10_000);
    assert_eq!(fuser_final.gaps, 0);
    let p99s: Vec<u64> = of(shared::ProcessRole::Fuser)
        .map(|h| h.latency_p99_ns / 1000)
        .collect();
    eprintln!("fuser p99 per report, µs: {p99s:?}");
    let worst_p99 = of(shared::ProcessRole::Fuser)
        .map(|h| h.latency_p99_ns)
        .max()
        .unwrap();
    // (A bound far above scheduling noise on a loaded machine, far below the 6 s stall.)
    assert!(worst_p99 < 1_000_000_000, "fuser p99 {worst_p99} ns");
    // AND the logger counted the samples it lost while stalled, which the file lacks.
    let logger_final = of(shared::ProcessRole::Logger)
        .find(|h| h.final_report == 1)
        .expect("the logger's final report");
    let missing = 10_000 - rec.samples.len() as u64;
    eprintln!("fault-matrix: logger stalled 6 s | fuser worst p99 {:.0} µs | samples not recorded {missing} (counted by the logger)", worst_p99 as f64 / 1e3);
    assert!(missing > 1000, "only {missing} missing");
    assert_eq!(logger_final.lost_samples, missing);
    assert!(logger_final.gaps >= 1);
}

#[test]
fn a_second_reader_started_by_hand_is_a_new_session_not_a_corrupted_estimate() {
    // GIVEN the logger and the fuser running alone (as systemd runs them),
    let sb = Sandbox::new("byhand");
    let mut fuser = sb.spawn(&["fuser"]);
    let mut logger = sb.spawn(&["logger", "--output", "s.mcap"]);
    std::thread::sleep(Duration::from_millis(300));
    // WHEN one reader runs 2 s of paper-sim2 at 1 kHz, and then a second one does the same
    // (starting again at seq 0 and device time 0),
    for _ in 0..2 {
        let out = sb.run(
            &[
                "imu-reader",
                "--profile",
                "paper-sim2",
                "--rate",
                "1000",
                "--duration",
                "2",
                "--wait-for-subscribers",
                "2",
            ],
            STOP,
        );
        assert_success(&out);
    }
    std::thread::sleep(Duration::from_millis(300));
    signal(&fuser, SIGTERM);
    assert!(wait_status(&mut fuser, STOP).success());
    signal(&logger, SIGTERM);
    assert!(wait_status(&mut logger, STOP).success());
    // THEN both sessions are recorded whole, each with its attitudes,
    let rec = sb.read_recording("s.mcap");
    assert_eq!(rec.samples.len(), 4000);
    assert_eq!(rec.attitudes.len(), 4000);
    // AND the second starts a new session in the filter: no attitude is stuck on "time not
    // advancing" (before, every one after the restart was, and roll was 7° off),
    let second = &rec.attitudes[2000..];
    assert_eq!(second[0].seq, 0);
    assert!(second[0].status.contains(AttitudeStatus::NEW_SESSION));
    assert!(rec
        .attitudes
        .iter()
        .all(|a| !a.status.contains(AttitudeStatus::TIME_NOT_ADVANCING)));
    let mut worst = 0.0f64;
    for (a, s) in second.iter().zip(&rec.samples[2000..]).skip(200) {
        let truth = shared::frames::rpy_from_quat(s.reference_q);
        worst = worst.max((a.rpy_rad[0] - truth[0]).abs().to_degrees());
    }
    assert!(worst < 3.0, "roll error after the restart {worst:.2}°");
    // AND the offline tools take the two sessions apart: verify reproduces every attitude
    // (it restarts the filter where the live fuser did), export attaches each estimate to its
    // own sample, and the summary scores each against its own reference.
    let out = sb.run(&["verify", "s.mcap"], STOP);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        stderr_of(&out)
    );
    assert_success(&sb.run(&["export", "s.mcap", "-o", "e.csv"], STOP));
    let csv = std::fs::read_to_string(sb.path("e.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t_host, status) = (col("t_host_ns"), col("est_status"));
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 4000);
    for (row, s) in rows.iter().zip(&rec.samples) {
        assert_eq!(row[t_host], s.t_host_ns.to_string());
    }
    let new_session = AttitudeStatus::from_bits_retain(rows[2000][status].parse().unwrap());
    assert!(
        new_session.contains(AttitudeStatus::NEW_SESSION),
        "export row 2000"
    );
    // AND both readers' session records are kept (the boundary is in the file).
    let fuser_health = rec
        .health
        .iter()
        .filter(|h| h.role == shared::ProcessRole::Fuser as u32)
        .map(|h| h.reconnects)
        .max();
    assert_eq!(fuser_health, Some(1));
}

#[test]
fn run_hands_its_children_their_configuration_without_a_file() {
    // GIVEN a private temporary directory (where run once wrote a predictable
    // attitude-run-PREFIX-PID.toml that a planted symlink could redirect),
    let sb = Sandbox::new("noconfigfile");
    let tmp = sb.path("tmp");
    std::fs::create_dir(&tmp).unwrap();
    // WHEN a run with a configuration file goes to its end,
    std::fs::write(sb.path("c.toml"), "[fuser]\nfilter = \"mekf\"\n").unwrap();
    let mut args = synthetic_run("1");
    args.extend(["--config", "c.toml", "--output", "s.mcap"]);
    let out = sb
        .command(&args)
        .env("TMPDIR", &tmp)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_output(out, STOP);
    assert!(out.status.success(), "{}", stderr_of(&out));
    // THEN nothing was written to the temporary directory,
    let left: Vec<_> = std::fs::read_dir(&tmp).unwrap().flatten().collect();
    assert!(left.is_empty(), "{left:?}");
    // AND the children still got the configuration (the fuser ran the filter it names).
    let rec = sb.read_recording("s.mcap");
    assert_eq!(rec.metadata["fuser"]["filter"], "mekf");
}
