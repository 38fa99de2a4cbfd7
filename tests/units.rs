//! `install-units` against systemd's own tools: every service a configuration runs gets a unit
//! (`mavlink` and `bridge` too), `systemd-analyze verify` accepts them, and `systemd-analyze
//! security --offline=true` rates each at most 3.0 while it keeps what its service needs.
//!
//! Where `systemd-analyze` is missing the test prints one line saying it was skipped and
//! passes, unless `ATTITUDE_REQUIRE_SYSTEMD_ANALYZE=1` (set by `.ci/run`, which installs
//! systemd when missing) makes that a failure.

use crate::util::*;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const REQUIRE: &str = "ATTITUDE_REQUIRE_SYSTEMD_ANALYZE";
const STOP: Duration = Duration::from_secs(60);

/// Whether `systemd-analyze` runs here; panics when it does not but CI requires it.
fn systemd_analyze_or_skip(test: &str) -> bool {
    match Command::new("systemd-analyze").arg("--version").output() {
        Ok(out) if out.status.success() => true,
        other => {
            let why = match other {
                Ok(out) => format!("exit {}", out.status),
                Err(e) => e.to_string(),
            };
            assert!(
                std::env::var(REQUIRE).as_deref() != Ok("1"),
                "{REQUIRE}=1 but systemd-analyze does not run: {why}"
            );
            let _ = writeln!(
                std::io::stderr(),
                "SKIPPED {test}: systemd-analyze does not run ({why})"
            );
            false
        }
    }
}

/// The overall exposure `systemd-analyze security --offline=true` gives `unit`.
fn exposure(unit: &Path) -> f64 {
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=true", "--no-pager"])
        .arg(unit)
        .output()
        .expect("systemd-analyze security");
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find_map(|l| {
            let rest = l.split("Overall exposure level for ").nth(1)?;
            rest.split(": ")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| {
            panic!(
                "no exposure level for {}:\n{text}\n{}",
                unit.display(),
                String::from_utf8_lossy(&out.stderr)
            )
        })
}

/// `install-units` for the configuration `toml` into `units/`; the unit files written.
fn install(sb: &Sandbox, toml: &str) -> Vec<PathBuf> {
    let config = sb.path("vehicle.toml");
    fs::write(&config, toml).unwrap();
    let dir = sb.path("units");
    let binary = PathBuf::from(env!("CARGO_BIN_EXE_attitude"));
    let out = sb.run(
        &[
            "install-units",
            "--dir",
            &dir.to_string_lossy(),
            "--unit-config",
            &config.to_string_lossy(),
            "--binary",
            &binary.to_string_lossy(),
            "--user",
            "root",
        ],
        STOP,
    );
    assert_success(&out);
    let mut units: Vec<PathBuf> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "service"))
        .collect();
    units.sort();
    units
}

fn unit_text(units: &[PathBuf], service: &str) -> String {
    let path = units
        .iter()
        .find(|p| p.ends_with(format!("attitude-{service}.service")))
        .unwrap_or_else(|| panic!("no unit for {service} in {units:?}"));
    fs::read_to_string(path).unwrap()
}

#[test]
fn every_unit_a_configuration_runs_verifies_and_rates_at_most_3_while_keeping_what_it_needs() {
    let test = "every_unit_a_configuration_runs_verifies_and_rates_at_most_3";
    if !systemd_analyze_or_skip(test) {
        return;
    }
    let sb = Sandbox::new("units");
    let output = sb.path("flights/f.mcap");
    // GIVEN a configuration with an MTi, a MAVLink output over UDP, a bridge and an absolute
    // output, and one with a MAVLink source over UDP and a MAVLink output on a serial port
    let with_everything = format!(
        "[reader]\nsource = \"mti\"\n[reader.mti]\nport = \"/dev/ttyUSB0\"\n\
         [logger]\noutput = \"{}\"\n[mavlink]\nurl = \"udpout:127.0.0.1:14550\"\n[bridge]\n",
        output.display()
    );
    let over_mavlink = "[reader]\nsource = \"mavlink:udpin:0.0.0.0:14550\"\n\
                        [mavlink]\nurl = \"serial:/dev/ttyAMA0:921600\"\n";
    for (name, toml, services) in [
        (
            "everything",
            with_everything.as_str(),
            &["bridge", "fuser", "imu-reader", "logger", "mavlink"][..],
        ),
        (
            "over-mavlink",
            over_mavlink,
            &["fuser", "imu-reader", "logger", "mavlink"][..],
        ),
    ] {
        let sb = Sandbox::new(name);
        let units = install(&sb, toml);
        // THEN every service it runs has a unit
        let names: Vec<String> = units
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        let want: Vec<String> = services
            .iter()
            .map(|s| format!("attitude-{s}.service"))
            .collect();
        assert_eq!(names, want, "{name}");
        // AND systemd accepts them
        let verify = Command::new("systemd-analyze")
            .arg("verify")
            .args(&units)
            .output()
            .expect("systemd-analyze verify");
        let text = String::from_utf8_lossy(&verify.stderr);
        let complaints: Vec<&str> = text
            .lines()
            .filter(|l| l.contains("attitude-") && !l.contains("attitude.target"))
            .collect();
        assert!(complaints.is_empty(), "{name}: {text}");
        // AND each is rated at most 3.0
        for unit in &units {
            let level = exposure(unit);
            eprintln!("{name}: {}: exposure {level}", unit.display());
            assert!(level <= 3.0, "{name}: {} rated {level}", unit.display());
        }
        // AND each keeps what its service needs: real time for the reader and the fuser only,
        // the network only for the MAVLink output, the bridge and a networked MAVLink source,
        // the serial port where one is read, the output directory writable for the logger
        for service in services {
            let text = unit_text(&units, service);
            let realtime = matches!(*service, "imu-reader" | "fuser");
            assert_eq!(
                text.contains("AmbientCapabilities=CAP_SYS_NICE"),
                realtime,
                "{name} {service}"
            );
            assert_eq!(
                text.contains("RestrictRealtime=yes"),
                !realtime,
                "{name} {service}"
            );
            let networked = matches!(
                (name, *service),
                (_, "bridge") | ("everything", "mavlink") | ("over-mavlink", "imu-reader")
            );
            assert_eq!(
                text.contains("AF_INET"),
                networked,
                "{name} {service}:\n{text}"
            );
            assert_eq!(
                text.contains("IPAddressDeny=any"),
                !networked,
                "{name} {service}"
            );
            for line in [
                "ProtectSystem=strict",
                "ProtectHome=yes",
                "PrivateTmp=yes",
                "SystemCallFilter=@system-service",
                "NoNewPrivileges=yes",
            ] {
                assert!(text.lines().any(|l| l == line), "{name} {service}: {line}");
            }
        }
        if name == "everything" {
            assert!(unit_text(&units, "imu-reader").contains("DeviceAllow=/dev/ttyUSB0 rw"));
            let logger = unit_text(&units, "logger");
            let dir = output.parent().unwrap().display().to_string();
            assert!(
                logger.contains(&format!("ReadWritePaths={dir}")),
                "{logger}"
            );
        } else {
            assert!(unit_text(&units, "mavlink").contains("DeviceAllow=/dev/ttyAMA0 rw"));
            assert!(unit_text(&units, "imu-reader").contains("PrivateDevices=yes"));
        }
    }
}
