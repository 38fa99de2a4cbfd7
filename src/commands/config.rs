//! `attitude config`.

use super::Context;
use attitude::config::{self, CommonArgs};
use attitude::run;
use clap::Subcommand;
use std::path::PathBuf;

/// Print the documented configuration, or check a configuration file.
///
/// `attitude config default > vehicle.toml` writes every key at its default, each with a
/// comment saying what it is, its unit, its range and its default. `attitude config check
/// vehicle.toml` reads the file and checks every value as `run` and `launch` do before they
/// start, without starting anything or writing any file: exit 0 and one line saying what
/// the file runs, or exit 2 and the error naming the key and what it accepts.
#[derive(Debug, clap::Args)]
pub struct Config {
    #[command(subcommand)]
    action: ConfigAction,
}

impl Config {
    /// Prints the documented default, or checks a file as `launch` would.
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        match self.action {
            ConfigAction::Default => print!("{}", config::DEFAULT_TOML),
            ConfigAction::Check { file } => {
                let args = CommonArgs {
                    config: Some(file.clone()),
                    ..ctx.common.clone()
                };
                let cfg = args.load()?;
                run::check_before_start(&cfg)?;
                println!("ok: {}: {}", file.display(), cfg.describe());
            }
        }
        Ok(())
    }
}

/// What `attitude config` does.
#[derive(Debug, Subcommand)]
pub enum ConfigAction {
    /// Print the configuration with every key at its default, documented (TOML).
    Default,
    /// Check a configuration file without starting anything; print what it would run.
    Check {
        /// The configuration file (TOML); --prefix and --flow apply on top, as for `launch`.
        file: PathBuf,
    },
}
