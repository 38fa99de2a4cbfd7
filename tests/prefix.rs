//! A prefix is owned: a second pipeline or service on it is refused, naming the running one;
//! what killed processes leave behind is removed at the next start. iceoryx2's files belong
//! to the pipeline's user alone, and a damaged node counter does not break the prefix for
//! good.

use crate::status::{row, status_json, wait_for_status};
use crate::util::*;
use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::process::{Output, Stdio};
use std::time::Duration;

const STOP: Duration = Duration::from_secs(60);
/// Set to `1` (`.ci/run` does: CI runs as root) to fail, rather than skip, where a test needs
/// root.
const REQUIRE_ROOT_TESTS: &str = "ATTITUDE_REQUIRE_ROOT_TESTS";

/// A recording with every sample once, in order, and one attitude for each.
fn assert_clean(sb: &Sandbox, name: &str, samples: usize) {
    let rec = sb.read_recording(name);
    assert!(rec.complete, "{name} not finished");
    assert_eq!(rec.samples.len(), samples, "{name}");
    assert_eq!(rec.attitudes.len(), samples, "{name}");
    for (i, s) in rec.samples.iter().enumerate() {
        assert_eq!(s.seq, i as u64, "{name}: sample {i}");
    }
    for (i, a) in rec.attitudes.iter().enumerate() {
        assert_eq!(a.seq, i as u64, "{name}: attitude {i}");
    }
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn of_two_runs_started_at_once_on_one_prefix_one_is_refused_and_the_other_records_cleanly() {
    // GIVEN two `attitude run --prefix same` started at the same moment.
    let sb = Sandbox::new("tworuns");
    let spawn = |output: &str| {
        sb.command(&["run", "--rate", "500", "--duration", "3", "-o", output])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn run")
    };
    let (a, b) = (spawn("a.mcap"), spawn("b.mcap"));
    let (a, b) = (wait_output(a, STOP), wait_output(b, STOP));
    // THEN exactly one ran; the other exited with the IPC code, naming the running one's pid.
    let (won, lost, lost_file) = match (a.status.code(), b.status.code()) {
        (Some(0), Some(3)) => ("a.mcap", &b, "b.mcap"),
        (Some(3), Some(0)) => ("b.mcap", &a, "a.mcap"),
        other => panic!(
            "expected one success and one refusal, got {other:?}\nA:\n{}\nB:\n{}",
            stderr(&a),
            stderr(&b)
        ),
    };
    let message = stderr(lost);
    assert!(
        message.contains("is in use") && message.contains("(pid "),
        "{message}"
    );
    // AND the winner's recording has every sample once, none of the loser's.
    assert_clean(&sb, won, 1500);
    assert!(
        !sb.path(lost_file).exists(),
        "the refused run opened its output"
    );
}

#[test]
fn a_second_run_on_a_prefix_in_use_is_refused_and_the_first_records_cleanly() {
    let sb = Sandbox::new("secondrun");
    let first = sb
        .command(&[
            "run",
            "--rate",
            "500",
            "--duration",
            "10",
            "-o",
            "first.mcap",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn run");
    let first_pid = first.id();
    // WHEN a second starts once the first's reader is up, as in the report that found two
    // mixed recordings (the first lasts 10 s: on a loaded machine its reader can take
    // seconds to report, and a first run that ended before would leave nothing to refuse).
    wait_for_status(&sb, Duration::from_secs(20), |s| {
        row(s, "imu-reader")["state"] == "up"
    });
    let second = sb.run(
        &[
            "run",
            "--rate",
            "500",
            "--duration",
            "2",
            "-o",
            "second.mcap",
        ],
        STOP,
    );
    // THEN it is refused with exit 3, naming the first `run` and its pid.
    assert_eq!(second.status.code(), Some(3), "{}", stderr(&second));
    assert!(
        stderr(&second).contains(&format!("run (pid {first_pid})")),
        "{}",
        stderr(&second)
    );
    assert!(!sb.path("second.mcap").exists());
    // AND the first's recording is complete and clean.
    let first = wait_output(first, STOP);
    assert_success(&first);
    assert_clean(&sb, "first.mcap", 5000);
}

#[test]
fn a_second_fuser_on_a_prefix_is_refused_naming_the_first() {
    let sb = Sandbox::new("twofusers");
    let mut fuser = sb.spawn(&["fuser"]);
    wait_for_status(&sb, Duration::from_secs(20), |s| {
        row(s, "fuser")["state"] == "up"
    });
    let second = sb.run(&["fuser"], STOP);
    assert_eq!(second.status.code(), Some(3), "{}", stderr(&second));
    assert!(
        stderr(&second).contains(&format!("fuser (pid {})", fuser.id())),
        "{}",
        stderr(&second)
    );
    // A supervisor is refused by a lone service as well.
    let run = sb.run(&["run", "--duration", "1"], STOP);
    assert_eq!(run.status.code(), Some(3), "{}", stderr(&run));
    assert!(stderr(&run).contains("fuser (pid "), "{}", stderr(&run));
    signal(&fuser, SIGTERM);
    assert!(wait_status(&mut fuser, STOP).success());
}

#[test]
fn after_a_whole_pipeline_is_killed_a_new_run_on_its_prefix_works_and_records_cleanly() {
    // GIVEN a pipeline under `run`, every process of it killed with SIGKILL mid-run.
    let sb = Sandbox::new("killall");
    let mut run = sb.spawn(&[
        "run",
        "--rate",
        "500",
        "--duration",
        "30",
        "-o",
        "dead.mcap",
    ]);
    let status = wait_for_status(&sb, Duration::from_secs(20), |s| {
        ["imu-reader", "fuser", "logger"]
            .iter()
            .all(|n| row(s, n)["state"] == "up")
    });
    let pids: Vec<i32> = ["imu-reader", "fuser", "logger"]
        .iter()
        .map(|n| row(&status, n)["pid"].as_i64().unwrap() as i32)
        .collect();
    signal(&run, SIGKILL);
    for pid in &pids {
        // SAFETY: kill(2) on the pids status reported for this test's own pipeline.
        unsafe { libc::kill(*pid, SIGKILL) };
    }
    let _ = wait_status(&mut run, STOP);
    // Orphans are reaped by init; wait until each is gone.
    for pid in &pids {
        let proc = PathBuf::from(format!("/proc/{pid}"));
        let start = std::time::Instant::now();
        while proc.exists()
            && std::fs::read_to_string(proc.join("stat"))
                .map(|s| !s.contains(") Z "))
                .unwrap_or(false)
        {
            assert!(start.elapsed() < STOP, "{pid} still alive");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    // THEN status shows them down, their nodes left dead,
    let status = status_json(&sb, &["--interval", "0.1"]);
    for n in ["imu-reader", "fuser", "logger"] {
        assert_eq!(row(&status, n)["state"], "down", "{status:#}");
        assert_eq!(row(&status, n)["node"], "dead", "{status:#}");
    }
    // AND a new run on the prefix works and records cleanly,
    let (_, _rec) = sb.run_recording(
        &["run", "--rate", "500", "--duration", "2"],
        "new.mcap",
        STOP,
    );
    assert_clean(&sb, "new.mcap", 1000);
    // AND the dead nodes are gone (removed by iceoryx2's dead-node clean-up at the start).
    let status = status_json(&sb, &["--interval", "0.1"]);
    for n in ["imu-reader", "fuser", "logger"] {
        assert_eq!(row(&status, n)["node"], "none", "{status:#}");
    }
}

/// The node counter of `prefix` in /dev/shm.
fn counter_file(prefix: &str) -> PathBuf {
    shared::domain::counter_file(prefix).expect("the prefix's node counter exists")
}

fn mode(path: &std::path::Path) -> u32 {
    mode_if_there(path).unwrap_or_else(|| panic!("{} is gone", path.display()))
}

fn mode_if_there(path: &std::path::Path) -> Option<u32> {
    std::fs::symlink_metadata(path)
        .ok()
        .map(|m| m.permissions().mode() & 0o777)
}

#[test]
fn a_pipeline_s_iceoryx2_files_are_its_user_s_alone_with_a_private_root_from_the_environment() {
    // GIVEN iceoryx2's root in a directory that does not exist yet (as systemd's
    // RuntimeDirectory would make it), named by the environment.
    let sb = Sandbox::new("private");
    let root = sb.path("iox");
    let spawn = |args: &[&str]| {
        sb.command(args)
            .env(shared::domain::ROOT_ENV, &root)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    // (status finds the pipeline through the same environment; started first, it makes the
    // root as private as the services do),
    let status_cmd = || {
        let out = sb
            .command(&["status", "--json", "--interval", "0.5"])
            .env(shared::domain::ROOT_ENV, &root)
            .output()
            .unwrap();
        assert_success(&out);
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    assert_eq!(row(&status_cmd(), "fuser")["state"], "down");
    assert_eq!(mode(&root), 0o700);
    // WHEN the pipeline runs,
    let mut logger = spawn(&["logger", "--output", "p.mcap"]);
    let mut fuser = spawn(&["fuser", "--wait-for-subscribers", "1"]);
    let mut reader = spawn(&[
        "imu-reader",
        "--rate",
        "200",
        "--duration",
        "30",
        "--wait-for-subscribers",
        "2",
    ]);
    let start = std::time::Instant::now();
    while row(&status_cmd(), "fuser")["state"] != "up" {
        if start.elapsed() > STOP {
            let mut why = String::new();
            for child in [reader, fuser, logger] {
                signal(&child, SIGKILL);
                let out = child.wait_with_output().unwrap();
                why.push_str(&format!("{:?}: {}\n", out.status, stderr(&out)));
            }
            panic!("the pipeline did not come up:\n{why}");
        }
    }
    // THEN the root is 0700, nothing under it is open to others,
    assert_eq!(mode(&root), 0o700);
    for entry in walk(&root) {
        // iceoryx2 makes and removes files as it goes: one may be gone already.
        let Some(m) = mode_if_there(&entry) else {
            continue;
        };
        assert_eq!(m & 0o007, 0, "{} is {m:04o}", entry.display());
        assert_eq!(m & 0o022, 0, "{} is {m:04o}", entry.display());
    }
    // AND none of its shared memory either (iceoryx2 makes its node counter 0666).
    let shm: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("iox2_{}_", sb.prefix))
        })
        .collect();
    assert!(shm.len() > 3, "{shm:?}");
    for p in &shm {
        if let Some(m) = mode_if_there(p) {
            assert_eq!(m & 0o077, 0, "{} is {m:04o}", p.display());
        }
    }
    // AND a pipeline without that root does not see this one.
    assert_eq!(
        row(&status_json(&sb, &["--interval", "0.3"]), "fuser")["state"],
        "down"
    );
    for child in [&mut reader, &mut fuser, &mut logger] {
        signal(child, SIGTERM);
        assert!(wait_status(child, STOP).success());
    }
}

fn walk(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out; // removed meanwhile
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            out.extend(walk(&path));
        }
        out.push(path);
    }
    out
}

#[test]
fn a_root_directory_others_can_enter_is_refused_naming_it() {
    let sb = Sandbox::new("openroot");
    let root = sb.path("shared-iox");
    std::fs::create_dir(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::write(
        sb.path("c.toml"),
        format!(
            "[pipeline]\niceoryx2_root = {:?}\n",
            root.display().to_string()
        ),
    )
    .unwrap();
    let out = sb.run(&["run", "--config", "c.toml", "--duration", "0.5"], STOP);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&root.display().to_string()) && stderr(&out).contains("0755"),
        "{}",
        stderr(&out)
    );
    // A relative root is a bad configuration value.
    std::fs::write(sb.path("r.toml"), "[pipeline]\niceoryx2_root = \"iox\"\n").unwrap();
    let out = sb.run(&["run", "--config", "r.toml", "--duration", "0.5"], STOP);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("pipeline.iceoryx2_root"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_node_counter_filled_with_ff_is_replaced_at_the_next_start_when_no_one_uses_the_prefix() {
    // GIVEN a prefix used once (by a service alone: a `run` that stops cleanly removes the
    // counter), whose node counter is then overwritten with 0xFF.
    let sb = Sandbox::new("ffcounter");
    let first = sb.run(&["imu-reader", "--rate", "100", "--duration", "0.3"], STOP);
    assert_success(&first);
    let file = counter_file(&sb.prefix);
    let len = std::fs::metadata(&file).unwrap().len() as usize;
    std::fs::write(&file, vec![0xFFu8; len]).unwrap();
    // WHEN a pipeline starts on it again,
    let (out, rec) = sb.run_recording(
        &["run", "--rate", "500", "--duration", "1"],
        "two.mcap",
        STOP,
    );
    // THEN it runs, and says which file it replaced.
    assert!(
        stderr(&out).contains(&file.display().to_string()),
        "{}",
        stderr(&out)
    );
    assert_eq!(rec.samples.len(), 500);
    // The new counter was private, and the run, stopping cleanly, removed it.
    assert_eq!(mode_if_there(&file), None);
}

#[test]
fn a_node_counter_filled_with_ff_while_the_prefix_is_in_use_gives_an_error_naming_the_file() {
    let sb = Sandbox::new("ffinuse");
    let mut fuser = sb.spawn(&["fuser"]);
    wait_for_status(&sb, Duration::from_secs(20), |s| {
        row(s, "fuser")["state"] == "up"
    });
    let file = counter_file(&sb.prefix);
    let len = std::fs::metadata(&file).unwrap().len() as usize;
    std::fs::write(&file, vec![0xFFu8; len]).unwrap();
    let out = sb.run(&["logger", "-o", "l.mcap"], STOP);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let message = stderr(&out);
    assert!(
        message.contains(&file.display().to_string())
            && message.contains(&format!("fuser (pid {})", fuser.id())),
        "{message}"
    );
    assert!(!sb.path("l.mcap").exists());
    // Once the prefix is free, the next start recovers.
    signal(&fuser, SIGTERM);
    assert!(wait_status(&mut fuser, STOP).success());
    let (_, rec) = sb.run_recording(
        &["run", "--rate", "500", "--duration", "0.5"],
        "ok.mcap",
        STOP,
    );
    assert_eq!(rec.samples.len(), 250);
}

#[test]
fn a_node_counter_that_another_user_owns_is_refused_naming_the_file_and_the_owner() {
    // SAFETY: geteuid(2) cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        skip(
            REQUIRE_ROOT_TESTS,
            "a_node_counter_that_another_user_owns_is_refused",
            "only root can give a file to another user",
        );
        return;
    }
    let sb = Sandbox::new("foreign");
    // A service alone leaves its counter (a `run` that stops cleanly removes it).
    assert_success(&sb.run(&["imu-reader", "--rate", "100", "--duration", "0.3"], STOP));
    let file = counter_file(&sb.prefix);
    std::os::unix::fs::chown(&file, Some(65534), Some(65534)).unwrap();
    let out = sb.run(&["run", "--duration", "0.3", "-o", "two.mcap"], STOP);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&file.display().to_string()) && stderr(&out).contains("uid 65534"),
        "{}",
        stderr(&out)
    );
    std::fs::remove_file(&file).unwrap();
}
