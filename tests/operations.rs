//! What an operator and a machine see of a pipeline, on the real binary: `run` keeps its
//! iceoryx2 files in a root of its own and leaves nothing behind; logs written to a file or a
//! pipe carry no terminal escape codes; options of one filter are refused with another; a
//! replay at full speed records with the fast compression and says so.

use crate::util::*;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

const WATCHDOG: Duration = Duration::from_secs(90);

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every file and directory under `dir` (recursively) whose name carries `needle`.
fn entries_naming(dir: &Path, needle: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return found;
    };
    for e in entries.flatten() {
        let path = e.path();
        if e.file_name().to_string_lossy().contains(needle) {
            found.push(path.clone());
        }
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            found.extend(entries_naming(&path, needle));
        }
    }
    found
}

/// The root `run` keeps the iceoryx2 files of `prefix` in.
fn run_root(prefix: &str) -> PathBuf {
    shared::domain::run_root(prefix)
}

#[test]
fn run_keeps_its_iceoryx2_files_in_a_root_of_its_own_and_removes_it_after_a_clean_stop() {
    // GIVEN no root configured (neither the file nor the environment).
    let sb = Sandbox::new("ownroot");
    let mut cmd = sb.command(&["run", "--rate", "200", "--duration", "2", "-o", "r.mcap"]);
    cmd.env_remove(shared::domain::ROOT_ENV)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("spawn attitude");
    // WHEN it runs: its nodes and services are in its own root, none in iceoryx2's shared one.
    let start = Instant::now();
    let mut seen_in_own_root = false;
    while child.try_wait().expect("try_wait").is_none() && start.elapsed() < WATCHDOG {
        assert_eq!(
            entries_naming(Path::new("/tmp/iceoryx2"), &sb.prefix),
            Vec::<PathBuf>::new(),
            "run put files of its prefix in the shared /tmp/iceoryx2"
        );
        seen_in_own_root |= !entries_naming(&run_root(&sb.prefix), &sb.prefix).is_empty();
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = wait_output(child, WATCHDOG);
    assert_success(&out);
    assert!(
        seen_in_own_root,
        "nothing of the run was ever in {}",
        run_root(&sb.prefix).display()
    );
    assert_eq!(sb.read_recording("r.mcap").samples.len(), 400);
    // THEN after the clean stop nothing of it is left: not its root, not a lock file, not a
    // node counter, not a file in the shared root.
    assert!(
        !run_root(&sb.prefix).exists(),
        "{} left behind: {:?}",
        run_root(&sb.prefix).display(),
        entries_naming(&run_root(&sb.prefix), "")
    );
    assert_eq!(
        entries_naming(Path::new("/dev/shm"), &sb.prefix),
        Vec::<PathBuf>::new()
    );
    assert_eq!(
        entries_naming(Path::new("/tmp/iceoryx2"), &sb.prefix),
        Vec::<PathBuf>::new()
    );
}

#[test]
fn status_finds_a_running_run_in_its_own_root() {
    // GIVEN a run in progress on its own root.
    let sb = Sandbox::new("ownrootstatus");
    let mut cmd = sb.command(&["run", "--rate", "200", "--duration", "6", "-o", "r.mcap"]);
    cmd.env_remove(shared::domain::ROOT_ENV)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let child = cmd.spawn().expect("spawn attitude");
    // WHEN `status` looks at the prefix, with no root given either.
    let start = Instant::now();
    let mut up = false;
    while !up && start.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(500));
        let mut status = sb.command(&["status", "--json"]);
        status.env_remove(shared::domain::ROOT_ENV);
        let out = status.output().expect("status");
        let text = String::from_utf8_lossy(&out.stdout);
        up = text.contains("\"fuser\"") && text.contains("\"up\"");
    }
    // THEN it sees the services.
    assert!(up, "status never saw the run's services");
    // AND watching on until the run ends (a status may still have its node in the run's root
    // as the run stops), nothing of the root is left once the last one is done.
    let mut child = child;
    while child.try_wait().expect("try_wait").is_none() {
        let mut status = sb.command(&["status", "--json", "--interval", "0.2"]);
        status.env_remove(shared::domain::ROOT_ENV);
        let _ = status.output().expect("status");
    }
    assert_success(&wait_output(child, WATCHDOG));
    assert!(
        !run_root(&sb.prefix).exists(),
        "{} left behind: {:?}",
        run_root(&sb.prefix).display(),
        entries_naming(&run_root(&sb.prefix), "")
    );
}

#[test]
fn logs_to_a_file_carry_no_escape_codes_and_a_terminal_gets_colour_unless_no_color() {
    // GIVEN `launch` (and so every service) logging at info, its stderr a file.
    let sb = Sandbox::new("nocolour");
    let log = fs::File::create(sb.path("log")).unwrap();
    let mut cmd = sb.command(&["launch", "--rate", "200", "--duration", "1", "-o", "l.mcap"]);
    cmd.env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .stdout(Stdio::null())
        .stderr(log);
    let mut child = cmd.spawn().expect("spawn attitude");
    let status = wait_status(&mut child, WATCHDOG);
    assert!(status.success(), "launch ended with {status}");
    // THEN the log has lines of every service, and no escape sequence.
    let text = fs::read_to_string(sb.path("log")).unwrap();
    for line in ["pipeline started", "fuser running", "logger recording"] {
        assert!(text.contains(line), "no {line:?} in the log:\n{text}");
    }
    assert!(
        !text.contains('\x1b'),
        "escape codes in a log file:\n{text:?}"
    );

    // AND on a terminal there is colour, but not with NO_COLOR set.
    assert!(
        on_a_terminal(&sb, None).contains('\x1b'),
        "no colour on a terminal"
    );
    let plain = on_a_terminal(&sb, Some("1"));
    assert!(plain.contains("logger recording"), "{plain}");
    assert!(
        !plain.contains('\x1b'),
        "colour despite NO_COLOR: {plain:?}"
    );
}

