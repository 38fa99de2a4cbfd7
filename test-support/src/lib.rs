//! What the workspace's integration tests share, written once.
//!
//! - [`Sandbox`]: a test's own directory and iceoryx2 prefix;
//! - [`process`]: child processes under a watchdog (their output, exit, signals, stderr lines
//!   as they come), free loopback ports, JSON files they write;
//! - [`python`]: an independent peer in Python (a recording reader, pymavlink), set up in a
//!   virtual environment of its own under the target dir and skipped where it cannot be had,
//!   unless an `ATTITUDE_REQUIRE_…` variable makes that a failure.
//!
//! Each suite keeps beside it only what names its own binaries (`tests/util.rs`,
//! `bridge/tests/util.rs`): a library test has no `CARGO_BIN_EXE_…` of another crate.

pub mod process;
pub mod python;
mod sandbox;

pub use process::*;
pub use sandbox::Sandbox;
use std::io::Write as _;

/// Says that `test` is skipped and why, unless `require_var` is `1` (as `.ci/run` sets every
/// such variable): then the skip is a failure, since a test that cannot run there would pass
/// unseen.
pub fn skip(require_var: &str, test: &str, why: &str) {
    if std::env::var(require_var).as_deref() == Ok("1") {
        panic!("{require_var}=1 but {test} cannot run: {why}");
    }
    // Straight to stderr: the test harness captures `eprintln!` of passing tests.
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

#[cfg(test)]
mod tests {
    use super::skip;

    // Each test has a variable of its own: the environment is the process's, shared by the
    // tests that run beside it.
    #[test]
    fn a_skip_is_only_a_line_without_its_variable() {
        skip("TEST_SUPPORT_NEVER_SET", "this_test", "nothing to run on");
    }

    #[test]
    #[should_panic(expected = "TEST_SUPPORT_REQUIRED=1 but this_test cannot run: no root")]
    fn a_skip_is_a_failure_when_its_variable_is_1() {
        std::env::set_var("TEST_SUPPORT_REQUIRED", "1");
        skip("TEST_SUPPORT_REQUIRED", "this_test", "no root");
    }
}
