//! The `attitude` commands: each one its options (clap) and its `run`, in a file of its own.
//! The work itself is in the library (`attitude::…`) and the service crates.

mod bench;
mod bridge;
mod calibrate;
mod config;
mod eval;
mod export;
mod fuse;
mod fuser;
mod import;
mod imu_reader;
mod install_units;
mod launch;
mod logger;
mod mavlink;
mod plot;
mod run;
mod status;
mod summary;
mod synth;
mod tune;
mod verify;

use attitude::config::{CommonArgs, FileConfig};
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "attitude",
    version,
    about = "Attitude estimation for a quad-rotor's companion computer: imu-reader → fuser → logger over iceoryx2 shared memory",
    long_about = "Attitude estimation for a quad-rotor's companion computer.\n\n\
        Three processes share data over iceoryx2 zero-copy shared memory: the imu-reader publishes\n\
        IMU samples (synthetic IMU by default), the fuser runs a Kalman filter on every sample, the\n\
        logger records everything to an MCAP file that Foxglove, the mcap CLI and Python open.\n\n\
        Start here:  attitude run            (10 s on the synthetic IMU → session.mcap + summary)\n\
        One service: attitude fuser --prefix attitude   (see each command's --help)"
)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
    /// More log output (debug level); RUST_LOG overrides.
    #[arg(long, short = 'v', global = true)]
    pub verbose: bool,
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per process: the size of the largest variant (`run`'s three services' options)
// costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    Run(run::Run),
    Launch(launch::Launch),
    InstallUnits(install_units::InstallUnits),
    ImuReader(imu_reader::ImuReader),
    Fuser(fuser::Fuser),
    Mavlink(mavlink::Mavlink),
    Logger(logger::Logger),
    Status(status::Status),
    Fuse(fuse::Fuse),
    Verify(verify::Verify),
    Eval(eval::Eval),
    Plot(plot::Plot),
    Tune(tune::Tune),
    Calibrate(calibrate::Calibrate),
    Bench(bench::Bench),
    Synth(synth::Synth),
    Config(config::Config),
    Bridge(bridge::Bridge),
    Summary(summary::Summary),
    Import(import::Import),
    Export(export::Export),
}

impl Command {
    /// Whether this command runs one of the pipeline's services alone (whose hot paths
    /// allocate nothing), rather than a tool or a supervisor.
    pub fn is_service(&self) -> bool {
        matches!(
            self,
            Command::ImuReader(_) | Command::Fuser(_) | Command::Logger(_)
        )
    }

    /// Runs the command.
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        match self {
            Command::Run(c) => c.run(ctx),
            Command::Launch(c) => c.run(ctx),
            Command::InstallUnits(c) => c.run(),
            Command::ImuReader(c) => c.run(ctx),
            Command::Fuser(c) => c.run(ctx),
            Command::Mavlink(c) => c.run(ctx),
            Command::Logger(c) => c.run(ctx),
            Command::Status(c) => c.run(ctx),
            Command::Fuse(c) => c.run(ctx),
            Command::Verify(c) => c.run(ctx),
            Command::Eval(c) => c.run(),
            Command::Plot(c) => c.run(),
            Command::Tune(c) => c.run(),
            Command::Calibrate(c) => c.run(),
            Command::Bench(c) => c.run(),
            Command::Synth(c) => c.run(ctx),
            Command::Config(c) => c.run(ctx),
            Command::Bridge(c) => c.run(),
            Command::Summary(c) => c.run(),
            Command::Import(c) => c.run(ctx),
            Command::Export(c) => c.run(),
        }
    }
}

/// What every command gets besides its own options: the configuration (file and global
/// options), and which global options were given.
#[derive(Debug)]
pub struct Context<'a> {
    pub cfg: FileConfig,
    pub given: Given,
    pub common: &'a CommonArgs,
}

/// Which global options were given on the command line (not only defaulted).
#[derive(Debug, Clone, Copy)]
pub struct Given {
    pub flow: bool,
    pub config: bool,
}
