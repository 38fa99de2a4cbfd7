//! The fuser process: woken by an iceoryx2 event for every sample, it drains all pending
//! samples, runs the filter on each and publishes one `Attitude` per sample with the input's
//! `seq`. No sleep-and-poll: between samples it sleeps in a WaitSet.

use crate::filter::{Filter, FilterConfig, FilterKind};
use serde::{Deserialize, Serialize};
use shared::ipc::{self, IpcError, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::realtime::RealtimeConfig;
use shared::seq::SeqTracker;
use shared::time::monotonic_ns;
use shared::{Attitude, CommonConfig, Health, ImuSample, ProcessRole, SessionInfo};
use std::cell::RefCell;
use std::time::Duration;

/// How often the fuser checks for new publishers to attach to.
const ATTACH_PERIOD: Duration = Duration::from_millis(50);

/// `[fuser]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Filter name: `paper`. Default `paper`.
    pub filter: FilterKind,
    /// Parameters of the `paper` filter (`[fuser.paper]`).
    pub paper: crate::paper::Params,
    /// Before subscribing to samples, wait until this many subscribers listen to `Attitude`
    /// (so that none of the first estimates is lost). Default 0: don't wait.
    pub wait_for_subscribers: usize,
    /// How long to wait for them, s. Default 10.
    pub wait_timeout_s: f64,
    /// Health report period, s. Default 1.
    pub health_period_s: f64,
    /// Real-time scheduling (`[fuser.realtime]`): SCHED_FIFO priority and CPUs.
    pub realtime: RealtimeConfig,
}

impl Config {
    /// The filter selection and parameters.
    pub fn filter_config(&self) -> FilterConfig {
        FilterConfig {
            filter: self.filter,
            paper: self.paper,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            filter: FilterKind::Paper,
            paper: crate::paper::Params::default(),
            wait_for_subscribers: 0,
            wait_timeout_s: 10.0,
            realtime: RealtimeConfig::default(),
            health_period_s: 1.0,
        }
    }
}

/// Command-line overrides of [`Config`].
#[derive(Debug, Clone, Default, clap::Args)]
#[group(skip)]
pub struct Args {
    /// Filter to run.
    #[arg(long, value_enum, help_heading = "Filter")]
    pub filter: Option<FilterKind>,
    /// Paper filter: gyro white-noise variance, (rad/s)².
    #[arg(long, value_name = "VAR", help_heading = "Filter")]
    pub gyro_noise_var: Option<f64>,
    /// Paper filter: accelerometer white-noise variance, (m/s²)².
    #[arg(long, value_name = "VAR", help_heading = "Filter")]
    pub acc_noise_var: Option<f64>,
    /// Paper filter: gyro-bias random-walk variance rate, (rad/s)²/s.
    #[arg(long, value_name = "VAR", help_heading = "Filter")]
    pub bias_walk_var: Option<f64>,
}

impl Args {
    /// Applies the overrides.
    pub fn apply(&self, cfg: &mut Config) {
        let mut f = cfg.filter_config();
        self.apply_to_filter(&mut f);
        cfg.filter = f.filter;
        cfg.paper = f.paper;
    }

    /// Applies the overrides to a filter selection (offline tools).
    pub fn apply_to_filter(&self, cfg: &mut FilterConfig) {
        if let Some(f) = self.filter {
            cfg.filter = f;
        }
        if let Some(v) = self.gyro_noise_var {
            cfg.paper.gyro_noise_var = v;
        }
        if let Some(v) = self.acc_noise_var {
            cfg.paper.acc_noise_var = v;
        }
        if let Some(v) = self.bias_walk_var {
            cfg.paper.bias_walk_var = v;
        }
    }

    /// Whether any override was given.
    pub fn is_empty(&self) -> bool {
        self.filter.is_none()
            && self.gyro_noise_var.is_none()
            && self.acc_noise_var.is_none()
            && self.bias_walk_var.is_none()
    }
}

