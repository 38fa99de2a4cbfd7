//! The fuser process: woken by an iceoryx2 event for every sample, it drains all pending
//! samples, runs the filter on each and publishes one `Attitude` per sample with the input's
//! `seq`. No sleep-and-poll: between samples it sleeps in a WaitSet.

use crate::filter::{Filter, FilterConfig, FilterError, FilterKind};
use serde::{Deserialize, Serialize};
use shared::ipc::{self, IpcError, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::realtime::RealtimeConfig;
use shared::seq::SeqTracker;
use shared::time::monotonic_ns;
use shared::{Attitude, AttitudeStatus, CommonConfig, Health, ImuSample, ProcessRole, SessionInfo};
use std::cell::RefCell;
use std::time::Duration;

/// How often the fuser checks for new publishers to attach to.
const ATTACH_PERIOD: Duration = Duration::from_millis(50);

/// `[fuser]` in the TOML file: the filter configuration (`filter`, `[fuser.limits]`,
/// `[fuser.<filter>]`, `[fuser.calibration]`, all of them [`FilterConfig`]'s) beside the service's
/// own settings, in one table. A parameter is set in [`Config::filter`] and read from there: it
/// is nowhere else.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Config {
    /// Which filter runs, with every filter's parameters, the limits and the calibration.
    #[serde(flatten)]
    pub filter: FilterConfig,
    /// Before subscribing to samples, wait until this many subscribers listen to `Attitude`
    /// (so that none of the first estimates is lost). Default 0: don't wait.
    pub wait_for_subscribers: usize,
    /// How long to wait for them, s; the service starts anyway afterwards. Default 10; range
    /// 0–86400 (checked by `run`, `launch` and `config check`).
    pub wait_timeout_s: f64,
    /// Health report period, s. Default 1; range 0.01–3600.
    pub health_period_s: f64,
    /// Real-time scheduling (`[fuser.realtime]`): SCHED_FIFO priority and CPUs.
    pub realtime: RealtimeConfig,
    /// Warm start: the file the filter's state (gyro bias and its uncertainty, magnetic
    /// reference, vibration level) is saved to at stop and every `state_save_period_s`, and
    /// taken from at start when it is of the same device and recent enough (see
    /// [`crate::warm`]). `$STATE_DIRECTORY` is the service's state directory that systemd sets
    /// (`/var/lib/NAME` of the units); without it, or with "", no warm start. Default
    /// `$STATE_DIRECTORY/fuser.state`.
    pub state_file: String,
    /// Period of the saves while running, s. Default 60; range 1–86400.
    pub state_save_period_s: f64,
    /// Oldest state taken, s. Default 604800 (a week); range 1–31622400 (a year).
    pub state_max_age_s: f64,
}

/// The default `[fuser] state_file`.
pub const DEFAULT_STATE_FILE: &str = "$STATE_DIRECTORY/fuser.state";

/// The variable systemd sets to the service's state directory.
const STATE_DIRECTORY: &str = "$STATE_DIRECTORY";

impl Default for Config {
    fn default() -> Self {
        Self {
            filter: FilterConfig::default(),
            wait_for_subscribers: 0,
            wait_timeout_s: 10.0,
            realtime: RealtimeConfig::default(),
            health_period_s: 1.0,
            state_file: DEFAULT_STATE_FILE.to_owned(),
            state_save_period_s: 60.0,
            state_max_age_s: 604_800.0,
        }
    }
}

/// The keys of `[fuser]` that are the service's own, in the order the table documents them
/// (after [`FilterConfig::KEYS`]).
const SERVICE_KEYS: [&str; 7] = [
    "wait_for_subscribers",
    "wait_timeout_s",
    "health_period_s",
    "realtime",
    "state_file",
    "state_save_period_s",
    "state_max_age_s",
];

