//! `attitude run` and `attitude launch`: the whole pipeline as three OS processes (this same
//! binary as logger, fuser and imu-reader) under the [`Supervisor`], started so that no sample
//! is lost at start and stopped so that none is lost at the end.
//!
//! Start: logger, fuser, reader: the fuser subscribes to samples only once the logger listens to
//! its attitudes, and the reader publishes only once two subscribers (fuser and logger) listen
//! to its samples. Stop: the reader ends (its duration, or SIGTERM on Ctrl-C), then the fuser
//! gets SIGTERM and fuses what is queued, then the logger gets SIGTERM, records what is queued
//! and finishes the file. A service that dies meanwhile is restarted and the others go on; a
//! restarted logger records into a continuation file (see [`continuation_path`]).
//!
//! `run` is one-shot: it ends with its source and prints a summary read back from the
//! recording. `launch` is for the vehicle: it runs until stopped and never gives up the
//! pipeline for one service's sake.

use crate::config::FileConfig;
use crate::summary::{render, summarize_file, Summary};
use crate::supervisor::{ArgsFor, Outcome, ServiceSpec, SessionFailed, Supervisor};
use anyhow::{bail, Context, Result};
use imu_reader::source::SourceKind;
use shared::ipc::Pipeline;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
/// How long `run` reads an MTi when neither the file nor `--duration` says, s.
const DEFAULT_MTI_DURATION_S: f64 = 10.0;

/// The paper runs its filter on each simulation with that simulation's accelerometer noise
/// (section 1.3): on `--profile paper-sim1|paper-sim2`, the `paper` filter's `acc_noise_var`
/// follows the profile unless it was set on the command line or in the configuration file,
/// and so do `keel`'s noise densities (the same figures per √Hz), so that the two filters
/// are compared on equal terms.
pub fn match_paper_noise_to_profile(cfg: &mut FileConfig, fuser: &fuser::service::Args) {
    use synthetic::Profile;
    let synthetic = &cfg.reader.synthetic;
    let is_paper = matches!(synthetic.profile, Profile::PaperSim1 | Profile::PaperSim2);
    if cfg.reader.source != SourceKind::Synthetic || !is_paper {
        return;
    }
    let spec = synthetic.spec();
    let set_by_user = |key: &str| fuser.params.iter().any(|p| p.starts_with(key));
    if fuser.acc_noise_var.is_none()
        && !set_by_user("paper.acc_noise_var")
        && cfg.fuser.filter.paper.acc_noise_var == fuser::paper::Params::default().acc_noise_var
    {
        cfg.fuser.filter.paper.acc_noise_var = spec.acc_noise_std_mps2.powi(2);
    }
    // A white noise of standard deviation σ per sample at `rate_hz` has the density σ/√rate.
    let per_root_hz = 1.0 / spec.rate_hz.sqrt();
    let keel_defaults = fuser::keel::Params::default();
    let keel = &mut cfg.fuser.filter.keel;
    if !set_by_user("keel.acc_noise_density")
        && keel.acc_noise_density == keel_defaults.acc_noise_density
    {
        keel.acc_noise_density = spec.acc_noise_std_mps2 * per_root_hz;
    }
    if !set_by_user("keel.gyro_noise_density")
        && keel.gyro_noise_density == keel_defaults.gyro_noise_density
    {
        keel.gyro_noise_density = spec.gyro_noise_std_radps * per_root_hz;
    }
}

/// The file a logger restarted for the `n`-th time records into: beside the output, so that
/// nothing the killed logger wrote is replaced (`session.mcap` → `session.restart1.mcap`);
/// numbered `n` or the first number above it that no file uses, so that a new session's
/// restarts never replace an earlier session's (nor, with `overwrite = false`, stop at them).
pub fn continuation_path(output: &Path, n: u32) -> PathBuf {
    recording::split::free_continuation_path(output, "restart", n).1
}

/// Consumers of both samples and attitudes besides the logger and the fuser: the bridge and
/// the MAVLink output, when configured.
fn extra_consumers(cfg: &FileConfig) -> usize {
    usize::from(cfg.bridge.is_some()) + usize::from(cfg.mavlink.url.is_some())
}

