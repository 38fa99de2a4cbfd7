//! `attitude`: the attitude-estimation pipeline in one binary: `run` starts the whole pipeline;
//! `imu-reader`, `fuser`, `logger` and `mavlink` run one service each (for systemd, or by
//! hand); `fuse`,
//! `verify`, `eval`, `plot`, `tune`, `calibrate`, `import` and `export` work on recordings
//! offline; `bench`
//! measures the filters' speed; `synth` writes synthetic data sets to files; `config` prints
//! the documented configuration or checks a file.

use anyhow::Context;
use attitude::config::{self, CommonArgs};
use attitude::{import_xbus, offline, run};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

use shared::exit::USAGE as EXIT_USAGE;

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

/// The options of every service, for the commands that start the whole pipeline.
#[derive(Debug, clap::Args)]
struct ServiceArgs {
    #[command(flatten)]
    reader: imu_reader::service::Args,
    #[command(flatten)]
    fuser: fuser::service::Args,
    #[command(flatten)]
    logger: logger::service::Args,
    #[command(flatten)]
    mavlink: attitude_mavlink::service::Args,
}

impl ServiceArgs {
    /// Applies the command line over the configuration file.
    fn apply(&self, cfg: &mut config::FileConfig, given: &Given) -> anyhow::Result<()> {
        self.reader.apply(&mut cfg.reader);
        run::match_paper_noise_to_profile(cfg, &self.fuser);
        self.fuser.apply(&mut cfg.fuser)?;
        self.logger.apply(&mut cfg.logger);
        self.mavlink.apply(&mut cfg.mavlink);
        if !given.flow && !cfg.reader.paced() {
            // An unpaced source fills any queue in milliseconds: only back-pressure keeps
            // every sample, and that is what a user replaying at max speed wants.
            cfg.pipeline.flow = shared::FlowMode::AsFastAsPossible;
        }
        Ok(())
    }
}

