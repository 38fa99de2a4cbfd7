//! Helpers for tests that run the real binary.

use recording::Recording;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A test's own directory and iceoryx2 prefix.
pub struct Sandbox {
    pub dir: tempfile::TempDir,
    pub prefix: String,
}

impl Sandbox {
    pub fn new(test: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let short: String = test
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(16)
            .collect();
        Self {
            dir: tempfile::Builder::new()
                .prefix(&format!("attitude-{short}-"))
                .tempdir()
                .expect("temp dir"),
            prefix: format!("t{}-{n}-{short}", std::process::id()),
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// `attitude ARGS… --prefix PREFIX`, run in the sandbox directory.
    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_attitude"));
        c.args(args)
            .arg("--prefix")
            .arg(&self.prefix)
            .current_dir(self.dir.path())
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null());
        c
    }

    /// Runs to completion under a watchdog.
    pub fn run(&self, args: &[&str], watchdog: Duration) -> Output {
        let child = self
            .command(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude");
        wait_output(child, watchdog)
    }

    /// Runs `attitude ARGS… -o OUTPUT` under a watchdog; it must succeed. Gives its output
    /// and the recording it wrote (OUTPUT is a name in the sandbox).
    pub fn run_recording(
        &self,
        args: &[&str],
        output: &str,
        watchdog: Duration,
    ) -> (Output, Recording) {
        let mut args = args.to_vec();
        args.extend(["-o", output]);
        let out = self.run(&args, watchdog);
        assert_success(&out);
        (out, self.read_recording(output))
    }

    /// Reads back the recording `name` in the sandbox.
    pub fn read_recording(&self, name: &str) -> Recording {
        recording::read_recording(&self.path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    /// Starts `attitude ARGS…` with its stdout and stderr kept, for [`wait_output`].
    pub fn spawn_captured(&self, args: &[&str]) -> Child {
        self.command(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude")
    }

    pub fn spawn(&self, args: &[&str]) -> Child {
        self.command(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude")
    }
}

/// `attitude run` on the synthetic IMU at 1 kHz for `duration` s, in real time. Further
/// options go after it.
pub fn synthetic_run(duration: &str) -> Vec<&str> {
    vec!["run", "--rate", "1000", "--duration", duration]
}

/// [`synthetic_run`] unpaced and with back-pressure (`--flow as-fast-as-possible`: nothing
/// lost): the run most tests record their input with. keel at its default noise figures (on
/// the paper's profiles `run` would give it the profile's), so that what the tests fuse
/// offline from an export, a replay or a configuration file is the live filter.
pub fn unpaced_synthetic_run(duration: &str) -> Vec<&str> {
    let mut args = synthetic_run(duration);
    args.extend([
        "--flow",
        "as-fast-as-possible",
        "--as-fast-as-possible",
        "-P",
        "keel.acc_noise_density=0.002",
        "-P",
        "keel.gyro_noise_density=0.001",
    ]);
    args
}

/// Whether `recorded`, an attitude as a recording holds it, is the attitude `full` (recomputed,
/// or from another recording), host times aside: every field of the estimate, and where
/// `recorded` has its internal state (an `/attitude/detail`), that too.
pub fn same_attitude(recorded: &shared::Attitude, full: &shared::Attitude) -> bool {
    attitude_difference(recorded, full).is_none()
}

/// The first field in which `recorded` is not `full`, as [`same_attitude`] compares them.
pub fn attitude_difference(
    recorded: &shared::Attitude,
    full: &shared::Attitude,
) -> Option<fuser::compare::FieldDifference> {
    let recorded = if recording::estimate::has_detail(recorded) {
        *recorded
    } else {
        recording::estimate::with_detail_of(recorded, full)
    };
    fuser::compare::first_difference(&recorded, full)
}

/// Waits for `child`'s output; kills it and panics if the watchdog expires.
pub fn wait_output(mut child: Child, watchdog: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > watchdog {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "watchdog: process still running after {watchdog:?}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, sig) };
}

pub const SIGTERM: i32 = libc::SIGTERM;
pub const SIGKILL: i32 = libc::SIGKILL;

/// Waits for a child to exit under a watchdog.
pub fn wait_status(child: &mut Child, watchdog: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return s;
        }
        if start.elapsed() > watchdog {
            let _ = child.kill();
            panic!("watchdog: process still running after {watchdog:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("summary json");
    serde_json::from_str(&text).expect("valid json")
}

/// Records a 1 kHz stream through the three services started alone (logger to `output`), and
/// kills the logger with SIGKILL after `kill_after`, then stops the reader and the fuser: what a
/// crash leaves behind.
pub fn record_then_sigkill_logger(sb: &Sandbox, output: &str, kill_after: Duration) {
    const STOP: Duration = Duration::from_secs(30);
    let mut logger = sb.spawn(&["logger", "--output", output]);
    let mut fuser = sb.spawn(&["fuser", "--wait-for-subscribers", "1"]);
    let mut reader = sb.spawn(&[
        "imu-reader",
        "--rate",
        "1000",
        "--duration",
        "8",
        "--wait-for-subscribers",
        "2",
    ]);
    std::thread::sleep(kill_after);
    signal(&logger, SIGKILL);
    let _ = wait_status(&mut logger, STOP);
    for child in [&mut reader, &mut fuser] {
        signal(child, SIGTERM);
        let _ = wait_status(child, STOP);
    }
}