/// The services in start order (logger, the bridge and the MAVLink output when configured,
/// fuser, reader), with what
/// each needs on a restart: the reader and the fuser start at once (no waiting for subscribers
/// that are already there, or for a logger that may be the one that died), and a restarted
/// logger writes a new file.
pub fn pipeline_services(cfg: &FileConfig) -> Vec<ServiceSpec> {
    let output = cfg.logger.output.clone();
    let on_restart = |flag: &'static str| -> ArgsFor {
        Box::new(move |start| {
            if start == 0 {
                Vec::new()
            } else {
                vec![flag.into(), "0".into()]
            }
        })
    };
    let mut services = vec![ServiceSpec {
        name: "logger",
        args: Box::new(move |start| {
            if start == 0 {
                Vec::new()
            } else {
                vec![
                    "--output".into(),
                    continuation_path(&output, start).into_os_string(),
                ]
            }
        }),
        ends_session: false,
    }];
    if cfg.bridge.is_some() {
        // `attitude bridge` hands over to the attitude-bridge binary (same stdin, same pid).
        services.push(ServiceSpec::new("bridge", false));
    }
    if cfg.mavlink.url.is_some() {
        services.push(ServiceSpec::new("mavlink", false));
    }
    services.extend([
        ServiceSpec {
            name: "fuser",
            args: on_restart("--wait-for-subscribers"),
            ends_session: false,
        },
        ServiceSpec {
            name: "imu-reader",
            args: on_restart("--wait-for-subscribers"),
            ends_session: true,
        },
    ]);
    services
}

/// Runs the pipeline; returns the summary of the recording.
pub fn run(mut cfg: FileConfig, summary_json: Option<&Path>) -> Result<Summary> {
    check_before_start(&cfg)?;
    // The bridge and the MAVLink output are awaited too, so they send from the first sample.
    let extra = extra_consumers(&cfg);
    cfg.fuser.wait_for_subscribers = 1 + extra;
    cfg.reader.wait_for_subscribers = 2 + extra;
    // A device runs until stopped when alone; the pipeline run ends after 10 s unless told.
    cfg.reader
        .mti
        .duration_s
        .get_or_insert(DEFAULT_MTI_DURATION_S);
    cfg.reader
        .mavlink
        .duration_s
        .get_or_insert(DEFAULT_MTI_DURATION_S);
    let output = cfg.logger.output.clone();
    let started = std::time::SystemTime::now();
    let first_file = cfg.logger.part_path(0);
    let before = FileIdentity::of(&first_file);
    // One-shot: a service given up ends the run (there would be nothing to summarise).
    let outcome = supervise(&cfg, true)?;

    // An older file the logger left as it was (it recorded nothing) is not this run's: its
    // figures would say the run did what an earlier one did.
    // A service that could not work with its input ended the run before anything was
    // recorded: there is nothing to summarise either.
    let after = FileIdentity::of(&first_file);
    let permanent = outcome.permanent_exit().is_some();
    let unwritten = after.is_none() || after == before;
    if unwritten {
        let kept = if after.is_some() {
            format!(
                ": {} is an older file, left as it was",
                first_file.display()
            )
        } else {
            String::new()
        };
        eprintln!("nothing was recorded{kept}");
    }
    if permanent || unwritten {
        match SessionFailed::of(&outcome) {
            Some(why) => return Err(why.into()),
            None => bail!("the session ended without a recording"),
        }
    }

    // Streamed: the summary's memory does not grow with the recording.
    let (summary, recording) = summarize_file(&output)
        .with_context(|| format!("cannot read back the recording {}", output.display()))?;
    for d in &recording.damage {
        eprintln!("error: {d}");
    }
    let mut summary = summary;
    summary.incidents = outcome.incidents();
    summary.continued_in = continuation_files(&output, started);
    print!("{}", render(&summary));
    if let Some(path) = summary_json {
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(why) = SessionFailed::of(&outcome) {
        return Err(why.into());
    }
    Ok(summary)
}

/// What tells one file from another at the same path: a file replaced (renamed over) or
/// rewritten differs in inode, size or modification time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FileIdentity {
    dev: u64,
    ino: u64,
    len: u64,
    modified: Option<std::time::SystemTime>,
}