/// Read by hand rather than derived with `flatten`: a flattened part is buffered before it is
/// read, and TOML then reports a wrong value or an unknown key at the table instead of at its
/// line, without the keys it expected. Each value here is read where it stands, so the errors
/// are those of a derived struct, word for word.
impl<'de> Deserialize<'de> for Config {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::{Error as _, MapAccess, Visitor};

        /// Every key of `[fuser]`, the filter configuration's first.
        fn all_keys() -> &'static [&'static str] {
            static KEYS: std::sync::OnceLock<Vec<&'static str>> = std::sync::OnceLock::new();
            KEYS.get_or_init(|| {
                FilterConfig::KEYS
                    .iter()
                    .chain(&SERVICE_KEYS)
                    .copied()
                    .collect()
            })
        }

        struct Key(String);
        impl<'de> Deserialize<'de> for Key {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct KeyVisitor;
                impl Visitor<'_> for KeyVisitor {
                    type Value = Key;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str("field identifier")
                    }
                    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Key, E> {
                        if all_keys().contains(&v) {
                            Ok(Key(v.to_owned()))
                        } else {
                            Err(E::unknown_field(v, all_keys()))
                        }
                    }
                }
                d.deserialize_identifier(KeyVisitor)
            }
        }

        struct ConfigVisitor;
        impl<'de> Visitor<'de> for ConfigVisitor {
            type Value = Config;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("struct Config")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Config, A::Error> {
                let mut cfg = Config::default();
                let mut seen: Vec<String> = Vec::new();
                while let Some(Key(key)) = map.next_key::<Key>()? {
                    if seen.contains(&key) {
                        return Err(A::Error::custom(format_args!("duplicate field `{key}`")));
                    }
                    match key.as_str() {
                        "wait_for_subscribers" => cfg.wait_for_subscribers = map.next_value()?,
                        "wait_timeout_s" => cfg.wait_timeout_s = map.next_value()?,
                        "health_period_s" => cfg.health_period_s = map.next_value()?,
                        "realtime" => cfg.realtime = map.next_value()?,
                        "state_file" => cfg.state_file = map.next_value()?,
                        "state_save_period_s" => cfg.state_save_period_s = map.next_value()?,
                        "state_max_age_s" => cfg.state_max_age_s = map.next_value()?,
                        filter_key => cfg.filter.read_value(filter_key, &mut map)?,
                    }
                    seen.push(key);
                }
                Ok(cfg)
            }
        }

        deserializer.deserialize_struct("Config", all_keys(), ConfigVisitor)
    }
}

impl Config {
    /// The state file, `$STATE_DIRECTORY` replaced (systemd may list several directories,
    /// colon-separated: the first is taken); `None` for no warm start.
    pub fn state_path(&self) -> Option<std::path::PathBuf> {
        state_path_with(
            &self.state_file,
            std::env::var("STATE_DIRECTORY").ok().as_deref(),
        )
    }
}

fn state_path_with(configured: &str, state_directory: Option<&str>) -> Option<std::path::PathBuf> {
    if configured.is_empty() {
        return None;
    }
    if !configured.contains(STATE_DIRECTORY) {
        return Some(configured.into());
    }
    let dir = state_directory?
        .split(':')
        .next()
        .filter(|d| !d.is_empty())?;
    Some(configured.replace(STATE_DIRECTORY, dir).into())
}