// Parsed once per process: the size of the largest variant (`run`'s three services' options)
// costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Run the whole pipeline (three processes), record it, and print a summary.
    ///
    /// One-shot: it ends when its source does (10 s of synthetic IMU by default). A service
    /// that dies meanwhile is restarted (see `launch`); the summary names every restart.
    Run {
        #[command(flatten)]
        services: ServiceArgs,
        /// Also write the summary as JSON to this file.
        #[arg(long, value_name = "PATH")]
        summary_json: Option<PathBuf>,
    },
    /// Run the pipeline on the vehicle: the three services supervised until SIGINT/SIGTERM.
    ///
    /// A service that dies is restarted with a back-off (and given up after too many restarts
    /// in a row, `[supervisor]` in the configuration); the others keep running, so the fuser
    /// goes on publishing attitudes while the logger is down. A restarted logger records into
    /// NAME.restartN.mcap beside the output; a restarted imu-reader starts a new session that
    /// the fuser notices and starts again from. SIGTERM stops the services in the order of the
    /// data (reader, fuser, logger), so no published sample is lost. The services die with
    /// the supervisor, even when it is killed. Exit status 0 when stopped with every service
    /// healthy, 1 when one was given up.
    Launch {
        #[command(flatten)]
        services: ServiceArgs,
    },
    /// Write systemd units for every service the configuration runs (and attitude.target).
    ///
    /// One unit per service (logger, fuser, imu-reader; mavlink and bridge when configured), all
    /// as one user, Restart=on-failure (not after exit 2, a bad configuration), iceoryx2's files
    /// in a private runtime directory (/run/NAME, 0700), each sandboxed to what it needs (its
    /// serial port, the network only for mavlink, the bridge and a MAVLink source on UDP/TCP),
    /// real-time scheduling allowed for the reader and the fuser. Then:
    /// `systemctl daemon-reload && systemctl enable --now attitude.target`.
    InstallUnits {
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
    /// Send the fused attitude as MAVLink until SIGINT/SIGTERM: ATTITUDE_QUATERNION and
    /// ATTITUDE at --mavlink-rate (default 50 Hz), a HEARTBEAT every second, ODOMETRY if asked.
    ///
    /// To a ground station (udpout:127.0.0.1:14550 for QGroundControl on this machine) or a
    /// flight controller (serial:/dev/ttyAMA0:921600 on its TELEM2). Body FRD, world NED, as
    /// MAVLink defines them. A message the link cannot take at once is dropped and counted
    /// (`overruns` on /diagnostics), never waited for.
    Mavlink {
        /// Where to send (udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT,
        /// serial:DEVICE:BAUD); or --mavlink URL, or [mavlink] url in the configuration.
        url: Option<attitude_mavlink::url::LinkUrl>,
        #[command(flatten)]
        mavlink: attitude_mavlink::service::Args,
    },
    /// Run the logger service alone: record every topic to MCAP until SIGINT/SIGTERM.
    #[command(
        after_help = "A remote vehicle over Zenoh: attitude logger --source zenoh --vehicle NAME -o flight.mcap \
                      [--connect tcp/HOST:7447] (runs attitude-bridge; see attitude-bridge logger --help)"
    )]
    Logger {
        #[command(flatten)]
        logger: logger::service::Args,
    },
    /// Show what a running pipeline is doing: each process up or down, pid, rate, gaps,
    /// latency, CPU, memory, queue depth and filter health.
    ///
    /// Reads the health reports every process publishes about once a second (what the logger
    /// records as /diagnostics) and iceoryx2's list of nodes, for the pipeline of --prefix
    /// (and the same iceoryx2 root), however it was started: `run`, systemd or by hand. A
    /// process is `up` while it reports, `stale` when its node lives but it has not reported
    /// for 3 s (stopped, hung), `stopped` after a clean exit, `down` when it was killed or is
    /// not there. It only watches: it creates no service, claims nothing, removes nothing.
    Status {
        /// Print the state once as JSON and exit, after listening for reports 2.2 × --interval
        /// (two reports of each process, for its rate, with the default 1 s).
        #[arg(long)]
        json: bool,
        /// Redraw period of the live view, s.
        #[arg(long, value_name = "S", default_value_t = 1.0, value_parser = parse_interval)]
        interval: f64,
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
        /// Accept an input with damaged chunks: use what could be read (each damaged part is
        /// still reported on stderr). Without it a damaged input fails with exit code 1.
        #[arg(long)]
        allow_damaged: bool,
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
        /// Accept an input with damaged chunks: use what could be read (each damaged part is
        /// still reported on stderr). Without it a damaged input fails with exit code 1.
        #[arg(long)]
        allow_damaged: bool,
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
        /// Accept an input with damaged chunks: use what could be read (each damaged part is
        /// still reported on stderr). Without it a damaged input fails with exit code 1.
        #[arg(long)]
        allow_damaged: bool,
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
        /// Accept an input with damaged chunks: use what could be read (each damaged part is
        /// still reported on stderr). Without it a damaged input fails with exit code 1.
        #[arg(long)]
        allow_damaged: bool,
    },
    /// Noise parameters of the IMU from a recording at rest, by Allan deviation, and the
    /// filter settings that follow.
    ///
    /// On each gyro and accelerometer axis: the white-noise density N (angle random walk,
    /// rad/s/√Hz; velocity random walk, m/s²/√Hz) from the −1/2 slope read at τ = 1 s, the
    /// bias instability B from the flat floor around the minimum (floor / 0.664), and the rate
    /// random walk K where the curve rises again (+1/2, read at τ = 3 s). Then the `[fuser.keel]` and
    /// `[fuser.mekf]` settings to paste (the worst axis of each). Record the sensor still on a
    /// steady support for 30 min to 2 h; a recording that moves, or is too short for the
    /// bias-instability floor, is refused with the reason.
    Tune {
        /// Recording at rest (.mcap) or samples (.csv).
        file: PathBuf,
        /// Also draw the Allan deviation curves and the fitted lines as a PNG.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
        /// Print JSON (for scripts) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Calibrate a sensor from a recording: the magnetometer's hard and soft iron (`mag`), the
    /// accelerometer's bias, scale and misalignment and the gyro's bias (`imu`).
    ///
    /// Prints the fit, how far the recording supports it (coverage, residual before and after)
    /// and the `[fuser.calibration]` section to use; `--write FILE` puts it into a
    /// configuration file, keeping the rest of it. The fuser applies it to every raw sample
    /// before the filter, live and offline; the recording keeps the raw values and records
    /// the calibration with the filter, so `verify` reproduces the run.
    Calibrate {
        #[command(subcommand)]
        what: offline::calibrate::What,
    },
    /// Each filter's in-memory throughput on one thread (samples/s, ns per step, share of a
    /// core at 2 kHz).
    ///
    /// On a standard motion made once in memory by the synthetic source (1 kHz, several
    /// sinusoids, rotor vibration, noise, gyro bias); each filter built and stepped as the
    /// fuser does; one warm-up pass, then the median of the timed passes.
    Bench {
        /// The filter to measure (repeat for several); default: every filter.
        #[arg(long = "filter", value_enum, value_name = "NAME")]
        filters: Vec<fuser::filter::FilterKind>,
        /// Samples per pass.
        #[arg(long, value_name = "N", default_value_t = 1_000_000)]
        samples: usize,
        /// Timed passes per filter (the median is reported).
        #[arg(long, value_name = "R", default_value_t = 5)]
        repeats: usize,
        /// Print JSON (for scripts) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write synthetic data to files, without IPC: the hard set, or one profile.
    ///
    /// `--set hard --out-dir DIR` writes every scenario of the hard set (flips, yaw-spins,
    /// tumble, rotor-vibration, dash, banked-turn, impacts, bias-drift, mag-turns,
    /// mag-disturbed, vibration-start, long-hover, long-turns) at 100, 400 and 1000 Hz as DIR/{scenario}_{rate}hz.csv, and
    /// DIR/manifest.json listing them. `--profile NAME -o FILE.csv|FILE.mcap` writes one. The
    /// CSV has the columns fuse/eval read (seq, t_ns, t_s, gyr_*, acc_*, mag_* when present,
    /// q_* = the truth) and true_bias_x/y/z (rad/s), true_acc_bias_x/y/z (m/s²), which they
    /// ignore. The same seed writes the same bytes.
    Synth {
        /// A whole set.
        #[arg(long, value_enum, conflicts_with = "profile")]
        set: Option<offline::synth::Set>,
        /// One profile (scenario) instead of a set; `static` is the noise recording for
        /// `attitude tune` (1 h at 100 Hz unless --duration/--rate say otherwise).
        #[arg(long, value_enum)]
        profile: Option<imu_reader::synthetic::Profile>,
        /// Sample rate(s), Hz, comma-separated or repeated (default: 100,400,1000 for a set,
        /// the profile's own for one profile).
        #[arg(long = "rate", value_name = "HZ", value_delimiter = ',')]
        rates: Vec<f64>,
        /// Noise seed (default 1, or the configuration's).
        #[arg(long)]
        seed: Option<u64>,
        /// Length of every file, s (default: each scenario's own).
        #[arg(long, value_name = "SECONDS")]
        duration: Option<f64>,
        /// Directory to write the files and manifest.json into.
        #[arg(long, value_name = "DIR", conflicts_with = "output")]
        out_dir: Option<PathBuf>,
        /// One file to write (.csv or .mcap): one profile at one rate.
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
        #[command(flatten)]
        noise: offline::synth::NoiseArgs,
    },
    /// Print the documented configuration, or check a configuration file.
    ///
    /// `attitude config default > vehicle.toml` writes every key at its default, each with a
    /// comment saying what it is, its unit, its range and its default. `attitude config check
    /// vehicle.toml` reads the file and checks every value as `run` and `launch` do before they
    /// start, without starting anything or writing any file: exit 0 and one line saying what
    /// the file runs, or exit 2 and the error naming the key and what it accepts.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// Run the bridge service: the pipeline's topics live to Foxglove (WebSocket) and over Zenoh.
    ///
    /// The `attitude-bridge` binary beside this one does the work (`attitude bridge --help`
    /// shows its options); `run` starts it when the configuration has a `[bridge]` section.
    #[command(disable_help_flag = true)]
    Bridge {
        /// The bridge's options.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// The summary `attitude run` prints, of any recording: samples, gaps, latency, accuracy.
    ///
    /// Streamed in bounded memory, so a recording of hours takes no more memory than one of
    /// seconds (latency percentiles from a log histogram, within 0.8 %).
    Summary {
        /// The recording (.mcap), or the configured output of a split one.
        file: PathBuf,
        /// Print JSON (for scripts) instead of a table.
        #[arg(long)]
        json: bool,
        /// Accept a recording with damaged chunks (each damaged part is still reported on
        /// stderr).
        #[arg(long)]
        allow_damaged: bool,
    },
    /// Make a recording (.mcap) from another format.
    Import {
        #[command(subcommand)]
        format: ImportFormat,
    },
    /// Write a recording's samples, and its estimates where recorded, as CSV (one row per
    /// sample; the file can be fused or imported again), or as an MCAP recording with every
    /// channel at full rate (the `ros` profile: /imu/data as sensor_msgs/Imu, /attitude,
    /// /attitude/pose, /imu/reference, …) from a compact one.
    Export {
        /// The recording (.mcap).
        file: PathBuf,
        /// File to write: .csv, or .mcap for every channel at full rate.
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
        /// Accept an input with damaged chunks: use what could be read (each damaged part is
        /// still reported on stderr). Without it a damaged input fails with exit code 1.
        #[arg(long)]
        allow_damaged: bool,
    },
}

/// What `attitude config` does.
#[derive(Debug, Subcommand)]
enum ConfigAction {
    /// Print the configuration with every key at its default, documented (TOML).
    Default,
    /// Check a configuration file without starting anything; print what it would run.
    Check {
        /// The configuration file (TOML); --prefix and --flow apply on top, as for `launch`.
        file: PathBuf,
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

/// A redraw period: 0.1 to 60 s.
fn parse_interval(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.1..=60.0).contains(&v) => Ok(v),
        _ => Err(format!("{text:?} is not a period of 0.1 to 60 s")),
    }
}

fn main() -> ExitCode {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    if let Some(forward) = attitude::bridge::forwarded_args(&args) {
        // Only returns when the bridge could not be started.
        let e = attitude::bridge::exec(&forward);
        eprintln!("error: {e:#}");
        return ExitCode::from(shared::exit::FAILURE);
    }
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
    if !matches!(
        cli.command,
        Command::ImuReader { .. } | Command::Fuser { .. } | Command::Logger { .. }
    ) {
        tune_malloc_for_streaming();
    }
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
    match execute(cli.command, cfg, given, &cli.common) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// `attitude config`: prints the documented default, or checks a file as `launch` would.
fn config_command(action: &ConfigAction, common: &CommonArgs) -> anyhow::Result<()> {
    match action {
        ConfigAction::Default => print!("{}", config::DEFAULT_TOML),
        ConfigAction::Check { file } => {
            let args = CommonArgs {
                config: Some(file.clone()),
                ..common.clone()
            };
            let cfg = args.load()?;
            run::check_before_start(&cfg)?;
            println!("ok: {}: {}", file.display(), cfg.describe());
        }
    }
    Ok(())
}

/// Tunes glibc's malloc for the tools, whose threads (the reader, its chunk decoders, the
/// writer) allocate and free chunk-sized buffers all the time: at most two arenas (by default
/// each thread's arena keeps its own high-water mark) and a fixed mmap threshold of 256 KiB
/// (by default it rises after the first large free, and chunk buffers then fragment the heap).
/// Without both the peak RSS grew with the length of the file though nothing the tool keeps
/// does: `verify` of 4 M samples 81 MB against 28 MB, `plot` 34 MB against 26 MB (measured).
/// The services are left alone: their hot paths allocate nothing.
fn tune_malloc_for_streaming() {
    // SAFETY: mallopt only sets tunables of the allocator; called before any other thread.
    #[cfg(target_env = "gnu")]
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 10);
    }
}

/// The exit code of a failed command (see [`shared::exit`]): from the first error in the
/// chain that says what kind of failure it is; [`shared::exit::FAILURE`] otherwise.
fn exit_code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if let Some(failed) = cause.downcast_ref::<attitude::supervisor::SessionFailed>() {
            return failed.code;
        }
        if let Some(code) = reader_exit_code(cause) {
            return code;
        }
        if cause.is::<attitude::run::UnusableInput>() {
            return shared::exit::INPUT;
        }
        if let Some(logger) = cause.downcast_ref::<logger::Error>() {
            return logger.exit_code();
        }
        if let Some(mavlink) = cause.downcast_ref::<attitude_mavlink::service::Error>() {
            return mavlink.exit_code();
        }

        if let Some(e) = cause.downcast_ref::<imu_reader::mti::MtiError>() {
            if matches!(e, imu_reader::mti::MtiError::Config { .. }) {
                return shared::exit::USAGE;
            }
        }
        if let Some(e) = cause.downcast_ref::<imu_reader::replay::ReplayError>() {
            use imu_reader::replay::ReplayError;
            if matches!(
                e,
                ReplayError::NoPath | ReplayError::Bound { .. } | ReplayError::Window { .. }
            ) {
                return shared::exit::USAGE;
            }
        }
        // Their variants are `transparent`: the error inside is not in the chain of sources.
        match cause.downcast_ref::<fuser::service::Error>() {
            Some(fuser::service::Error::Ipc(_)) => return shared::exit::IPC,
            Some(fuser::service::Error::Config(_)) => return shared::exit::USAGE,
            _ => {}
        }
        if let Some(imu_reader::service::Error::Ipc(_)) =
            cause.downcast_ref::<imu_reader::service::Error>()
        {
            return shared::exit::IPC;
        }
        if cause.is::<shared::config::ConfigError>()
            || cause.is::<fuser::filter::FilterError>()
            || cause.is::<offline::UnknownFormat>()
            || cause.is::<imu_reader::synthetic::GeneratorError>()
            // Not allowed to schedule in real time: unchanged, it fails the same way again.
            || cause.is::<shared::realtime::RealtimeError>()
            || cause.is::<shared::clock_sync::ClockSyncConfigError>()
        {
            return shared::exit::USAGE;
        }
        if cause.is::<shared::ipc::IpcError>() {
            return shared::exit::IPC;
        }
        if cause.is::<recording::WriteError>() {
            return shared::exit::RECORDING;
        }
    }
    shared::exit::FAILURE
}