impl FileIdentity {
    fn of(path: &Path) -> Option<Self> {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(path).ok()?;
        Some(Self {
            dev: m.dev(),
            ino: m.ino(),
            len: m.len(),
            modified: m.modified().ok(),
        })
    }
}

/// `attitude launch`: the pipeline supervised until SIGINT/SIGTERM (or the end of its source),
/// its services restarted when they die. Returns what happened to each.
pub fn launch(mut cfg: FileConfig) -> Result<Outcome> {
    check_before_start(&cfg)?;
    // The first start loses no sample; restarts (see `pipeline_services`) never wait.
    let extra = extra_consumers(&cfg);
    cfg.fuser.wait_for_subscribers = 1 + extra;
    cfg.reader.wait_for_subscribers = 2 + extra;
    let outcome = supervise(&cfg, false)?;
    for line in outcome.incidents() {
        tracing::warn!("{line}");
    }
    if let Some(why) = SessionFailed::of(&outcome) {
        return Err(why.into());
    }
    Ok(outcome)
}

/// Starts the services of `cfg` and supervises them until the session ends.
///
/// `run` (`give_up_ends`) with no iceoryx2 root configured keeps its processes' files in a
/// root of its own ([`shared::domain::run_root`]): a one-shot run should neither leave records
/// in the `/tmp/iceoryx2` every iceoryx2 program shares nor meet what others left there. The
/// root goes once every process of the run has exited (`launch` stays where it is configured:
/// systemd's units have their own).
fn supervise(cfg: &FileConfig, give_up_ends: bool) -> Result<Outcome> {
    let own_root = if give_up_ends && shared::domain::configured_root(&cfg.pipeline).is_none() {
        Some(shared::domain::RunRoot::create(&cfg.pipeline)?)
    } else {
        None
    };
    let Some(mut root) = own_root else {
        return supervise_in(cfg, give_up_ends);
    };
    let mut in_root = cfg.clone();
    in_root.pipeline = root.common().clone();
    // The root is dropped (removed) only after the supervisor's own node, in `supervise_in`.
    let outcome = supervise_in(&in_root, give_up_ends);
    let refused = outcome.as_ref().err().is_some_and(|e| {
        e.chain().any(|c| {
            matches!(
                c.downcast_ref::<shared::ipc::IpcError>(),
                Some(shared::ipc::IpcError::InUse { .. })
            )
        })
    });
    if refused {
        // Two runs started at once on one prefix both got past `RunRoot::create`; the other
        // one's supervisor took the prefix first, and its services are in this same root.
        root.leave_to_its_owner();
    }
    outcome
}

