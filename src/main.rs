//! `attitude`: the attitude-estimation pipeline in one binary: `run` starts the whole pipeline;
//! `imu-reader`, `fuser` and `logger` run one service each (for systemd, or by hand); `fuse`,
//! `verify`, `eval`, `plot`, `import` and `export` work on recordings offline.

mod config;
mod import_xbus;
mod offline;
mod run;
mod summary;

use anyhow::Context;
use clap::{Parser, Subcommand};
use config::CommonArgs;
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit codes: 0 success, 1 the pipeline, a service or an offline tool failed (a bad input
/// file; `verify`: the attitude is not reproduced), 2 bad command line or configuration.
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
    /// Run the filter over a file offline (no IPC, as fast as the machine goes).
    ///
    /// The same filter code as the live fuser, so the same bits. INPUT and OUTPUT are MCAP or
    /// CSV, by extension. The filter is the one the input's metadata records (else the
    /// defaults), with the options given on top. An MCAP output is a complete recording
    /// (samples, reference, attitudes, metadata saying how it was made) that `verify` and
    /// `eval` accept; a CSV output has one estimate per row (seq, t_ns, t_s, q_w … q_z,
    /// roll/pitch/yaw in degrees, gyro bias, status).
    Fuse {
        /// Recording (.mcap) or samples (.csv) to fuse.
        input: PathBuf,
        /// File to write (.mcap or .csv).
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
        /// Read everything, then filter, then write, instead of overlapping the three (slower;
        /// the reference the default is measured and tested against).
        #[arg(long)]
        phased: bool,
        #[command(flatten)]
        filter: fuser::service::Args,
    },
    /// Check that a recording's attitudes are reproduced bit for bit by re-running its filter.
    ///
    /// Rebuilds the filter from the recorded fuser metadata (or the options given), runs it on
    /// exactly the samples the live fuser saw, and compares every recorded attitude field but
    /// the host times. Exit 0 when reproduced, 1 when not (the first mismatch is named). A
    /// recording whose logger was killed is verified up to its last complete chunk.
    Verify {
        /// The recording (.mcap).
        file: PathBuf,
        #[command(flatten)]
        filter: fuser::service::Args,
    },
    /// Accuracy of an estimate against the reference orientation.
    ///
    /// Inclination error (angle between the true and the estimated vertical), roll, pitch and
    /// yaw errors (yaw only where the filter has a heading reference), RMSE and maximum, over
    /// the file and per window of time, next to the accelerometer-only and gyro-only solutions.
    Eval {
        /// File with the estimate (.mcap or .csv).
        file: PathBuf,
        /// Take the reference from this file's samples instead (.mcap or .csv), matched by
        /// device time.
        #[arg(long, value_name = "FILE2")]
        against: Option<PathBuf>,
        /// Print JSON (for scripts) instead of a table.
        #[arg(long)]
        json: bool,
        /// Window length of the errors over time, s.
        #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = offline::eval::parse_window)]
        window: f64,
    },
    /// Plot one angle over time (accelerometer only, gyro only, filter, reference) and the
    /// errors over time, as a PNG: the paper's Figure 1/2 view.
    Plot {
        /// Recording (.mcap) or samples (.csv); without a recorded estimate the filter is run.
        file: PathBuf,
        /// PNG file to write.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
        /// The angle to plot.
        #[arg(long, value_enum, default_value = "roll")]
        angle: offline::plot::Angle,
    },
    /// Make a recording (.mcap) from another format.
    Import {
        #[command(subcommand)]
        format: ImportFormat,
    },
    /// Write a recording's samples, and its estimates where recorded, as CSV (one row per
    /// sample; the file can be fused or imported again).
    Export {
        /// The recording (.mcap).
        file: PathBuf,
        /// CSV file to write.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
    },
}

/// Formats `attitude import` reads.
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
    /// CSV with a header row: t_s (or t_ns), gyr_x gyr_y gyr_z (rad/s), acc_x acc_y acc_z
    /// (m/s², specific force); optional mag_x mag_y mag_z, reference q_w q_x q_y q_z (scalar
    /// first, body → world; NaN allowed); other columns are ignored. Body frame x forward,
    /// y left, z up.
    Csv {
        /// The CSV file.
        file: PathBuf,
        /// The recording to write (.mcap).
        #[arg(short, long, value_name = "FILE")]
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
    let given = Given {
        flow: cli.common.flow.is_some(),
        config: cli.common.config.is_some(),
    };
    match execute(cli.command, cfg, given) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// Which global options were given on the command line (not only defaulted).
#[derive(Debug, Clone, Copy)]
struct Given {
    flow: bool,
    config: bool,
}

/// The filter an offline command runs: the `--config` file's `[fuser]` when one was given,
/// with the command-line options on top.
fn filter_choice(
    options: fuser::service::Args,
    cfg: &config::FileConfig,
    given: Given,
) -> offline::FilterChoice {
    offline::FilterChoice {
        file: given.config.then(|| cfg.fuser.filter_config()),
        options,
    }
}

/// The paper runs its filter on each simulation with that simulation's accelerometer noise
/// (section 1.3): on `--profile paper-sim1|paper-sim2`, the `paper` filter's `acc_noise_var`
/// follows the profile unless it was set on the command line or in the configuration file.
fn match_paper_noise_to_profile(cfg: &mut config::FileConfig, fuser: &fuser::service::Args) {
    use imu_reader::synthetic::Profile;
    let synthetic = &cfg.reader.synthetic;
    let is_paper = matches!(synthetic.profile, Profile::PaperSim1 | Profile::PaperSim2);
    let untouched = fuser.acc_noise_var.is_none()
        && !fuser
            .params
            .iter()
            .any(|p| p.starts_with("paper.acc_noise_var"))
        && cfg.fuser.paper.acc_noise_var == fuser::paper::Params::default().acc_noise_var;
    if cfg.reader.source == imu_reader::source::SourceKind::Synthetic && is_paper && untouched {
        cfg.fuser.paper.acc_noise_var = synthetic.spec().acc_noise_std_mps2.powi(2);
    }
}

fn execute(command: Command, mut cfg: config::FileConfig, given: Given) -> anyhow::Result<()> {
    match command {
        Command::Run {
            reader,
            fuser,
            logger,
            summary_json,
        } => {
            reader.apply(&mut cfg.reader);
            match_paper_noise_to_profile(&mut cfg, &fuser);
            fuser.apply(&mut cfg.fuser)?;
            logger.apply(&mut cfg.logger);
            if !given.flow && !cfg.reader.paced() {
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
            fuser.apply(&mut cfg.fuser)?;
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
        Command::Fuse {
            input,
            output,
            phased,
            filter,
        } => {
            let mode = if phased {
                offline::fuse::Mode::Phased
            } else {
                offline::fuse::Mode::Streamed
            };
            offline::fuse::run(&input, &output, &filter_choice(filter, &cfg, given), mode)?
        }
        Command::Verify { file, filter } => {
            offline::verify::run(&file, &filter_choice(filter, &cfg, given))?
        }
        Command::Eval {
            file,
            against,
            json,
            window,
        } => offline::eval::run(&file, against.as_deref(), json, window)?,
        Command::Plot {
            file,
            output,
            angle,
        } => offline::plot::run(&file, &output, angle)?,
        Command::Import {
            format: ImportFormat::Csv { file, output },
        } => offline::convert::import_csv(&file, &output)?,
        Command::Export { file, output } => offline::convert::export(&file, &output)?,
    }
    Ok(())
}