/// Errors of the fuser process.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The filter configuration is invalid.
    #[error("invalid filter configuration: {0}")]
    Config(String),
    /// The real-time settings could not be applied.
    #[error("fuser.realtime: {0}")]
    Realtime(#[from] shared::realtime::RealtimeError),
    /// An IPC failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Samples received.
    pub samples_in: u64,
    /// Attitudes published.
    pub samples_out: u64,
    /// Gaps in input `seq`.
    pub gaps: u64,
    /// Samples lost in those gaps.
    pub lost_samples: u64,
    /// Samples the filter rejected.
    pub rejected: u64,
}

struct Runner {
    filter: Box<dyn Filter>,
    seq: SeqTracker,
    latency: LatencyWindow,
    health: Health,
}

impl Runner {
    fn process(&mut self, sample: &ImuSample, out: &ipc::Outbox<Attitude>) -> Result<(), IpcError> {
        self.seq.observe(sample.seq);
        let mut attitude = self.filter.step(sample);
        attitude.t_host_publish_ns = monotonic_ns();
        out.publish(attitude)?;
        self.latency
            .record(attitude.t_host_publish_ns.saturating_sub(sample.t_host_ns));
        self.health.samples_in += 1;
        self.health.samples_out += 1;
        Ok(())
    }

    fn report(&mut self, final_report: bool) -> Health {
        let l = self.latency.take_summary();
        let c = self.filter.counters();
        let h = &mut self.health;
        h.t_host_ns = monotonic_ns();
        h.gaps = self.seq.gaps();
        h.lost_samples = self.seq.lost();
        h.rejected = c.rejected;
        h.resets = c.resets;
        h.latency_p50_ns = l.p50_ns;
        h.latency_p99_ns = l.p99_ns;
        h.latency_max_ns = l.max_ns;
        h.final_report = u32::from(final_report);
        *h
    }
}

/// The session description the fuser publishes (filter and parameters, version).
pub fn session_json(cfg: &Config) -> String {
    let p = &cfg.paper;
    format!(
        concat!(
            "{{\"process\":\"fuser\",\"version\":\"{}\",\"filter\":\"{}\",",
            "\"paper.gyro_noise_var\":\"{:e}\",\"paper.acc_noise_var\":\"{:e}\",",
            "\"paper.bias_walk_var\":\"{:e}\",\"paper.initial_angle_var\":\"{:e}\",",
            "\"paper.initial_bias_var\":\"{:e}\",\"paper.gravity_mps2\":\"{:e}\",",
            "\"paper.max_dt_s\":\"{:e}\",\"paper.min_cos_pitch\":\"{:e}\",",
            "\"paper.acc_gate_fraction\":\"{:e}\",\"paper.divergence_var\":\"{:e}\"}}"
        ),
        env!("CARGO_PKG_VERSION"),
        cfg.filter.name(),
        p.gyro_noise_var,
        p.acc_noise_var,
        p.bias_walk_var,
        p.initial_angle_var,
        p.initial_bias_var,
        p.gravity_mps2,
        p.max_dt_s,
        p.min_cos_pitch,
        p.acc_gate_fraction,
        p.divergence_var,
    )
}

/// Why a recorded `fuser` metadata record does not give a filter configuration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SessionConfigError {
    /// A key the fuser always writes is not there.
    #[error("the fuser metadata has no {0:?} entry")]
    Missing(String),
    /// The filter name is not one this build knows.
    #[error("the fuser metadata names filter {0:?}, which this build does not have")]
    UnknownFilter(String),
    /// A parameter is not a number.
    #[error("the fuser metadata entry {key:?} = {value:?} is not a number")]
    BadNumber {
        /// The entry.
        key: String,
        /// Its text.
        value: String,
    },
}