fn supervise_in(cfg: &FileConfig, give_up_ends: bool) -> Result<Outcome> {
    let toml = toml::to_string(cfg).context("cannot serialise the configuration")?;
    // This process's own node: to receive SIGINT/SIGTERM the iceoryx2 way, and to own the
    // prefix (refused while another pipeline's process runs on it).
    let name = if give_up_ends { "run" } else { "launch" };
    let guard = Pipeline::open_supervisor(name, &cfg.pipeline)?;
    if cfg.bridge.is_some() {
        check_bridge_config(cfg)?;
    }
    let mut supervisor = Supervisor::new(toml, cfg.supervisor, pipeline_services(cfg))?;
    supervisor.start()?;
    tracing::info!(
        prefix = cfg.pipeline.prefix,
        output = %cfg.logger.output.display(),
        "pipeline started: {}",
        supervisor
            .pids()
            .iter()
            .map(|(name, pid)| format!("{name} {pid}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let outcome = supervisor.supervise(
        |wait| shared::ipc::stop_requested(guard.node(), wait),
        give_up_ends,
    )?;
    // Every service has exited, and the prefix is still ours: its lock files and node counter
    // go with them rather than pile up in /dev/shm.
    match shared::domain::config(&cfg.pipeline)
        .and_then(|config| shared::domain::remove_leftovers(&cfg.pipeline, &config))
    {
        Ok(removed) => tracing::debug!(removed, "the prefix's files removed"),
        Err(e) => tracing::warn!("cannot remove the prefix's files: {e}"),
    }
    Ok(outcome)
}

/// The files the run's recording went on in after its first one: those of restarted loggers
/// (`NAME.restartN.mcap`) and of recordings resumed after a full disk (`NAME.resumedN.mcap`,
/// and combinations), written since `since`, oldest first.
fn continuation_files(output: &Path, since: std::time::SystemTime) -> Vec<String> {
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = match output.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut found: Vec<(std::time::SystemTime, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let rest = name.strip_prefix(&stem)?;
            let continued = rest.starts_with(".restart") || rest.starts_with(".resumed");
            let modified = e.metadata().and_then(|m| m.modified()).ok()?;
            (continued && modified >= since).then(|| (modified, e.path()))
        })
        .collect();
    found.sort();
    found
        .into_iter()
        .map(|(_, p)| p.display().to_string())
        .collect()
}

/// Everything `run` and `launch` check before any process starts or any file is opened; also
/// what `attitude config check` runs. Reads nothing but the replay input's existence, and
/// creates nothing.
pub fn check_before_start(cfg: &FileConfig) -> Result<()> {
    validate_before_start(cfg)?;
    check_replay_input(cfg)
}

/// An input that cannot be worked with, whatever is tried again: exit
/// [`shared::exit::INPUT`].
#[derive(Debug)]
pub struct UnusableInput(pub String);

impl std::fmt::Display for UnusableInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UnusableInput {}

impl shared::exit::ExitStatus for UnusableInput {
    fn exit_code(&self) -> Option<u8> {
        Some(shared::exit::INPUT)
    }
}

/// A replay must read a file that exists and that the logger is not about to overwrite.
fn check_replay_input(cfg: &FileConfig) -> Result<()> {
    if !matches!(cfg.reader.source, SourceKind::Replay(_)) {
        return Ok(());
    }
    let Some(input) = cfg.reader.replay_path() else {
        bail!(imu_reader::replay::ReplayError::NoPath);
    };
    let unusable = |why: String| UnusableInput(format!("cannot replay {}: {why}", input.display()));
    let input = std::fs::canonicalize(input).map_err(|e| unusable(e.to_string()))?;
    match std::fs::metadata(&input) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Err(unusable("it is not a regular file".to_owned()).into()),
        Err(e) => return Err(unusable(e.to_string()).into()),
    }
    // By inode: a hard link to the input is the input too.
    if crate::offline::output::same_file(&cfg.logger.output, &input) {
        bail!(
            "the replay input {} is also the recording's output: choose another --output",
            input.display()
        );
    }
    Ok(())
}

/// The logger can only create its file in a directory that exists: said now, as a usage
/// error, rather than by a logger failing on every restart.
fn check_output_directory(output: &Path) -> Result<()> {
    let dir = match output.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(shared::config::ConfigError::OutOfRange {
            key: "logger.output",
            value: output.display().to_string(),
            expected: "a file in an existing directory",
        }
        .into());
    }
    Ok(())
}

/// Every value the services would refuse, refused here, before any process starts and before
/// the logger opens (and so replaces) its output: a typo must never cost a recording.
fn validate_before_start(cfg: &FileConfig) -> Result<()> {
    cfg.pipeline.validate()?;
    cfg.logger.validate()?;
    cfg.supervisor.validate()?;
    cfg.fuser.realtime.validate("fuser.realtime")?;
    cfg.reader.realtime.validate("reader.realtime")?;
    check_output_directory(&cfg.logger.output)?;
    let first_part = cfg.logger.part_path(0);
    if !cfg.logger.overwrite && first_part.exists() {
        return Err(recording::WriteError::Exists { path: first_part }.into());
    }
    cfg.fuser.filter.validate()?;
    check_waits(cfg)?;
    // Every section, used or not: a bad value is an error before anything starts, not when
    // the configuration is first used with that source.
    cfg.reader.mti.validate()?;
    cfg.reader.replay.validate()?;
    cfg.mavlink.validate()?;
    cfg.reader
        .clock_sync
        .validate()
        .map_err(|e| anyhow::Error::from(e).context("[reader]"))?;
    match cfg.reader.source {
        SourceKind::Synthetic => {
            synthetic::Generator::new(&cfg.reader.synthetic)?;
        }
        SourceKind::Mti | SourceKind::Replay(_) => {}
        SourceKind::Mavlink(ref url) => {
            if url.is_none() && cfg.reader.mavlink.url.is_none() {
                return Err(shared::config::ConfigError::OutOfRange {
                    key: "reader.mavlink.url",
                    value: "absent".to_owned(),
                    expected: "a link to the flight controller: --source mavlink:URL or \
                               [reader.mavlink] url (udpin:, udpout:, tcpout:, serial:)",
                }
                .into());
            }
        }
    }
    Ok(())
}