/// Command-line overrides of [`Config`].
#[derive(Debug, Clone, Default, clap::Args)]
#[group(skip)]
pub struct Args {
    /// Filter to run (default keel).
    #[arg(long, value_enum, help_heading = "Filter")]
    pub filter: Option<FilterKind>,
    /// Set a filter parameter by its configuration name, e.g. `-P keel.acc_noise_density=0.004`
    /// or `-P limits.max_gyro_radps=40` (the keys of `[fuser.<filter>]`; repeatable).
    #[arg(
        long = "param",
        short = 'P',
        value_name = "KEY=VALUE",
        help_heading = "Filter"
    )]
    pub params: Vec<String>,
    /// Paper filter only (refused with another): gyro white-noise variance, (rad/s)² (same as
    /// `-P paper.gyro_noise_var=…`).
    #[arg(long, value_name = "VAR", help_heading = "Filter")]
    pub gyro_noise_var: Option<f64>,
    /// Paper filter only (refused with another): accelerometer white-noise variance, (m/s²)².
    #[arg(long, value_name = "VAR", help_heading = "Filter")]
    pub acc_noise_var: Option<f64>,
    /// Paper filter only (refused with another): gyro-bias random-walk variance rate,
    /// (rad/s)²/s.
    #[arg(long, value_name = "VAR", help_heading = "Filter")]
    pub bias_walk_var: Option<f64>,
}

impl Args {
    /// Applies the overrides.
    pub fn apply(&self, cfg: &mut Config) -> Result<(), FilterError> {
        self.apply_to_filter(&mut cfg.filter)
    }

    /// Applies the overrides to a filter selection (offline tools).
    pub fn apply_to_filter(&self, cfg: &mut FilterConfig) -> Result<(), FilterError> {
        if let Some(f) = self.filter {
            cfg.filter = f;
        }
        // These three set the paper filter's parameters: with another filter they would change
        // nothing, and whoever gives one believes it does.
        if cfg.filter != FilterKind::Paper {
            let paper_only = [
                ("--gyro-noise-var", self.gyro_noise_var),
                ("--acc-noise-var", self.acc_noise_var),
                ("--bias-walk-var", self.bias_walk_var),
            ];
            if let Some((option, _)) = paper_only.iter().find(|(_, v)| v.is_some()) {
                let name = cfg.filter.name();
                return Err(FilterError::Key {
                    key: (*option).to_owned(),
                    reason: format!(
                        "is an option of the paper filter, and the filter is {name}: add \
                         --filter paper, or set the {name} filter's own parameters with -P \
                         {name}.KEY=VALUE"
                    ),
                });
            }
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
        for kv in &self.params {
            let (key, value) = kv.split_once('=').ok_or_else(|| FilterError::Key {
                key: kv.clone(),
                reason: "expected KEY=VALUE".to_owned(),
            })?;
            cfg.set(key.trim(), value)?;
        }
        Ok(())
    }

    /// Whether any override was given.
    pub fn is_empty(&self) -> bool {
        self.filter.is_none()
            && self.params.is_empty()
            && self.gyro_noise_var.is_none()
            && self.acc_noise_var.is_none()
            && self.bias_walk_var.is_none()
    }
}

/// Errors of the fuser process.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The filter configuration is invalid.
    #[error(transparent)]
    Config(#[from] FilterError),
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
    /// Every status bit of the estimates since the last report.
    status_seen: AttitudeStatus,
    /// Time jumps and divergence resets already seen, for the log.
    resets_seen: (u64, u64),
    /// Attitudes of this drain not yet sent: one wake-up for a burst of samples.
    held: Vec<Attitude>,
    /// The warm start, when `[fuser] state_file` names one.
    keeper: Option<crate::keeper::Keeper>,
    /// The session records, read for the source's identity (with a warm start only).
    sessions_in: Option<ipc::Inbox<SessionInfo>>,
    /// The warm state taken at the first sample, still to be published in the session record.
    warm_taken: Option<crate::warm::WarmState>,
}

/// Most attitudes sent with one wake-up (far below the subscribers' queues).
const BURST: usize = 64;

impl Runner {
    fn process(&mut self, sample: &ImuSample, out: &ipc::Outbox<Attitude>) -> Result<(), IpcError> {
        if self.keeper.as_ref().is_some_and(|k| k.undecided()) {
            let device = self.reader_identity();
            if let Some(k) = &mut self.keeper {
                self.warm_taken =
                    k.decide(device, self.filter.as_mut(), shared::time::realtime_ns());
            }
        }
        self.seq.observe(sample.seq);
        let mut attitude = self.filter.step(sample);
        if attitude.status.contains(AttitudeStatus::NEW_SESSION) {
            tracing::warn!(
                seq = sample.seq,
                "the sample source started again (its seq went back): a new session, the \
                 filter starts from this sample"
            );
        }
        if attitude.status.contains(AttitudeStatus::RESET) {
            self.log_reset(sample);
        }
        attitude.t_host_publish_ns = monotonic_ns();
        self.held.push(attitude);
        if self.held.len() >= BURST {
            self.flush(out)?;
        }
        self.status_seen |= attitude.status;
        self.latency
            .record(attitude.t_host_publish_ns.saturating_sub(sample.t_host_ns));
        self.health.samples_in += 1;
        self.health.samples_out += 1;
        Ok(())
    }