/// The filter selection and parameters a [`session_json`] record describes (as the logger
/// stores it: one string per entry); the exact inverse, bit for bit, of what was written.
pub fn filter_config_from_session(
    values: &std::collections::BTreeMap<String, String>,
) -> Result<FilterConfig, SessionConfigError> {
    let get = |key: &str| {
        values
            .get(key)
            .ok_or_else(|| SessionConfigError::Missing(key.to_owned()))
    };
    let name = get("filter")?;
    let filter = <FilterKind as clap::ValueEnum>::value_variants()
        .iter()
        .copied()
        .find(|k| k.name() == name)
        .ok_or_else(|| SessionConfigError::UnknownFilter(name.clone()))?;
    let num = |key: &str| {
        let text = get(key)?;
        text.parse::<f64>()
            .map_err(|_| SessionConfigError::BadNumber {
                key: key.to_owned(),
                value: text.clone(),
            })
    };
    let paper = crate::paper::Params {
        gyro_noise_var: num("paper.gyro_noise_var")?,
        acc_noise_var: num("paper.acc_noise_var")?,
        bias_walk_var: num("paper.bias_walk_var")?,
        initial_angle_var: num("paper.initial_angle_var")?,
        initial_bias_var: num("paper.initial_bias_var")?,
        gravity_mps2: num("paper.gravity_mps2")?,
        max_dt_s: num("paper.max_dt_s")?,
        min_cos_pitch: num("paper.min_cos_pitch")?,
        acc_gate_fraction: num("paper.acc_gate_fraction")?,
        divergence_var: num("paper.divergence_var")?,
    };
    Ok(FilterConfig { filter, paper })
}