/// The services' waits and report periods, and the numbers of the sections whose services
/// check them only when they start: a value too large (or infinite) cannot be a duration at all.
fn check_waits(cfg: &FileConfig) -> Result<(), shared::config::ConfigError> {
    use shared::config::{in_range, seconds, ConfigError, MAX_SECONDS};
    let (wait, period) = ("0 to 86400 seconds", "0.01 to 3600 seconds");
    seconds(
        "reader.wait_timeout_s",
        cfg.reader.wait_timeout_s,
        0.0,
        86_400.0,
        wait,
    )?;
    seconds(
        "fuser.wait_timeout_s",
        cfg.fuser.wait_timeout_s,
        0.0,
        86_400.0,
        wait,
    )?;
    let reader_period = cfg.reader.health_period_s;
    seconds(
        "reader.health_period_s",
        reader_period,
        0.01,
        3600.0,
        period,
    )?;
    seconds(
        "fuser.health_period_s",
        cfg.fuser.health_period_s,
        0.01,
        3600.0,
        period,
    )?;
    seconds(
        "fuser.state_save_period_s",
        cfg.fuser.state_save_period_s,
        1.0,
        86_400.0,
        "1 to 86400 s",
    )?;
    seconds(
        "fuser.state_max_age_s",
        cfg.fuser.state_max_age_s,
        1.0,
        MAX_SECONDS,
        "1 to 31622400 s (a year)",
    )?;
    let m = &cfg.reader.mavlink;
    if let Some(d) = m.duration_s {
        seconds(
            "reader.mavlink.duration_s",
            d,
            0.0,
            MAX_SECONDS,
            "0 to 31622400 s (a year)",
        )?;
    }
    if let Some(hz) = m.rate_hz {
        in_range("reader.mavlink.rate_hz", hz, 1.0, 10_000.0, "1 to 10000 Hz")?;
    }
    let timeout = m.response_timeout_s;
    seconds(
        "reader.mavlink.response_timeout_s",
        timeout,
        0.01,
        60.0,
        "0.01 to 60 s",
    )?;
    mavlink_wire::signing::check_signing_key(
        "reader.mavlink.signing_key",
        m.signing_key.as_deref(),
    )?;
    if m.system_id == 0 {
        return Err(ConfigError::OutOfRange {
            key: "reader.mavlink.system_id",
            value: "0".to_owned(),
            expected: "1–255 (0 is MAVLink's broadcast id)",
        });
    }
    Ok(())
}

/// `attitude-bridge check`: a bad `[bridge]` value is refused before any process starts.
fn check_bridge_config(cfg: &FileConfig) -> Result<()> {
    use std::io::Write;
    let exe = crate::bridge::executable()?;
    let toml = toml::to_string(cfg).context("cannot serialise the configuration")?;
    let mut child = Command::new(&exe)
        .args(["check", "--config", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    if let Some(mut stdin) = child.stdin.take() {
        stdin
            .write_all(toml.as_bytes())
            .with_context(|| format!("cannot give {} the configuration", exe.display()))?;
    }
    let out = child
        .wait_with_output()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    if out.status.success() {
        return Ok(());
    }
    let message = String::from_utf8_lossy(&out.stderr);
    let message = message.trim().trim_start_matches("error: ");
    if out.status.code() == Some(i32::from(shared::exit::USAGE)) {
        return Err(shared::config::ConfigError::Parse {
            path: PathBuf::from("[bridge]"),
            message: format!("[bridge]: {message}"),
        }
        .into());
    }
    bail!("{} check failed: {message}", exe.display())
}
