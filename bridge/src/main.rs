//! `attitude-bridge`: the pipeline's topics to Foxglove and Zenoh, and the ground side.
//! `attitude bridge`, `attitude logger --source zenoh` and `attitude status --remote` run
//! this binary (it sits beside `attitude`).

use attitude_bridge::config::{BridgeFile, Rate, Rates, ZenohMode};
use attitude_bridge::{ground, router, status, vehicle, zenoh_link, Error};
use clap::{Args, Parser, Subcommand};
use shared::exit;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "attitude-bridge",
    version,
    about = "The attitude pipeline off the vehicle: live in Foxglove, and over Zenoh to a ground station",
    long_about = "The attitude pipeline off the vehicle: live in Foxglove (WebSocket), and over Zenoh to a \
ground station or a fleet (key expressions attitude/<vehicle>/<topic>, the recording's CDR messages).\n\n\
On the vehicle: `attitude-bridge bridge` (what `attitude run` starts when the configuration has a \
[bridge] section). On the ground: `logger` records a vehicle, `status` shows one, `router` routes \
between them.\n\nThe default (TCP, no TLS) is for a closed network only: see the README for TLS and \
access control."
)]
struct Cli {
    /// More log output.
    #[arg(long, short = 'v', global = true)]
    verbose: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The bridge service on the vehicle: iceoryx2 → Foxglove and Zenoh, until SIGINT/SIGTERM.
    Bridge(BridgeArgs),
    /// Record one remote vehicle received over Zenoh into an MCAP file, until SIGINT/SIGTERM.
    Logger(LoggerArgs),
    /// Show a remote vehicle (or list the vehicles a router sees).
    Status(StatusArgs),
    /// A Zenoh router for a ground station (zenohd without its plugins).
    Router(RouterArgs),
    /// Check the configuration file's [pipeline] and [bridge] sections; exit 2 if one is wrong.
    Check(ConfigArgs),
}

#[derive(Args, Clone)]
struct ConfigArgs {
    /// Configuration file (TOML): its [pipeline] and [bridge] sections.
    #[arg(long, short = 'c', value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Zenoh options shared by every command.
#[derive(Args, Clone)]
struct ZenohArgs {
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/192.168.10.1:7447.
    #[arg(long = "connect", short = 'e', value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long = "listen", short = 'l', value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh mode.
    #[arg(long, value_enum)]
    mode: Option<ZenohMode>,
    /// A Zenoh configuration file (JSON5: TLS, access control); the options here override it.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

#[derive(Args)]
struct BridgeArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Namespace of the pipeline's services (as `attitude run --prefix`).
    #[arg(long, value_name = "NAME")]
    prefix: Option<String>,
    /// The vehicle's name in the key expressions (default: the prefix).
    #[arg(long, value_name = "NAME")]
    vehicle: Option<String>,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Every topic's Zenoh rate limit: Hz, or `full` (every sample).
    #[arg(long, value_name = "HZ|full")]
    rate: Option<Rate>,
    /// Where Foxglove connects, e.g. 0.0.0.0:8765 (default 127.0.0.1:8765).
    #[arg(long, value_name = "HOST:PORT")]
    foxglove_listen: Option<String>,
    /// No Foxglove server.
    #[arg(long)]
    no_foxglove: bool,
    /// No Zenoh.
    #[arg(long)]
    no_zenoh: bool,
}

#[derive(Args)]
struct LoggerArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// The vehicle to record.
    #[arg(long, value_name = "NAME")]
    vehicle: String,
    /// The MCAP file to write.
    #[arg(long, short = 'o', value_name = "FILE", default_value = "flight.mcap")]
    output: PathBuf,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Stop after this many seconds (default: at SIGINT/SIGTERM).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Refuse to replace an existing file.
    #[arg(long)]
    no_overwrite: bool,
}

#[derive(Args)]
struct StatusArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// The router or vehicle to ask, e.g. tcp/192.168.10.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    remote: Vec<String>,
    /// Show this vehicle (default: list every vehicle that answers).
    #[arg(long, value_name = "NAME")]
    vehicle: Option<String>,
    /// How long to wait for the link and the answers, seconds.
    #[arg(long, value_name = "S", default_value_t = 3.0)]
    timeout: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// A Zenoh configuration file (JSON5: TLS, access control).
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

#[derive(Args)]
struct RouterArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Endpoint to listen on (repeatable); default tcp/0.0.0.0:7447.
    #[arg(long = "listen", short = 'l', value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// A Zenoh configuration file (JSON5: TLS, access control).
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

fn load(config: &ConfigArgs) -> Result<BridgeFile, Error> {
    Ok(BridgeFile::load(config.config.as_deref())?)
}

fn apply_zenoh(file: &mut BridgeFile, z: &ZenohArgs) {
    let zc = &mut file.bridge.zenoh;
    if !z.connect.is_empty() {
        zc.connect.clone_from(&z.connect);
    }
    if !z.listen.is_empty() {
        zc.listen.clone_from(&z.listen);
    }
    if z.mode.is_some() {
        zc.mode = z.mode;
    }
    if z.zenoh_config.is_some() {
        zc.config_file.clone_from(&z.zenoh_config);
    }
}

fn seconds(s: f64, what: &'static str) -> Result<Duration, Error> {
    Duration::try_from_secs_f64(s).map_err(|_| {
        Error::Config(shared::config::ConfigError::OutOfRange {
            key: what,
            value: s.to_string(),
            expected: "a positive number of seconds",
        })
    })
}

