//! Helpers for tests that run the real binary: the workspace's test support (sandboxes,
//! processes under a watchdog, free ports) and `attitude` run in a sandbox.

use recording::Recording;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;
pub use test_support::*;

/// `attitude` in a test's sandbox, on the sandbox's own iceoryx2 prefix.
pub trait AttitudeSandbox {
    /// `attitude ARGS… --prefix PREFIX`, run in the sandbox directory.
    fn command(&self, args: &[&str]) -> Command;
    /// Runs to completion under a watchdog.
    fn run(&self, args: &[&str], watchdog: Duration) -> Output;
    /// Runs `attitude ARGS… -o OUTPUT` under a watchdog; it must succeed. Gives its output and
    /// the recording it wrote (OUTPUT is a name in the sandbox).
    fn run_recording(&self, args: &[&str], output: &str, watchdog: Duration)
        -> (Output, Recording);
    /// Reads back the recording `name` in the sandbox.
    fn read_recording(&self, name: &str) -> Recording;
    /// Starts `attitude ARGS…` with its stdout and stderr kept, for [`wait_output`].
    fn spawn_captured(&self, args: &[&str]) -> Child;
    /// Starts `attitude ARGS…` with its stderr kept and its stdout dropped.
    fn spawn(&self, args: &[&str]) -> Child;
}

impl AttitudeSandbox for Sandbox {
    fn command(&self, args: &[&str]) -> Command {
        let mut c = self.command_of(Path::new(env!("CARGO_BIN_EXE_attitude")), args);
        c.arg("--prefix").arg(&self.prefix).env("RUST_LOG", "warn");
        c
    }

    fn run(&self, args: &[&str], watchdog: Duration) -> Output {
        wait_output(self.spawn_captured(args), watchdog)
    }

    fn run_recording(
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

    fn read_recording(&self, name: &str) -> Recording {
        recording::read_recording(&self.path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    fn spawn_captured(&self, args: &[&str]) -> Child {
        self.command(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude")
    }

    fn spawn(&self, args: &[&str]) -> Child {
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