    /// The source's identity from the latest imu-reader session record, waiting a little for
    /// it: the reader publishes it before its first sample, but it reaches this subscriber
    /// only once it connects to the reader.
    fn reader_identity(&mut self) -> Option<String> {
        let inbox = self.sessions_in.as_ref()?;
        let deadline = std::time::Instant::now() + Duration::from_millis(300);
        let mut identity = None;
        loop {
            let _ = inbox.try_drain(|s| {
                if s.role == ProcessRole::ImuReader as u32 {
                    if let Ok(serde_json::Value::Object(m)) = serde_json::from_str(s.text()) {
                        identity = crate::warm::device_identity(&m);
                    }
                }
                Ok::<(), ()>(())
            });
            if identity.is_some() || std::time::Instant::now() >= deadline {
                return identity;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Logs a reset: a new time base (the device time jumped) or a diverged state. A clock
    /// gone mad may jump at every sample: after the first few, only every power of two is told.
    fn log_reset(&mut self, sample: &ImuSample) {
        let c = self.filter.counters();
        let seen = &mut self.resets_seen;
        let told = |n: u64| n <= 3 || n.is_power_of_two();
        if c.time_jumps > seen.0 {
            seen.0 = c.time_jumps;
            if told(c.time_jumps) {
                tracing::warn!(
                    seq = sample.seq,
                    t_device_ns = sample.t_device_ns,
                    time_jumps = c.time_jumps,
                    "the device time jumped (beyond limits.max_gap_s, or back): a new time base, \
                     the filter keeps its attitude and starts its timing over from this sample"
                );
            }
        }
        if c.resets > seen.1 {
            seen.1 = c.resets;
            if told(c.resets) {
                tracing::warn!(
                    seq = sample.seq,
                    resets = c.resets,
                    "the filter state diverged and was reset from this sample"
                );
            }
        }
    }

    /// Sends the attitudes held, with one wake-up.
    fn flush(&mut self, out: &ipc::Outbox<Attitude>) -> Result<(), IpcError> {
        out.publish_all(&self.held)?;
        self.held.clear();
        Ok(())
    }

    /// The health report now; `queue_depth` is the deepest sample queue since the last one.
    fn report(&mut self, final_report: bool, queue_depth: u64) -> Health {
        let l = self.latency.take_summary();
        let c = self.filter.counters();
        let h = &mut self.health;
        h.stamp();
        h.queue_depth = queue_depth;
        h.filter_status = std::mem::take(&mut self.status_seen);
        h.gaps = self.seq.gaps();
        h.lost_samples = self.seq.lost();
        h.rejected = c.rejected;
        h.resets = c.resets;
        h.time_jumps = c.time_jumps;
        h.reconnects = c.sessions;
        h.latency_p50_ns = l.p50_ns;
        h.latency_p99_ns = l.p99_ns;
        h.latency_max_ns = l.max_ns;
        h.final_report = u32::from(final_report);
        *h
    }
}

/// The session description the fuser publishes (filter and parameters, version), as JSON.
pub fn session_json(cfg: &Config) -> String {
    serde_json::Value::Object(crate::filter::session_object(&cfg.filter)).to_string()
}

/// The session description after a warm start: [`session_json`] and the state the filter
/// started from (`warm.*`), so that `verify` starts from it too.
pub fn warm_session_json(cfg: &Config, warm: &crate::warm::WarmState) -> String {
    let mut obj = crate::filter::session_object(&cfg.filter);
    for (k, v) in warm.entries() {
        obj.insert(k, serde_json::Value::String(v));
    }
    serde_json::Value::Object(obj).to_string()
}

/// The filter selection and parameters a [`session_json`] record describes (as the logger
/// stores it: one string per entry); the exact inverse, bit for bit, of what was written.
pub fn filter_config_from_session(
    values: &std::collections::BTreeMap<String, String>,
) -> Result<FilterConfig, FilterError> {
    FilterConfig::from_entries(values)
}

/// Runs the fuser until SIGINT/SIGTERM, then drains what is queued and stops.
pub fn run(common: &CommonConfig, cfg: &Config) -> Result<RunReport, Error> {
    let filter = cfg.filter.build()?;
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
    first.stamp();
    health_out.publish(first)?;
    if cfg.wait_for_subscribers > 0 {
        attitude_out.wait_for_subscribers_or_start(
            &pipeline,
            cfg.wait_for_subscribers,
            shared::config::duration_s(cfg.wait_timeout_s),
        )?;
    }
    // The session record is history: a subscriber gets it only once this publisher updates its
    // connections. A run shorter than one health period would otherwise never deliver it, and
    // the recording would not say which filter made it (so `attitude verify` could not rebuild it).
    session_out.update_connections()?;
    let keeper = cfg.state_path().map(|path| {
        crate::keeper::Keeper::new(
            path,
            filter.name(),
            cfg.state_max_age_s,
            cfg.state_save_period_s,
        )
    });
    let sessions_in = match keeper {
        Some(_) => Some(pipeline.polled_subscriber::<SessionInfo>(Topic::Session)?),
        None => None,
    };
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
        status_seen: AttitudeStatus::empty(),
        resets_seen: (0, 0),
        held: Vec::with_capacity(BURST),
        keeper,
        sessions_in,
        warm_taken: None,
    });
    let waitset = ipc::waitset()?;
    let on_sample = samples_in.attach(&waitset)?.ok_or_else(|| {
        IpcError::waitset(
            "attach the samples",
            "the sample subscriber has no listener",
        )
    })?;
    let on_tick = waitset
        .attach_interval(shared::config::duration_s(cfg.health_period_s.max(0.01)))
        .map_err(|e| IpcError::waitset("attach the health timer", e))?;
    // Receiving attaches this subscriber to publishers that appeared since; a reader in
    // as-fast-as-possible mode fills a queue in milliseconds and cannot wait for a subscriber
    // that has not attached yet, so attach on a short period, not only on the first wake-up.
    let on_attach = waitset
        .attach_interval(ATTACH_PERIOD)
        .map_err(|e| IpcError::waitset("attach the attach timer", e))?;
    let mut failure: Option<IpcError> = None;
    let drain = |failure: &mut Option<IpcError>| {
        let mut r = runner.borrow_mut();
        let drained = match samples_in.try_drain(|s| r.process(s, &attitude_out)) {
            Ok(Ok(_)) => Ok(()),
            Ok(Err(e)) | Err(e) => Err(e),
        };
        if let Err(e) = drained.and_then(|()| r.flush(&attitude_out)) {
            failure.get_or_insert(e);
        }
        if let Some(warm) = r.warm_taken.take() {
            // The filter started from a saved state: the recording must say which.
            if let Some(info) = SessionInfo::new(ProcessRole::Fuser, &warm_session_json(cfg, &warm))
            {
                if let Err(e) = session_out.publish(info) {
                    failure.get_or_insert(e);
                }
            }
        }
    };
    let outcome = ipc::wait_and_process(&waitset, |id| {
        if id.has_event_from(&on_sample) || id.has_event_from(&on_attach) {
            drain(&mut failure);
        }
        if id.has_event_from(&on_attach) {
            if let Err(e) = session_out.update_connections() {
                failure.get_or_insert(e);
            }
        }
        if id.has_event_from(&on_tick) {
            let mut r = runner.borrow_mut();
            let Runner { keeper, filter, .. } = &mut *r;
            if let Some(k) = keeper {
                k.save_if_due(filter.as_ref(), false, shared::time::realtime_ns());
            }
            drop(r);
            let h = runner.borrow_mut().report(false, samples_in.take_deepest());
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
    {
        let mut r = runner.borrow_mut();
        let Runner { keeper, filter, .. } = &mut *r;
        if let Some(k) = keeper {
            k.save_if_due(filter.as_ref(), true, shared::time::realtime_ns());
        }
    }
    session_out.update_connections()?;
    let final_health = runner.borrow_mut().report(true, samples_in.take_deepest());
    health_out.publish(final_health)?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    outcome?;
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

    #[test]
    fn the_state_file_is_under_systemds_state_directory_or_none() {
        let d = DEFAULT_STATE_FILE;
        assert_eq!(
            state_path_with(d, Some("/var/lib/attitude")),
            Some("/var/lib/attitude/fuser.state".into())
        );
        assert_eq!(
            state_path_with(d, Some("/var/lib/a:/var/lib/b")),
            Some("/var/lib/a/fuser.state".into())
        );
        assert_eq!(
            state_path_with(d, None),
            None,
            "not under systemd: no warm start"
        );
        assert_eq!(state_path_with(d, Some("")), None);
        assert_eq!(state_path_with("", Some("/var/lib/attitude")), None);
        assert_eq!(
            state_path_with("/tmp/f.state", None),
            Some("/tmp/f.state".into())
        );
    }

    /// What the logger stores: every entry of the JSON object as a string.
    fn as_metadata(json: &str) -> std::collections::BTreeMap<String, String> {
        let value: serde_json::Value = serde_json::from_str(json).unwrap();
        value
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_owned()))
            .collect()
    }

    #[test]
    fn the_session_record_gives_back_every_parameter_bit_for_bit() {
        let mut cfg = Config::default();
        cfg.filter.keel.acc_noise_density = 0.1 + 0.2; // not a short decimal
        cfg.filter.keel.gyro_bias_instability = 1.234_567_890_123_456_7e-9;
        cfg.filter.keel.max_dt_s = std::f64::consts::PI / 30.0;
        let back = filter_config_from_session(&as_metadata(&session_json(&cfg))).unwrap();
        assert_eq!(back, cfg.filter);
        assert_eq!(
            back.keel.acc_noise_density.to_bits(),
            cfg.filter.keel.acc_noise_density.to_bits()
        );
    }

    #[test]
    fn a_session_record_of_an_older_version_still_reads() {
        // As the fuser wrote it before the filters had their own tables.
        let old = r#"{"process":"fuser","version":"0.1.0","filter":"paper","paper.gyro_noise_var":"5e-4","paper.acc_noise_var":"1e-2","paper.bias_walk_var":"1e-8","paper.initial_angle_var":"5e-4","paper.initial_bias_var":"5e-4","paper.gravity_mps2":"9.80665e0","paper.max_dt_s":"1e-1","paper.min_cos_pitch":"1e-3","paper.acc_gate_fraction":"5e-1","paper.divergence_var":"1e1"}"#;
        let cfg = filter_config_from_session(&as_metadata(old)).unwrap();
        assert_eq!(cfg.filter, FilterKind::Paper);
        assert_eq!(cfg.paper, crate::paper::Params::default());
    }
}