fn run(cli: Cli) -> Result<(), Error> {
    match cli.command {
        Command::Bridge(a) => {
            let mut file = load(&a.config)?;
            if let Some(p) = a.prefix {
                file.pipeline.prefix = p;
            }
            if a.vehicle.is_some() {
                file.bridge.vehicle = a.vehicle;
            }
            apply_zenoh(&mut file, &a.zenoh);
            if let Some(r) = a.rate {
                file.bridge.zenoh.rates = Rates::all(r);
            }
            if let Some(l) = a.foxglove_listen {
                file.bridge.foxglove.listen = l;
            }
            if a.no_foxglove {
                file.bridge.foxglove.enabled = false;
            }
            if a.no_zenoh {
                file.bridge.zenoh.enabled = false;
            }
            file.validate()?;
            vehicle::run(&file.pipeline, &file.bridge)?;
            Ok(())
        }
        Command::Logger(a) => {
            let mut file = load(&a.config)?;
            apply_zenoh(&mut file, &a.zenoh);
            let opts = ground::GroundOptions {
                vehicle: a.vehicle.clone(),
                output: a.output,
                zenoh: file.bridge.zenoh,
                mode: a.zenoh.mode,
                duration: a.duration.map(|d| seconds(d, "--duration")).transpose()?,
                overwrite: !a.no_overwrite,
            };
            let report = ground::run(&opts)?;
            print!("{}", ground::render(&report, &a.vehicle));
            Ok(())
        }
        Command::Status(a) => {
            let mut file = load(&a.config)?;
            if !a.remote.is_empty() {
                file.bridge.zenoh.connect = a.remote;
            }
            if a.zenoh_config.is_some() {
                file.bridge.zenoh.config_file = a.zenoh_config;
            }
            if file.bridge.zenoh.connect.is_empty() {
                return Err(Error::Config(shared::config::ConfigError::OutOfRange {
                    key: "--remote",
                    value: "nothing".into(),
                    expected: "an endpoint to ask, e.g. --remote tcp/192.168.10.1:7447",
                }));
            }
            let timeout = seconds(a.timeout, "--timeout")?;
            let found = status_remote(&file, a.vehicle.as_deref(), timeout)?;
            if a.json {
                let text = serde_json::to_string_pretty(&found).unwrap_or_default();
                println!("{text}");
            } else if a.vehicle.is_some() {
                for s in &found {
                    print!("{}", status::render(s));
                }
            } else {
                print!("{}", status::render_list(&found));
            }
            if found.is_empty() {
                return Err(Error::Other(match a.vehicle {
                    Some(v) => format!("vehicle {v:?} did not answer within {timeout:?}"),
                    None => format!("no vehicle answered within {timeout:?}"),
                }));
            }
            Ok(())
        }
        Command::Router(a) => {
            let mut file = load(&a.config)?;
            if a.zenoh_config.is_some() {
                file.bridge.zenoh.config_file = a.zenoh_config;
            }
            let listen = if a.listen.is_empty() && file.bridge.zenoh.listen.is_empty() {
                vec!["tcp/0.0.0.0:7447".to_owned()]
            } else {
                a.listen
            };
            router::run(&file.bridge.zenoh, &listen)?;
            Ok(())
        }
        Command::Check(a) => {
            let file = load(&a)?;
            file.validate()?;
            zenoh_link::zenoh_config(&file.bridge.zenoh, None, zenoh_link::ConnectWait::Forever)?;
            Ok(())
        }
    }
}

fn status_remote(
    file: &BridgeFile,
    vehicle: Option<&str>,
    timeout: Duration,
) -> Result<Vec<status::VehicleStatus>, Error> {
    use zenoh::Wait;
    let config = zenoh_link::zenoh_config(
        &file.bridge.zenoh,
        Some(file.bridge.zenoh.mode.unwrap_or(ZenohMode::Client)),
        zenoh_link::ConnectWait::AtMost(timeout),
    )?;
    let session = zenoh_link::open(config)?;
    let key = attitude_bridge::keys::status_key(vehicle.unwrap_or("*"));
    let replies = session
        .get(&key)
        .timeout(timeout)
        .wait()
        .map_err(|source| zenoh_link::LinkError {
            what: format!("cannot query {key}"),
            source,
        })?;
    let mut found: Vec<status::VehicleStatus> = Vec::new();
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            let bytes = sample.payload().to_bytes();
            if let Ok(s) = serde_json::from_slice::<status::VehicleStatus>(&bytes) {
                found.push(s);
            }
        }
    }
    found.sort_by(|a, b| a.vehicle.cmp(&b.vehicle));
    let _ = session.close().wait();
    Ok(found)
}

/// Logs to stderr, filtered by `RUST_LOG`; Zenoh's and Foxglove's own chatter only from
/// warnings up unless asked for.
fn init_logging(verbose: bool) {
    let default = if verbose {
        "debug".to_owned()
    } else {
        let quiet = [
            "zenoh",
            "zenoh_transport",
            "zenoh_link_tcp",
            "zenoh_link_commons",
            "zenoh_config",
            "zenoh_util",
            "zenoh_runtime",
            "zenoh_task",
            "zenoh_plugin_trait",
            "foxglove",
        ];
        let mut d = "info".to_owned();
        for q in quiet {
            d.push_str(&format!(",{q}=warn"));
        }
        d
    };
    shared::logging::init_with_default(&default);
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.verbose);
    match run(cli) {
        Ok(()) => ExitCode::from(exit::OK),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
