//! `attitude install-units`: systemd unit files for every service a configuration runs (the
//! three of every pipeline, the MAVLink output and the bridge when configured) and a target
//! that starts them together.
//!
//! systemd is then the supervisor (instead of `attitude launch`): each service is a unit with
//! `Restart=on-failure` (but not after exit 2, a bad configuration, which would fail again),
//! all under one user, with their iceoryx2 files in a private runtime directory of that user.
//! The units are ordered logger → bridge, mavlink → fuser → imu-reader, so that systemd starts
//! consumers first and stops in the order of the data (reader first), as `launch` does.
//!
//! Each unit is hardened to what its service needs, read from the configuration
//! ([`Needs::of`]): the file system read-only but for the state directory, the logger's output
//! directory and the runtime directory; no home, a private /tmp; no device but the serial port
//! its source or link names; no network but for the MAVLink output, the bridge and a reader
//! whose MAVLink source is on UDP or TCP (iceoryx2 itself needs only `AF_UNIX`); real-time
//! scheduling (`CAP_SYS_NICE`, `LimitRTPRIO`) for the reader and the fuser only; the system
//! calls of `@system-service` without `@privileged`. `systemd-analyze security` rates each
//! unit at most 2.0 (the test checks ≤ 3.0).

use anyhow::{bail, Context, Result};
use imu_reader::source::SourceKind;
use mavlink_wire::url::LinkUrl;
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
    /// What the configuration runs and needs.
    pub needs: Needs,
}

/// What a configuration's services need from their units.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Needs {
    /// The MAVLink output runs (`[mavlink] url`).
    pub mavlink: bool,
    /// The bridge runs (`[bridge]`).
    pub bridge: bool,
    /// Serial devices the reader opens (the MTi's port, a MAVLink serial link).
    pub reader_devices: Vec<PathBuf>,
    /// The reader's source is on the network (MAVLink over UDP or TCP).
    pub reader_network: bool,
    /// Serial devices the MAVLink output opens.
    pub mavlink_devices: Vec<PathBuf>,
    /// Directories the logger writes besides its state directory (an absolute output's).
    pub logger_writes: Vec<PathBuf>,
    /// A configured iceoryx2 root (every service writes there).
    pub iceoryx2_root: Option<PathBuf>,
}

/// Where a MAVLink link goes, for its unit: a serial device, or the network.
fn link_needs(url: &LinkUrl) -> (Option<PathBuf>, bool) {
    match url {
        LinkUrl::Serial { path, .. } => (Some(path.clone()), false),
        LinkUrl::UdpIn { .. } | LinkUrl::UdpOut { .. } | LinkUrl::TcpOut { .. } => (None, true),
    }
}

impl Needs {
    /// What `cfg` runs and needs (a relative logger output lands in the state directory).
    pub fn of(cfg: &crate::config::FileConfig) -> Self {
        let mut needs = Self {
            mavlink: cfg.mavlink.url.is_some(),
            bridge: cfg.bridge.is_some(),
            iceoryx2_root: cfg.pipeline.iceoryx2_root.clone(),
            ..Self::default()
        };
        match &cfg.reader.source {
            SourceKind::Mti => needs
                .reader_devices
                .push(PathBuf::from(&cfg.reader.mti.port)),
            SourceKind::Mavlink(url) => {
                if let Some(url) = url.as_ref().or(cfg.reader.mavlink.url.as_ref()) {
                    let (device, network) = link_needs(url);
                    needs.reader_devices.extend(device);
                    needs.reader_network = network;
                }
            }
            SourceKind::Synthetic | SourceKind::Replay(_) => {}
        }
        if let Some(url) = &cfg.mavlink.url {
            needs.mavlink_devices.extend(link_needs(url).0);
        }
        let output = &cfg.logger.output;
        if output.is_absolute() {
            if let Some(dir) = output.parent() {
                needs.logger_writes.push(dir.to_owned());
            }
        }
        needs
    }
}

/// One service unit.
struct ServiceUnit {
    name: &'static str,
    description: &'static str,
    after: Vec<String>,
    realtime: bool,
    /// Address families besides `AF_UNIX` (none: no network at all).
    families: &'static str,
    devices: Vec<PathBuf>,
    writes: Vec<PathBuf>,
}

/// The address families of a service on the network (netlink: the bridge lists interfaces).
const INET: &str = "AF_INET AF_INET6";
const INET_NETLINK: &str = "AF_INET AF_INET6 AF_NETLINK";

