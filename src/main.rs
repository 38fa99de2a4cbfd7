//! `attitude`: the attitude-estimation pipeline in one binary: `run` starts the whole pipeline;
//! `imu-reader`, `fuser` and `logger` run one service each (for systemd, or by hand).

mod config;
mod import_xbus;
mod run;
mod summary;

use anyhow::Context;
use clap::{Parser, Subcommand};
use config::CommonArgs;
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit codes: 0 success, 1 the pipeline or a service failed, 2 bad command line or
/// configuration.
const EXIT_FAILURE: u8 = 1;
const EXIT_USAGE: u8 = 2;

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
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// More log output (debug level); RUST_LOG overrides.
    #[arg(long, short = 'v', global = true)]
    verbose: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the whole pipeline (three processes), record it, and print a summary.
    Run {
        #[command(flatten)]
        reader: imu_reader::service::Args,
        #[command(flatten)]
        fuser: fuser::service::Args,
        #[command(flatten)]
        logger: logger::service::Args,
        /// Also write the summary as JSON to this file.
        #[arg(long, value_name = "PATH")]
        summary_json: Option<PathBuf>,
    },
    /// Run the imu-reader service alone: read a source and publish its samples.
    ImuReader {
        #[command(flatten)]
        reader: imu_reader::service::Args,
        /// Wait for this many sample subscribers before the first sample.
        #[arg(long, value_name = "N")]
        wait_for_subscribers: Option<usize>,
    },
    /// Run the fuser service alone: fuse every published sample into an attitude.
    Fuser {
        #[command(flatten)]
        fuser: fuser::service::Args,
        /// Wait for this many attitude subscribers before consuming samples.
        #[arg(long, value_name = "N")]
        wait_for_subscribers: Option<usize>,
    },
    /// Run the logger service alone: record every topic to MCAP until SIGINT/SIGTERM.
    Logger {
        #[command(flatten)]
        logger: logger::service::Args,
    },
    /// Convert a file from another format into a recording with the channels of a live session.
    Import {
        #[command(subcommand)]
        format: ImportFormat,
    },
}

#[derive(Debug, Subcommand)]
enum ImportFormat {
    /// A raw byte dump of an MTi's serial stream, or an MT Manager .mtb log (header, then Xbus
    /// messages), decoded as the live mti source decodes.
    Xbus {
        /// The dump or .mtb file.
        file: PathBuf,
        /// The MCAP file to write.
        #[arg(short, long, value_name = "PATH")]
        output: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(EXIT_USAGE)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    shared::logging::init(cli.verbose);
    let cfg = match cli.common.load() {
        Ok(cfg) => cfg,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let flow_given = cli.common.flow.is_some();
    match execute(cli.command, cfg, flow_given) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn execute(command: Command, mut cfg: config::FileConfig, flow_given: bool) -> anyhow::Result<()> {
    match command {
        Command::Run {
            reader,
            fuser,
            logger,
            summary_json,
        } => {
            reader.apply(&mut cfg.reader);
            fuser.apply(&mut cfg.fuser);
            logger.apply(&mut cfg.logger);
            if !flow_given && !cfg.reader.paced() {
                // An unpaced source fills any queue in milliseconds: only back-pressure keeps
                // every sample, and that is what a user replaying at max speed wants.
                cfg.pipeline.flow = shared::FlowMode::AsFastAsPossible;
            }
            run::run(cfg, summary_json.as_deref())?;
        }
        Command::ImuReader {
            reader,
            wait_for_subscribers,
        } => {
            reader.apply(&mut cfg.reader);
            if let Some(n) = wait_for_subscribers {
                cfg.reader.wait_for_subscribers = n;
            }
            imu_reader::service::run(&cfg.pipeline, &cfg.reader).context("imu-reader failed")?;
        }
        Command::Fuser {
            fuser,
            wait_for_subscribers,
        } => {
            fuser.apply(&mut cfg.fuser);
            if let Some(n) = wait_for_subscribers {
                cfg.fuser.wait_for_subscribers = n;
            }
            fuser::service::run(&cfg.pipeline, &cfg.fuser).context("fuser failed")?;
        }
        Command::Logger { logger } => {
            logger.apply(&mut cfg.logger);
            logger::service::run(&cfg.pipeline, &cfg.logger).context("logger failed")?;
        }
        Command::Import {
            format: ImportFormat::Xbus { file, output },
        } => import_xbus::run(&file, &output, &cfg.reader.mti)?,
    }
    Ok(())
}
