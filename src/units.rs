//! `attitude install-units`: systemd unit files for the three services and a target that
//! starts them together.
//!
//! systemd is then the supervisor (instead of `attitude launch`): each service is a unit with
//! `Restart=on-failure` (but not after exit 2, a bad configuration, which would fail again),
//! all under one user, with their iceoryx2 files in a private runtime directory of that user.
//! The units are ordered logger → fuser → imu-reader, so that systemd starts consumers first
//! and stops in the order of the data (reader first), as `launch` does.

use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What the units are made for.
#[derive(Debug, Clone)]
pub struct UnitOptions {
    /// The `attitude` binary the units start.
    pub binary: PathBuf,
    /// The configuration file every service reads.
    pub config: PathBuf,
    /// The user every service runs as.
    pub user: String,
    /// The group (default: the user's own).
    pub group: Option<String>,
    /// Name of the runtime directory under /run (mode 0700, owned by the user).
    pub runtime_directory: String,
    /// Allow SCHED_FIFO (CAP_SYS_NICE and an rtprio limit) for the reader and the fuser.
    pub realtime: bool,
}

/// One service unit.
struct ServiceUnit {
    name: &'static str,
    description: &'static str,
    after: Option<&'static str>,
    realtime: bool,
}

const SERVICES: [ServiceUnit; 3] = [
    ServiceUnit {
        name: "logger",
        description: "attitude logger: records every topic to MCAP",
        after: None,
        realtime: false,
    },
    ServiceUnit {
        name: "fuser",
        description: "attitude fuser: a Kalman filter on every IMU sample",
        after: Some("logger"),
        realtime: true,
    },
    ServiceUnit {
        name: "imu-reader",
        description: "attitude imu-reader: publishes the IMU's samples",
        after: Some("fuser"),
        realtime: true,
    },
];

/// The name of the target that groups the services.
pub const TARGET: &str = "attitude.target";

fn unit_name(service: &str) -> String {
    format!("attitude-{service}.service")
}

/// The unit files, as (file name, contents).
pub fn render(opts: &UnitOptions) -> Vec<(String, String)> {
    let mut files = Vec::new();
    let mut target = String::new();
    let _ = writeln!(target, "[Unit]");
    let _ = writeln!(
        target,
        "Description=attitude estimation pipeline (imu-reader, fuser, logger)"
    );
    let wants: Vec<String> = SERVICES.iter().map(|s| unit_name(s.name)).collect();
    let _ = writeln!(target, "Wants={}", wants.join(" "));
    let _ = writeln!(target, "\n[Install]\nWantedBy=multi-user.target");
    files.push((TARGET.to_owned(), target));

    for s in &SERVICES {
        let mut u = String::new();
        let _ = writeln!(u, "# Written by `attitude install-units`; see the README.");
        let _ = writeln!(u, "[Unit]");
        let _ = writeln!(u, "Description={}", s.description);
        let _ = writeln!(u, "PartOf={TARGET}");
        if let Some(after) = s.after {
            // Consumers start first; systemd stops in the reverse order: reader, fuser, logger.
            let _ = writeln!(u, "After={}", unit_name(after));
        }
        let _ = writeln!(u, "\n[Service]");
        let _ = writeln!(u, "Type=simple");
        let _ = writeln!(u, "User={}", opts.user);
        let _ = writeln!(
            u,
            "Group={}",
            opts.group.as_deref().unwrap_or(opts.user.as_str())
        );
        let _ = writeln!(
            u,
            "ExecStart={} {} --config {}",
            opts.binary.display(),
            s.name,
            opts.config.display()
        );
        let _ = writeln!(u, "Restart=on-failure");
        let _ = writeln!(u, "RestartSec=1");
        // Exit 2 is a bad configuration: restarting would fail the same way.
        let _ = writeln!(u, "RestartPreventExitStatus=2");
        // The services' shared-memory bookkeeping, private to the user (0700), and kept while
        // any of the three runs.
        let _ = writeln!(u, "RuntimeDirectory={}", opts.runtime_directory);
        let _ = writeln!(u, "RuntimeDirectoryMode=0700");
        let _ = writeln!(u, "RuntimeDirectoryPreserve=yes");
        let _ = writeln!(u, "UMask=0077");
        let _ = writeln!(
            u,
            "Environment=ATTITUDE_IOX2_ROOT=/run/{}",
            opts.runtime_directory
        );
        let _ = writeln!(u, "KillSignal=SIGTERM");
        let _ = writeln!(u, "TimeoutStopSec=30");
        if opts.realtime && s.realtime {
            // Real time where allowed: the process may ask for SCHED_FIFO ([*.realtime]).
            let _ = writeln!(u, "AmbientCapabilities=CAP_SYS_NICE");
            let _ = writeln!(u, "LimitRTPRIO=90");
        }
        // A relative `logger.output` lands in /var/lib/NAME (made for the user), not in /.
        let _ = writeln!(u, "StateDirectory={}", opts.runtime_directory);
        let _ = writeln!(u, "WorkingDirectory=/var/lib/{}", opts.runtime_directory);
        let _ = writeln!(u, "NoNewPrivileges=yes");
        let _ = writeln!(u, "ProtectSystem=full");
        let _ = writeln!(u, "\n[Install]\nWantedBy={TARGET}");
        files.push((unit_name(s.name), u));
    }
    files
}