/// The services `needs` runs, in start order.
fn services(needs: &Needs) -> Vec<ServiceUnit> {
    let mut units = vec![ServiceUnit {
        name: "logger",
        description: "attitude logger: records every topic to MCAP",
        after: Vec::new(),
        realtime: false,
        families: "",
        devices: Vec::new(),
        writes: needs.logger_writes.clone(),
    }];
    let mut consumers = vec![unit_name("logger")];
    if needs.bridge {
        units.push(ServiceUnit {
            name: "bridge",
            description: "attitude bridge: the pipeline to Foxglove and Zenoh",
            after: vec![unit_name("logger")],
            realtime: false,
            families: INET_NETLINK,
            devices: Vec::new(),
            writes: Vec::new(),
        });
        consumers.push(unit_name("bridge"));
    }
    if needs.mavlink {
        units.push(ServiceUnit {
            name: "mavlink",
            description: "attitude mavlink: the attitude to a flight controller or ground station",
            after: vec![unit_name("logger")],
            realtime: false,
            families: if needs.mavlink_devices.is_empty() {
                INET
            } else {
                ""
            },
            devices: needs.mavlink_devices.clone(),
            writes: Vec::new(),
        });
        consumers.push(unit_name("mavlink"));
    }
    units.push(ServiceUnit {
        name: "fuser",
        description: "attitude fuser: a Kalman filter on every IMU sample",
        after: consumers,
        realtime: true,
        families: "",
        devices: Vec::new(),
        writes: Vec::new(),
    });
    units.push(ServiceUnit {
        name: "imu-reader",
        description: "attitude imu-reader: publishes the IMU's samples",
        after: vec![unit_name("fuser")],
        realtime: true,
        families: if needs.reader_network { INET } else { "" },
        devices: needs.reader_devices.clone(),
        writes: Vec::new(),
    });
    units
}

/// The name of the target that groups the services.
pub const TARGET: &str = "attitude.target";

fn unit_name(service: &str) -> String {
    format!("attitude-{service}.service")
}

/// A path as a unit file takes it: spaces and backslashes escaped (`systemd.syntax`).
fn unit_path(path: &Path) -> String {
    path.display()
        .to_string()
        .replace('\\', "\\\\")
        .replace(' ', "\\x20")
}

/// The sandbox of one unit: everything `systemd-analyze security` weighs that the service can
/// do without.
fn hardening(u: &mut String, s: &ServiceUnit, realtime: bool, needs: &Needs) {
    let mut line = |text: &str| {
        let _ = writeln!(u, "{text}");
    };
    line("NoNewPrivileges=yes");
    // Read-only everywhere but the state, runtime and (logger) output directories.
    line("ProtectSystem=strict");
    for dir in s.writes.iter().chain(&needs.iceoryx2_root) {
        line(&format!("ReadWritePaths={}", unit_path(dir)));
    }
    line("ProtectHome=yes");
    line("PrivateTmp=yes");
    if s.devices.is_empty() {
        // A private /dev with the pseudo devices and the host's /dev/shm (iceoryx2's memory).
        line("PrivateDevices=yes");
    } else {
        line("DevicePolicy=closed");
        for device in &s.devices {
            line(&format!("DeviceAllow={} rw", unit_path(device)));
        }
    }
    for key in [
        "ProtectKernelTunables",
        "ProtectKernelModules",
        "ProtectKernelLogs",
        "ProtectControlGroups",
        "ProtectClock",
        "ProtectHostname",
        "PrivateMounts",
        "RestrictNamespaces",
        "RestrictSUIDSGID",
        "LockPersonality",
        "MemoryDenyWriteExecute",
    ] {
        line(&format!("{key}=yes"));
    }
    line("ProtectProc=invisible");
    line("KeyringMode=private");
    if s.families.is_empty() {
        // iceoryx2's events are Unix datagram sockets: nothing else.
        line("RestrictAddressFamilies=AF_UNIX");
        line("IPAddressDeny=any");
    } else {
        line(&format!("RestrictAddressFamilies=AF_UNIX {}", s.families));
    }
    line("SystemCallArchitectures=native");
    line("SystemCallFilter=@system-service");
    if realtime {
        // sched_setscheduler and sched_setaffinity are in @resources.
        line("SystemCallFilter=~@privileged");
        line("CapabilityBoundingSet=CAP_SYS_NICE");
        line("AmbientCapabilities=CAP_SYS_NICE");
        line("LimitRTPRIO=90");
    } else {
        line("SystemCallFilter=~@privileged @resources");
        line("CapabilityBoundingSet=");
        line("RestrictRealtime=yes");
    }
    line("SystemCallErrorNumber=EPERM");
}

