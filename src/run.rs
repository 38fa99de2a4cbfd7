//! `attitude run`: the whole pipeline as three OS processes (this same binary as logger, fuser
//! and imu-reader), started so that no sample is lost at start and stopped so that none is lost
//! at the end, then summarised from the recording.
//!
//! Start: logger, fuser, reader, in any order really: the fuser subscribes to samples only once
//! the logger listens to its attitudes, and the reader publishes only once two subscribers (fuser
//! and logger) listen to its samples. Stop: the reader ends (its duration, or SIGTERM on Ctrl-C),
//! then the fuser gets SIGTERM and fuses what is queued, then the logger gets SIGTERM, records
//! what is queued and finishes the file. The children run in their own process group, so a
//! Ctrl-C reaches only this process, which then stops them in that order.

use crate::config::FileConfig;
use crate::summary::{render, summarize_recording, Summary};
use anyhow::{bail, Context, Result};
use shared::ipc::Pipeline;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How long a stopping child may take before it is killed.
const STOP_TIMEOUT: Duration = Duration::from_secs(20);
const POLL: Duration = Duration::from_millis(20);
/// How long `run` reads an MTi when neither the file nor `--duration` says, s.
const DEFAULT_MTI_DURATION_S: f64 = 10.0;

/// The paper runs its filter on each simulation with that simulation's accelerometer noise
/// (section 1.3): on `--profile paper-sim1|paper-sim2`, the `paper` filter's `acc_noise_var`
/// follows the profile unless it was set on the command line or in the configuration file.
pub fn match_paper_noise_to_profile(cfg: &mut FileConfig, fuser: &fuser::service::Args) {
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

struct Service {
    name: &'static str,
    child: Child,
}

impl Service {
    fn spawn(name: &'static str, config: &Path, extra: &[&str]) -> Result<Self> {
        let exe =
            std::env::current_exe().context("cannot find this executable to start the services")?;
        let child = Command::new(exe)
            .arg(name)
            .arg("--config")
            .arg(config)
            .args(extra)
            .stdin(Stdio::null())
            .process_group(0)
            .spawn()
            .with_context(|| format!("cannot start the {name} process"))?;
        Ok(Self { name, child })
    }

    fn terminate(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: kill(2) with a pid of a child we own; failure only means it is gone.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        }
    }

    /// Waits for the child to end; kills it after `timeout`.
    fn wait(&mut self, timeout: Duration) -> Result<ExitStatus> {
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait()? {
                return Ok(status);
            }
            if start.elapsed() > timeout {
                tracing::error!("{} did not stop within {timeout:?}: killing it", self.name);
                let _ = self.child.kill();
                return Ok(self.child.wait()?);
            }
            std::thread::sleep(POLL);
        }
    }
}