/// Writes the unit files into `dir`; refuses to replace files that differ unless `force`.
/// Returns the paths written.
pub fn install(dir: &Path, opts: &UnitOptions, force: bool) -> Result<Vec<PathBuf>> {
    if !opts.binary.is_absolute() || !opts.config.is_absolute() {
        bail!(
            "--binary and --config must be absolute paths (systemd starts the services from /): \
             got {} and {}",
            opts.binary.display(),
            opts.config.display()
        );
    }
    if opts.user.is_empty() || opts.user.contains(char::is_whitespace) {
        bail!("--user {:?} is not a user name", opts.user);
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let files = render(opts);
    for (name, text) in &files {
        let path = dir.join(name);
        if let Ok(old) = std::fs::read_to_string(&path) {
            if old != *text && !force {
                bail!(
                    "{} exists and differs: give --force to replace it",
                    path.display()
                );
            }
        }
    }
    let mut written = Vec::new();
    for (name, text) in files {
        let path = dir.join(&name);
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> UnitOptions {
        UnitOptions {
            binary: "/usr/local/bin/attitude".into(),
            config: "/etc/attitude/vehicle.toml".into(),
            user: "attitude".into(),
            group: None,
            runtime_directory: "attitude".into(),
            realtime: true,
        }
    }

    #[test]
    fn each_service_is_a_unit_restarted_on_failure_under_one_user_in_a_private_directory() {
        let files = render(&opts());
        assert_eq!(files.len(), 4);
        for (name, text) in &files[1..] {
            for line in [
                "Restart=on-failure",
                "User=attitude",
                "RuntimeDirectory=attitude",
                "RuntimeDirectoryMode=0700",
                "RestartPreventExitStatus=2",
            ] {
                assert!(text.lines().any(|l| l == line), "{name} lacks {line}");
            }
        }
        let reader = &files
            .iter()
            .find(|(n, _)| n.contains("imu-reader"))
            .unwrap()
            .1;
        assert!(reader.contains("After=attitude-fuser.service"));
        assert!(reader.contains(
            "ExecStart=/usr/local/bin/attitude imu-reader --config /etc/attitude/vehicle.toml"
        ));
        let logger = &files.iter().find(|(n, _)| n.contains("logger")).unwrap().1;
        assert!(
            !logger.contains("CAP_SYS_NICE"),
            "the logger needs no real time"
        );
    }
}