/// The unit files, as (file name, contents).
pub fn render(opts: &UnitOptions) -> Vec<(String, String)> {
    let units = services(&opts.needs);
    let mut files = Vec::new();
    let mut target = String::new();
    let _ = writeln!(target, "[Unit]");
    let names: Vec<&str> = units.iter().map(|s| s.name).collect();
    let _ = writeln!(
        target,
        "Description=attitude estimation pipeline ({})",
        names.join(", ")
    );
    let wants: Vec<String> = units.iter().map(|s| unit_name(s.name)).collect();
    let _ = writeln!(target, "Wants={}", wants.join(" "));
    let _ = writeln!(target, "\n[Install]\nWantedBy=multi-user.target");
    files.push((TARGET.to_owned(), target));

    for s in &units {
        let mut u = String::new();
        let _ = writeln!(u, "# Written by `attitude install-units`; see the README.");
        let _ = writeln!(u, "[Unit]");
        let _ = writeln!(u, "Description={}", s.description);
        let _ = writeln!(u, "PartOf={TARGET}");
        if !s.after.is_empty() {
            // Consumers start first; systemd stops in the reverse order: reader, fuser, logger.
            let _ = writeln!(u, "After={}", s.after.join(" "));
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
            unit_path(&opts.binary),
            s.name,
            unit_path(&opts.config)
        );
        let _ = writeln!(u, "Restart=on-failure");
        let _ = writeln!(u, "RestartSec=1");
        // Exit 2 is a bad configuration: restarting would fail the same way.
        let _ = writeln!(u, "RestartPreventExitStatus=2");
        // The services' shared-memory bookkeeping, private to the user (0700), and kept while
        // any of them runs.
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
        // A relative `logger.output` lands in /var/lib/NAME (made for the user), not in /; the
        // fuser's state file too (`[fuser] state_file`: systemd sets $STATE_DIRECTORY from this).
        let _ = writeln!(u, "StateDirectory={}", opts.runtime_directory);
        let _ = writeln!(u, "WorkingDirectory=/var/lib/{}", opts.runtime_directory);
        hardening(&mut u, s, opts.realtime && s.realtime, &opts.needs);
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
            needs: Needs::default(),
        }
    }

    fn unit<'a>(files: &'a [(String, String)], service: &str) -> &'a str {
        &files
            .iter()
            .find(|(n, _)| *n == unit_name(service))
            .unwrap_or_else(|| panic!("no unit for {service}"))
            .1
    }

    #[test]
    fn a_configuration_with_mavlink_and_a_bridge_gets_their_units_with_what_each_needs() {
        let cfg: crate::config::FileConfig = toml::from_str(
            "[reader]\nsource = \"mti\"\n[reader.mti]\nport = \"/dev/ttyUSB3\"\n\
             [logger]\noutput = \"/data/flights/f.mcap\"\n\
             [mavlink]\nurl = \"serial:/dev/ttyAMA0:921600\"\n[bridge]\n",
        )
        .unwrap();
        let opts = UnitOptions {
            needs: Needs::of(&cfg),
            ..opts()
        };
        let files = render(&opts);
        assert_eq!(files.len(), 6);
        assert!(files[0]
            .1
            .contains("attitude-mavlink.service attitude-fuser.service"));
        let reader = unit(&files, "imu-reader");
        assert!(reader.contains("DeviceAllow=/dev/ttyUSB3 rw"));
        assert!(reader.contains("RestrictAddressFamilies=AF_UNIX\nIPAddressDeny=any"));
        let mavlink = unit(&files, "mavlink");
        assert!(mavlink.contains("DeviceAllow=/dev/ttyAMA0 rw"));
        assert!(mavlink.contains("ExecStart=/usr/local/bin/attitude mavlink --config"));
        let bridge = unit(&files, "bridge");
        assert!(bridge.contains("RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6 AF_NETLINK"));
        assert!(unit(&files, "logger").contains("ReadWritePaths=/data/flights"));
        let fuser = unit(&files, "fuser");
        assert!(fuser.contains(
            "After=attitude-logger.service attitude-bridge.service attitude-mavlink.service"
        ));
        assert!(fuser.contains("AmbientCapabilities=CAP_SYS_NICE"));
        assert!(!fuser.contains("RestrictRealtime"));
        for name in ["logger", "bridge", "mavlink"] {
            assert!(
                unit(&files, name).contains("RestrictRealtime=yes"),
                "{name}"
            );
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