/// What `run` writes to stderr when stderr is a terminal (a pseudo-terminal), with `NO_COLOR`
/// set to `no_color` (or unset).
fn on_a_terminal(sb: &Sandbox, no_color: Option<&str>) -> String {
    use std::io::Read;
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty(3) with out-parameters on the stack and no name, termios or size.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty");
    // SAFETY: both descriptors were just made by openpty and are owned here alone.
    let (mut master, slave) =
        unsafe { (fs::File::from_raw_fd(master), fs::File::from_raw_fd(slave)) };
    let mut cmd = sb.command(&["run", "--rate", "200", "--duration", "0.5", "-o", "t.mcap"]);
    cmd.env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .stdout(Stdio::null())
        .stderr(slave);
    if let Some(v) = no_color {
        cmd.env("NO_COLOR", v);
    }
    let mut child = cmd.spawn().expect("spawn attitude");
    drop(cmd); // the parent's copy of the slave: the master reads EOF (EIO) once the run ends
    let reader = std::thread::spawn(move || {
        let mut all = Vec::new();
        let mut buf = [0u8; 4096];
        // EIO once every writer has closed the terminal.
        while let Ok(n) = master.read(&mut buf) {
            if n == 0 {
                break;
            }
            all.extend_from_slice(&buf[..n]);
        }
        all
    });
    let status = wait_status(&mut child, WATCHDOG);
    assert!(status.success(), "run on a terminal ended with {status}");
    String::from_utf8_lossy(&reader.join().unwrap()).into_owned()
}

#[test]
fn an_option_of_the_paper_filter_is_refused_with_another_filter_naming_paper() {
    let sb = Sandbox::new("paperopts");
    // GIVEN a recording made with the default filter (keel).
    let (_, _) = sb.run_recording(
        &["run", "--rate", "200", "--duration", "0.5"],
        "k.mcap",
        WATCHDOG,
    );
    for option in ["--acc-noise-var", "--gyro-noise-var", "--bias-walk-var"] {
        for args in [
            vec!["run", option, "0.02", "--duration", "0.2"],
            vec!["fuser", option, "0.02"],
            vec!["verify", "k.mcap", option, "0.02"],
            vec![
                "run",
                "--filter",
                "mekf",
                option,
                "0.02",
                "--duration",
                "0.2",
            ],
        ] {
            // WHEN the option is given with a filter other than paper.
            let out = sb.run(&args, WATCHDOG);
            // THEN exit 2, naming the option and the filter it belongs to.
            let err = stderr_of(&out);
            assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
            assert!(
                err.contains(option) && err.contains("paper"),
                "{args:?}: {err}"
            );
        }
    }
    // AND a parameter of the filter that made the recording changes what `verify` finds, as
    // the README says (exit 1, the first mismatch).
    let out = sb.run(
        &["verify", "k.mcap", "-P", "keel.acc_noise_density=0.05"],
        WATCHDOG,
    );
    assert_eq!(out.status.code(), Some(1), "{}", stderr_of(&out));
    // AND with the paper filter they apply.
    let out = sb.run(
        &[
            "run",
            "--filter",
            "paper",
            "--acc-noise-var",
            "0.02",
            "--rate",
            "200",
            "--duration",
            "0.5",
            "-o",
            "p.mcap",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let rec = sb.read_recording("p.mcap");
    assert_eq!(rec.metadata["fuser"]["paper.acc_noise_var"], "0.02");
}

#[test]
fn a_replay_at_full_speed_records_with_the_fast_compression_and_reads_back_whole() {
    // GIVEN a recording made in real time (the logger's own level, 6).
    let sb = Sandbox::new("fastzstd");
    let (_, original) = sb.run_recording(
        &["run", "--rate", "1000", "--duration", "1"],
        "a.mcap",
        WATCHDOG,
    );
    assert_eq!(original.metadata["session"]["compression"], "zstd level 6");
    // WHEN it is replayed at full speed.
    let (_, again) = sb.run_recording(
        &["run", "--source", "replay:a.mcap", "--speed", "max"],
        "b.mcap",
        WATCHDOG,
    );
    // THEN the logger compressed with the level for unpaced runs, and the file holds every
    // sample, undamaged.
    assert_eq!(again.metadata["session"]["compression"], "zstd level 1");
    assert!(again.damage.is_empty(), "{:?}", again.damage);
    assert_eq!(again.samples.len(), original.samples.len());
    // AND a level given on the command line wins.
    let (_, chosen) = sb.run_recording(
        &[
            "run",
            "--source",
            "replay:a.mcap",
            "--speed",
            "max",
            "--compression-level",
            "9",
        ],
        "c.mcap",
        WATCHDOG,
    );
    assert_eq!(chosen.metadata["session"]["compression"], "zstd level 9");
}
