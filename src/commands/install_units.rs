//! `attitude install-units`.

use anyhow::Context as _;
use attitude::config::FileConfig;
use attitude::units;
use std::path::PathBuf;

/// Write systemd units for every service the configuration runs (and attitude.target).
///
/// One unit per service (logger, fuser, imu-reader; mavlink and bridge when configured), all
/// as one user, Restart=on-failure (not after exit 2, a bad configuration), iceoryx2's files
/// in a private runtime directory (/run/NAME, 0700), each sandboxed to what it needs (its
/// serial port, the network only for mavlink, the bridge and a MAVLink source on UDP/TCP),
/// real-time scheduling allowed for the reader and the fuser. Then:
/// `systemctl daemon-reload && systemctl enable --now attitude.target`.
#[derive(Debug, clap::Args)]
pub struct InstallUnits {
    /// Where to write the units.
    #[arg(long, value_name = "DIR", default_value = "/etc/systemd/system")]
    dir: PathBuf,
    /// The configuration file the services read (absolute; it must exist: the units
    /// follow it).
    #[arg(
        long = "unit-config",
        value_name = "FILE",
        default_value = "/etc/attitude/vehicle.toml"
    )]
    unit_config: PathBuf,
    /// The attitude binary the units start (absolute) [default: this one].
    #[arg(long, value_name = "PATH")]
    binary: Option<PathBuf>,
    /// The user the services run as (it needs the serial port: group dialout).
    #[arg(long, default_value = "attitude")]
    user: String,
    /// Its group [default: the user's name].
    #[arg(long)]
    group: Option<String>,
    /// The runtime directory's name under /run.
    #[arg(long, value_name = "NAME", default_value = "attitude")]
    runtime_directory: String,
    /// Do not allow real-time scheduling (CAP_SYS_NICE, LimitRTPRIO).
    #[arg(long)]
    no_realtime: bool,
    /// Replace unit files that differ.
    #[arg(long)]
    force: bool,
}

impl InstallUnits {
    pub fn run(self) -> anyhow::Result<()> {
        let binary = match self.binary {
            Some(b) => b,
            None => std::env::current_exe().context("cannot find this executable")?,
        };
        // The units follow the configuration: which services run, their devices, network
        // and output directory.
        let unit_cfg = FileConfig::load(Some(&self.unit_config)).with_context(|| {
            format!(
                "the units are made for the configuration they run: --unit-config {}",
                self.unit_config.display()
            )
        })?;
        let opts = units::UnitOptions {
            binary,
            config: self.unit_config,
            user: self.user,
            group: self.group,
            runtime_directory: self.runtime_directory,
            realtime: !self.no_realtime,
            needs: units::Needs::of(&unit_cfg),
        };
        for path in units::install(&self.dir, &opts, self.force)? {
            println!("wrote {}", path.display());
        }
        println!(
            "now: systemctl daemon-reload && systemctl enable --now {}",
            units::TARGET
        );
        Ok(())
    }
}
