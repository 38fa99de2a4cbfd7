//! The bridge to Foxglove and Zenoh lives in its own binary, `attitude-bridge` (crate
//! `bridge/`), so that this one builds without Zenoh, Foxglove and tokio. It must sit beside
//! this executable (`cargo build --release` builds both into `target/release/`). `attitude
//! bridge …`, `attitude logger --source zenoh …` and `attitude status --remote …` hand over to
//! it, and `run` starts it when the configuration has a `[bridge]` section.

use anyhow::{bail, Context, Result};
use std::ffi::{OsStr, OsString};
use std::path::PathBuf;

/// The bridge executable's file name.
pub const EXECUTABLE: &str = "attitude-bridge";

/// `attitude-bridge` beside this executable.
pub fn executable() -> Result<PathBuf> {
    let me = std::env::current_exe().context("cannot find this executable")?;
    let path = me.with_file_name(EXECUTABLE);
    if !path.is_file() {
        bail!(
            "{} is not there: the bridge is its own binary, built with `cargo build --release -p attitude-bridge` \
             (or `cargo build --release --workspace`) and installed beside {}",
            path.display(),
            me.display()
        );
    }
    Ok(path)
}

/// The arguments for `attitude-bridge` when this command line is the bridge's business:
/// `bridge …`, `logger --source zenoh …` (without `--source zenoh`), `status --remote …`.
/// Options given before the command go after it.
pub fn forwarded_args(args: &[OsString]) -> Option<Vec<OsString>> {
    let position = args
        .iter()
        .skip(1)
        .position(|a| matches!(a.to_str(), Some("bridge" | "logger" | "status")))?
        + 1;
    let command = args[position].to_str()?;
    let before = &args[1..position];
    let after = &args[position + 1..];
    let mut rest: Vec<OsString> = Vec::with_capacity(after.len());
    let mut zenoh_source = false;
    let mut i = 0;
    while i < after.len() {
        let a = &after[i];
        if a == OsStr::new("--source") && after.get(i + 1).is_some_and(|v| v == OsStr::new("zenoh"))
        {
            zenoh_source = true;
            i += 2;
            continue;
        }
        if a == OsStr::new("--source=zenoh") {
            zenoh_source = true;
            i += 1;
            continue;
        }
        rest.push(a.clone());
        i += 1;
    }
    let remote = after.iter().any(|a| {
        a == OsStr::new("--remote") || a.to_str().is_some_and(|s| s.starts_with("--remote="))
    });
    let ours = match command {
        "bridge" => true,
        "logger" => zenoh_source,
        "status" => remote,
        _ => false,
    };
    if !ours {
        return None;
    }
    let mut out = vec![OsString::from(command)];
    out.extend(before.iter().cloned());
    out.extend(rest);
    Some(out)
}

/// Replaces this process with `attitude-bridge ARGS` (so signals and the exit code are its).
pub fn exec(args: &[OsString]) -> anyhow::Error {
    use std::os::unix::process::CommandExt;
    match executable() {
        Ok(path) => {
            let err = std::process::Command::new(&path).args(args).exec();
            anyhow::Error::new(err).context(format!("cannot start {}", path.display()))
        }
        Err(e) => e,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<OsString> {
        s.split_whitespace().map(OsString::from).collect()
    }

    #[test]
    fn a_zenoh_logger_goes_to_the_bridge_without_its_source_option() {
        let out = forwarded_args(&args(
            "attitude -c f.toml logger --source zenoh --vehicle q -o g.mcap",
        ))
        .unwrap();
        assert_eq!(out, args("logger -c f.toml --vehicle q -o g.mcap"));
        let out = forwarded_args(&args("attitude logger --vehicle q --source=zenoh")).unwrap();
        assert_eq!(out, args("logger --vehicle q"));
    }

    #[test]
    fn the_local_logger_and_status_stay_here() {
        assert_eq!(forwarded_args(&args("attitude logger -o x.mcap")), None);
        assert_eq!(forwarded_args(&args("attitude status")), None);
        assert_eq!(forwarded_args(&args("attitude run --duration 2")), None);
    }

    #[test]
    fn remote_status_and_the_bridge_service_go_to_the_bridge() {
        assert_eq!(
            forwarded_args(&args("attitude status --remote tcp/h:7447")).unwrap(),
            args("status --remote tcp/h:7447")
        );
        assert_eq!(
            forwarded_args(&args("attitude --prefix q bridge --rate full")).unwrap(),
            args("bridge --prefix q --rate full")
        );
    }
}
