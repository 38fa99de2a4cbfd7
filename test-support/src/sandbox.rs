//! A test's own directory and iceoryx2 prefix, so that tests in parallel never meet.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// The most of a test's name kept in its directory and prefix: enough to tell whose they are,
/// short enough that a prefix with a suffix of the test's own stays within the pipeline's 48.
const NAME_CHARS: usize = 16;

/// A test's own directory (removed when dropped) and iceoryx2 prefix.
pub struct Sandbox {
    pub dir: tempfile::TempDir,
    pub prefix: String,
}

impl Sandbox {
    /// A new sandbox for `test`: its directory and prefix name the test and this process, and
    /// a counter keeps two sandboxes of one test apart.
    pub fn new(test: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let short: String = test
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(NAME_CHARS)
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

    /// Writes `text` to the file `name` in the sandbox; gives its path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).expect("write file");
        p
    }

    /// `exe ARGS…` run in the sandbox directory, with no standard input.
    pub fn command_of(&self, exe: &Path, args: &[&str]) -> Command {
        let mut c = Command::new(exe);
        c.args(args)
            .current_dir(self.dir.path())
            .stdin(Stdio::null());
        c
    }
}