/// Runs the fuser until SIGINT/SIGTERM, then drains what is queued and stops.
pub fn run(common: &CommonConfig, cfg: &Config) -> Result<RunReport, Error> {
    let filter = cfg.filter_config().build().map_err(Error::Config)?;
    let pipeline = Pipeline::open(ProcessRole::Fuser, common)?;
    let attitude_out = pipeline.publisher::<Attitude>(Topic::Attitude)?;
    let health_out = pipeline.publisher::<Health>(Topic::Health)?;
    let session_out = pipeline.publisher::<SessionInfo>(Topic::Session)?;
    if let Some(info) = SessionInfo::new(ProcessRole::Fuser, &session_json(cfg)) {
        session_out.publish(info)?;
    }
    // An early report connects subscribers to this publisher, so the final one is kept for them
    // even though this process exits right after sending it.
    let mut first = Health::new(ProcessRole::Fuser);
    first.t_host_ns = monotonic_ns();
    health_out.publish(first)?;
    if cfg.wait_for_subscribers > 0 {
        attitude_out.wait_for_subscribers(
            &pipeline,
            cfg.wait_for_subscribers,
            Duration::from_secs_f64(cfg.wait_timeout_s.max(0.0)),
        )?;
    }
    // The session record is history: a subscriber gets it only once this publisher updates its
    // connections. A run shorter than one health period would otherwise never deliver it, and
    // the recording would not say which filter made it (so `attitude verify` could not rebuild it).
    session_out.update_connections()?;
    let samples_in = pipeline.subscriber::<ImuSample>(Topic::Imu)?;
    cfg.realtime.apply()?;
    if cfg.realtime.is_set() {
        tracing::info!(realtime = ?cfg.realtime, "fuser scheduling");
    }
    tracing::info!(
        filter = filter.name(),
        prefix = common.prefix,
        "fuser running on {}",
        samples_in.name()
    );

    let runner = RefCell::new(Runner {
        filter,
        seq: SeqTracker::default(),
        latency: LatencyWindow::new(),
        health: Health::new(ProcessRole::Fuser),
    });
    let waitset = ipc::waitset()?;
    let on_sample = samples_in
        .attach(&waitset)?
        .ok_or_else(|| IpcError::WaitSet {
            reason: "the sample subscriber has no listener".to_owned(),
        })?;
    let on_tick = waitset
        .attach_interval(Duration::from_secs_f64(cfg.health_period_s.max(0.01)))
        .map_err(|e| IpcError::WaitSet {
            reason: format!("{e:?}"),
        })?;
    // Receiving attaches this subscriber to publishers that appeared since; a reader in
    // as-fast-as-possible mode fills a queue in milliseconds and cannot wait for a subscriber
    // that has not attached yet, so attach on a short period, not only on the first wake-up.
    let on_attach = waitset
        .attach_interval(ATTACH_PERIOD)
        .map_err(|e| IpcError::WaitSet {
            reason: format!("{e:?}"),
        })?;
    let mut failure: Option<IpcError> = None;
    let drain = |failure: &mut Option<IpcError>| {
        let mut r = runner.borrow_mut();
        match samples_in.try_drain(|s| r.process(s, &attitude_out)) {
            Ok(Ok(_)) => {}
            Ok(Err(e)) | Err(e) => {
                failure.get_or_insert(e);
            }
        }
    };
    let outcome = waitset.wait_and_process(|id| {
        if id.has_event_from(&on_sample) || id.has_event_from(&on_attach) {
            drain(&mut failure);
        }
        if id.has_event_from(&on_attach) {
            if let Err(e) = session_out.update_connections() {
                failure.get_or_insert(e);
            }
        }
        if id.has_event_from(&on_tick) {
            let h = runner.borrow_mut().report(false);
            if let Err(e) = health_out
                .publish(h)
                .and_then(|_| session_out.update_connections())
            {
                failure.get_or_insert(e);
            }
        }
        if failure.is_some() {
            iceoryx2::prelude::CallbackProgression::Stop
        } else {
            iceoryx2::prelude::CallbackProgression::Continue
        }
    });
    // Whatever ended the loop (a signal, mostly), what is already queued still gets fused.
    drain(&mut failure);
    session_out.update_connections()?;
    let final_health = runner.borrow_mut().report(true);
    health_out.publish(final_health)?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    outcome.map_err(|e| IpcError::WaitSet {
        reason: format!("{e:?}"),
    })?;
    let r = runner.borrow();
    let report = RunReport {
        samples_in: r.health.samples_in,
        samples_out: r.health.samples_out,
        gaps: r.seq.gaps(),
        lost_samples: r.seq.lost(),
        rejected: r.filter.counters().rejected,
    };
    tracing::info!(?report, "fuser stopped");
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn as_metadata(json: &str) -> std::collections::BTreeMap<String, String> {
        // What the logger stores: every entry of the JSON object as a string.
        let mut out = std::collections::BTreeMap::new();
        let body = json.trim_start_matches('{').trim_end_matches('}');
        for pair in body.split("\",\"") {
            let pair = pair.trim_matches('"');
            if let Some((k, v)) = pair.split_once("\":\"") {
                out.insert(k.to_owned(), v.to_owned());
            }
        }
        out
    }

    #[test]
    fn the_session_record_gives_back_every_parameter_bit_for_bit() {
        let mut cfg = Config::default();
        cfg.paper.acc_noise_var = 0.1 + 0.2; // not a short decimal
        cfg.paper.bias_walk_var = 1.234_567_890_123_456_7e-9;
        cfg.paper.max_dt_s = std::f64::consts::PI / 30.0;
        let back = filter_config_from_session(&as_metadata(&session_json(&cfg))).unwrap();
        assert_eq!(back, cfg.filter_config());
        assert_eq!(
            back.paper.acc_noise_var.to_bits(),
            cfg.paper.acc_noise_var.to_bits()
        );
    }

    #[test]
    fn a_session_record_without_a_parameter_names_it() {
        let mut m = as_metadata(&session_json(&Config::default()));
        m.remove("paper.max_dt_s");
        let err = filter_config_from_session(&m).unwrap_err();
        assert!(err.to_string().contains("paper.max_dt_s"), "{err}");
        m.insert("paper.max_dt_s".into(), "fast".into());
        m.insert("filter".into(), "vqf".into());
        assert_eq!(
            filter_config_from_session(&m),
            Err(SessionConfigError::UnknownFilter("vqf".into()))
        );
    }
}