/// Runs the pipeline; returns the summary of the recording.
pub fn run(mut cfg: FileConfig, summary_json: Option<&Path>) -> Result<Summary> {
    validate_before_start(&cfg)?;
    check_replay_input(&cfg)?;
    cfg.fuser.wait_for_subscribers = 1;
    cfg.reader.wait_for_subscribers = 2;
    if cfg.mavlink.url.is_some() {
        // The MAVLink output listens to both the samples and the attitudes: nothing starts
        // before it does either.
        cfg.fuser.wait_for_subscribers += 1;
        cfg.reader.wait_for_subscribers += 1;
    }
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
    let config_path = write_effective_config(&cfg)?;
    let result = run_services(&config_path, &cfg, &output);
    let _ = std::fs::remove_file(&config_path);
    let failures = result?;

    let recording = recording::split::read_recording_or_parts(&output)
        .with_context(|| format!("cannot read back the recording {}", output.display()))?;
    let summary = summarize_recording(&recording);
    print!("{}", render(&summary));
    if let Some(path) = summary_json {
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if !failures.is_empty() {
        bail!("{}", failures.join("; "));
    }
    Ok(summary)
}

/// A replay must read a file that exists and that the logger is not about to overwrite.
fn check_replay_input(cfg: &FileConfig) -> Result<()> {
    if !matches!(cfg.reader.source, imu_reader::source::SourceKind::Replay(_)) {
        return Ok(());
    }
    let Some(input) = cfg.reader.replay_path() else {
        bail!(imu_reader::replay::ReplayError::NoPath);
    };
    let input = std::fs::canonicalize(input)
        .with_context(|| format!("cannot replay {}", input.display()))?;
    if std::fs::canonicalize(&cfg.logger.output).is_ok_and(|out| out == input) {
        bail!(
            "the replay input {} is also the recording's output: choose another --output",
            input.display()
        );
    }
    Ok(())
}

/// Every value the services would refuse, refused here, before any process starts and before
/// the logger opens (and so replaces) its output: a typo must never cost a recording.
fn validate_before_start(cfg: &FileConfig) -> Result<()> {
    cfg.pipeline.validate()?;
    cfg.logger.validate()?;
    cfg.fuser.filter_config().validate()?;
    if cfg.reader.source == imu_reader::source::SourceKind::Synthetic {
        imu_reader::synthetic::Generator::new(&cfg.reader.synthetic)?;
    }
    Ok(())
}

fn write_effective_config(cfg: &FileConfig) -> Result<PathBuf> {
    let text = toml::to_string(cfg).context("cannot serialise the configuration")?;
    let path = std::env::temp_dir().join(format!(
        "attitude-run-{}-{}.toml",
        cfg.pipeline.prefix,
        std::process::id()
    ));
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// Starts the three processes, waits for the reader, stops the rest in order. Returns the
/// failures of children (empty when all went well).
fn run_services(config: &Path, cfg: &FileConfig, output: &Path) -> Result<Vec<String>> {
    // This process's own node: only to receive SIGINT/SIGTERM the iceoryx2 way.
    let guard = Pipeline::open_named("run", &cfg.pipeline)?;
    let mut logger = Service::spawn("logger", config, &[])?;
    let mut fuser = match Service::spawn("fuser", config, &[]) {
        Ok(f) => f,
        Err(e) => {
            logger.terminate();
            let _ = logger.wait(STOP_TIMEOUT);
            return Err(e);
        }
    };
    // The MAVLink output (`--mavlink URL`), one more process beside the three.
    let mut mavlink = match cfg
        .mavlink
        .url
        .as_ref()
        .map(|_| Service::spawn("mavlink", config, &[]))
        .transpose()
    {
        Ok(m) => m,
        Err(e) => {
            for s in [&mut fuser, &mut logger] {
                s.terminate();
                let _ = s.wait(STOP_TIMEOUT);
            }
            return Err(e);
        }
    };
    let mut reader = match Service::spawn("imu-reader", config, &[]) {
        Ok(r) => r,
        Err(e) => {
            for s in [Some(&mut fuser), mavlink.as_mut(), Some(&mut logger)]
                .into_iter()
                .flatten()
            {
                s.terminate();
                let _ = s.wait(STOP_TIMEOUT);
            }
            return Err(e);
        }
    };
    tracing::info!(
        prefix = cfg.pipeline.prefix,
        output = %output.display(),
        "pipeline started: imu-reader {}, fuser {}, logger {}",
        reader.child.id(),
        fuser.child.id(),
        logger.child.id()
    );

    let mut failures = Vec::new();
    // Wait for the reader to finish; stop early on a signal or if another process dies.
    loop {
        if let Some(status) = reader.child.try_wait()? {
            if !status.success() {
                failures.push(format!("imu-reader exited with {status}"));
            }
            break;
        }
        for s in [Some(&mut fuser), mavlink.as_mut(), Some(&mut logger)]
            .into_iter()
            .flatten()
        {
            if let Some(status) = s.child.try_wait()? {
                failures.push(format!("{} exited early with {status}", s.name));
            }
        }
        if !failures.is_empty() {
            break;
        }
        if shared::ipc::stop_requested(guard.node(), POLL) {
            tracing::info!("stopping on request");
            break;
        }
    }
    // The MAVLink output after the fuser (it sends what the fuser still publishes) and before
    // the logger (which records its final health report).
    for s in [
        Some(&mut reader),
        Some(&mut fuser),
        mavlink.as_mut(),
        Some(&mut logger),
    ]
    .into_iter()
    .flatten()
    {
        s.terminate();
        let status = s.wait(STOP_TIMEOUT)?;
        if !status.success() && !failures.iter().any(|f| f.starts_with(s.name)) {
            failures.push(format!("{} exited with {status}", s.name));
        }
    }
    Ok(failures)
}