/// The imu-reader's errors that say what kind of failure they are: a refused configuration,
/// or an input it cannot work with (permanent: not restarted by the supervisor).
fn reader_exit_code(cause: &(dyn std::error::Error + 'static)) -> Option<u8> {
    use imu_reader::mti::MtiError;
    use imu_reader::replay::ReplayError;
    use imu_reader::source::SourceError;
    let source = match cause.downcast_ref::<imu_reader::service::Error>() {
        Some(imu_reader::service::Error::Source(source)) => Some(source),
        _ => cause.downcast_ref::<SourceError>(),
    };
    let replay = match source {
        Some(SourceError::Replay(e)) => Some(e),
        Some(SourceError::Mti(MtiError::PortMissing { .. })) => return Some(shared::exit::INPUT),
        Some(SourceError::Mti(MtiError::Config { .. }) | SourceError::Synthetic(_)) => {
            return Some(shared::exit::USAGE)
        }
        _ => cause.downcast_ref::<ReplayError>(),
    };
    let replay = replay?;
    if matches!(
        replay,
        ReplayError::Read { .. } | ReplayError::Damaged { .. }
    ) {
        Some(shared::exit::INPUT)
    } else if matches!(
        replay,
        ReplayError::NoPath | ReplayError::Bound { .. } | ReplayError::Window { .. }
    ) {
        Some(shared::exit::USAGE)
    } else {
        None
    }
}

/// Which global options were given on the command line (not only defaulted).
#[derive(Debug, Clone, Copy)]
struct Given {
    flow: bool,
    config: bool,
}

fn execute(
    command: Command,
    mut cfg: config::FileConfig,
    given: Given,
    common: &CommonArgs,
) -> anyhow::Result<()> {
    match command {
        Command::Run {
            services,
            summary_json,
        } => {
            services.apply(&mut cfg, &given)?;
            run::run(cfg, summary_json.as_deref())?;
        }
        Command::Launch { services } => {
            services.apply(&mut cfg, &given)?;
            run::launch(cfg)?;
        }
        Command::InstallUnits {
            dir,
            unit_config,
            binary,
            user,
            group,
            runtime_directory,
            no_realtime,
            force,
        } => {
            let binary = match binary {
                Some(b) => b,
                None => std::env::current_exe().context("cannot find this executable")?,
            };
            // The units follow the configuration: which services run, their devices, network
            // and output directory.
            let unit_cfg = config::FileConfig::load(Some(&unit_config)).with_context(|| {
                format!(
                    "the units are made for the configuration they run: --unit-config {}",
                    unit_config.display()
                )
            })?;
            let opts = attitude::units::UnitOptions {
                binary,
                config: unit_config,
                user,
                group,
                runtime_directory,
                realtime: !no_realtime,
                needs: attitude::units::Needs::of(&unit_cfg),
            };
            for path in attitude::units::install(&dir, &opts, force)? {
                println!("wrote {}", path.display());
            }
            println!(
                "now: systemctl daemon-reload && systemctl enable --now {}",
                attitude::units::TARGET
            );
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
        Command::Status { json, interval } => attitude::status::run(
            &cfg.pipeline,
            attitude::status::Request {
                json,
                interval: std::time::Duration::from_secs_f64(interval),
            },
        )?,
        Command::Mavlink { url, mavlink } => {
            mavlink.apply(&mut cfg.mavlink);
            if let Some(url) = url {
                cfg.mavlink.url = Some(url);
            }
            cfg.mavlink.validate()?;
            attitude_mavlink::service::run(&cfg.pipeline, &cfg.mavlink)
                .context("mavlink failed")?;
        }
        Command::Logger { logger } => {
            logger.apply(&mut cfg.logger);
            logger::service::run(&cfg.pipeline, &cfg.logger).context("logger failed")?;
        }
        Command::Config { action } => config_command(&action, common)?,
        Command::Bridge { mut args } => {
            args.insert(0, "bridge".into());
            return Err(attitude::bridge::exec(&args));
        }
        Command::Import {
            format: ImportFormat::Xbus { file, output },
        } => import_xbus::run(&file, &output, &cfg.reader.mti)?,
        Command::Fuse {
            input,
            output,
            phased,
            allow_damaged,
            filter,
        } => {
            let mode = if phased {
                offline::fuse::Mode::Phased
            } else {
                offline::fuse::Mode::Streamed
            };
            offline::fuse::run(
                &input,
                &output,
                &offline::FilterChoice::new(filter, &cfg, given.config),
                mode,
                allow_damaged,
            )?
        }
        Command::Verify {
            file,
            allow_damaged,
            filter,
        } => offline::verify::run(
            &file,
            &offline::FilterChoice::new(filter, &cfg, given.config),
            allow_damaged,
        )?,
        Command::Eval {
            file,
            against,
            json,
            window,
            allow_damaged,
        } => offline::eval::run(&file, against.as_deref(), json, window, allow_damaged)?,
        Command::Plot {
            file,
            output,
            angle,
            allow_damaged,
        } => offline::plot::run(&file, &output, angle, allow_damaged)?,
        Command::Summary {
            file,
            json,
            allow_damaged,
        } => {
            let (summary, rec) = attitude::summary::summarize_file(&file)?;
            offline::report_input(&rec, allow_damaged)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                print!("{}", attitude::summary::render(&summary));
            }
        }
        Command::Tune { file, plot, json } => offline::tune::run(&file, plot.as_deref(), json)?,
        Command::Calibrate { what } => offline::calibrate::run(&what)?,
        Command::Bench {
            filters,
            samples,
            repeats,
            json,
        } => offline::bench::run(&filters, samples, repeats, json)?,
        Command::Import {
            format: ImportFormat::Csv { file, output },
        } => offline::convert::import_csv(&file, &output)?,
        Command::Export {
            file,
            output,
            allow_damaged,
        } => offline::convert::export(&file, &output, allow_damaged)?,
        Command::Synth {
            set,
            profile,
            rates,
            seed,
            duration,
            out_dir,
            output,
            noise,
        } => offline::synth::run(
            &offline::synth::Request {
                set,
                profile,
                rates_hz: rates,
                seed,
                duration_s: duration,
                out_dir,
                output,
                noise,
            },
            &cfg.reader.synthetic,
        )?,
    }
    Ok(())
}
