//! Independent peers in Python: each in a virtual environment of its own under the target dir,
//! with the versions its requirements file pins (never the system Python), set up on first
//! use. Where that cannot be done (no network, no `venv` module) a test prints one line saying
//! it was skipped and passes, unless its `ATTITUDE_REQUIRE_…` variable is `1` (`.ci/run` sets
//! them), which makes that a failure.
//!
//! ```no_run
//! use test_support::python::Venv;
//! static READER: Venv = Venv {
//!     name: "python-reader",
//!     requirements: concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/requirements.txt"),
//!     import_check: "import mcap.reader",
//!     target_tmp_dir: "target/tmp", // env!("CARGO_TARGET_TMPDIR") in an integration test
//!     require_var: "ATTITUDE_REQUIRE_PYTHON_READER",
//!     what: "the independent Python reader",
//!     ready: std::sync::OnceLock::new(),
//! };
//! let Some(python) = READER.interpreter_or_skip("my_test") else { return };
//! ```

use serde_json::Value;
use std::fs::{self, File};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

/// A Python environment a suite's tests run their peer in. Declared as a `static`, so that it
/// is set up once per test binary; a file lock keeps test binaries in parallel from building it
/// twice.
pub struct Venv {
    /// The environment's folder under `target_tmp_dir`, before a hash of the pinned versions.
    pub name: &'static str,
    /// The requirements file that pins the versions.
    pub requirements: &'static str,
    /// Python that must run in the new environment for it to count as ready.
    pub import_check: &'static str,
    /// `env!("CARGO_TARGET_TMPDIR")` of the suite: `<target dir>/tmp`, wherever
    /// `CARGO_TARGET_DIR` puts the target dir.
    pub target_tmp_dir: &'static str,
    /// Set to `1` to fail, rather than skip, when the environment cannot be had.
    pub require_var: &'static str,
    /// The peer, as the skip line names it.
    pub what: &'static str,
    /// The interpreter, or why there is none, once set up: `OnceLock::new()`.
    pub ready: OnceLock<Result<PathBuf, String>>,
}

impl Venv {
    /// The environment's interpreter, or `None` after printing one line saying `test` is
    /// skipped (a panic instead when [`Venv::require_var`] is `1`).
    pub fn interpreter_or_skip(&'static self, test: &str) -> Option<&'static Path> {
        match self.ready.get_or_init(|| self.set_up()) {
            Ok(python) => Some(python),
            Err(why) => {
                let why = format!("{} is unavailable ({why})", self.what);
                crate::skip(self.require_var, test, &why);
                None
            }
        }
    }

    fn set_up(&self) -> Result<PathBuf, String> {
        let requirements = Path::new(self.requirements);
        let pinned =
            fs::read(requirements).map_err(|e| format!("{}: {e}", requirements.display()))?;
        let tmp = Path::new(self.target_tmp_dir);
        let venv = tmp.join(format!("{}-{:016x}", self.name, fnv1a(&pinned)));
        let python = venv.join("bin/python");
        let ready = venv.join("ready");
        fs::create_dir_all(tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
        let lock = File::create(venv.with_extension("lock")).map_err(|e| e.to_string())?;
        lock.lock()
            .map_err(|e| format!("cannot lock {}: {e}", venv.display()))?;
        if ready.exists() {
            return Ok(python);
        }
        // A half-made environment (an earlier run interrupted or offline) is started over.
        if venv.exists() {
            fs::remove_dir_all(&venv).map_err(|e| format!("{}: {e}", venv.display()))?;
        }
        run_step(
            "python3 -m venv",
            Command::new("python3").arg("-m").arg("venv").arg(&venv),
        )?;
        run_step(
            "pip install",
            Command::new(&python)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                ])
                .args(["--no-input", "--retries", "1", "--timeout", "20", "-r"])
                .arg(requirements),
        )?;
        run_step(
            &format!("{} in the new environment", self.import_check),
            Command::new(&python).args(["-c", self.import_check]),
        )?;
        fs::write(&ready, &pinned).map_err(|e| format!("{}: {e}", ready.display()))?;
        Ok(python)
    }
}

/// FNV-1a: a name for the environment that changes when the pinned versions do (stable across
/// Rust versions, unlike `DefaultHasher`).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Runs one set-up step; on failure, says which and the last line it printed.
fn run_step(what: &str, command: &mut Command) -> Result<(), String> {
    let out = command.output().map_err(|e| format!("{what}: {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    Err(format!("{what} failed ({}): {}", out.status, last.trim()))
}

/// Starts the peer `script` with `args` under `python`: stdout piped for its first line
/// ([`wait_ready`], [`wait_port`]), stderr kept for [`finished`].
pub fn start_script(python: &Path, script: &Path, args: &[String]) -> Child {
    Command::new(python)
        .arg(script)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("start {}: {e}", script.display()))
}

/// The peer's first line on stdout.
fn first_line(child: &mut Child) -> String {
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("the peer's stdout"))
        .read_line(&mut line)
        .expect("the peer's first line");
    line
}

/// Waits for a peer's `READY` line: it is bound (and, speaking first, has spoken).
pub fn wait_ready(child: &mut Child) {
    let line = first_line(child);
    assert_eq!(line.trim(), "READY", "the peer said {line:?}");
}

/// Waits for a listening peer's `PORT n` line; gives its port.
pub fn wait_port(child: &mut Child) -> u16 {
    let line = first_line(child);
    line.trim()
        .strip_prefix("PORT ")
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("the peer said {line:?}"))
}

/// Waits for a peer to finish successfully; gives the JSON it wrote to `out`.
pub fn finished(child: Child, out: &Path, watchdog: Duration) -> Value {
    let output = crate::wait_output(child, watchdog);
    assert!(
        output.status.success(),
        "{}: {}",
        out.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    crate::read_json(out)
}
