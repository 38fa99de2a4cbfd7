//! `attitude status`: what a running pipeline is doing, from the health reports every process
//! publishes (what the logger records as `/diagnostics`) and iceoryx2's list of nodes.
//!
//! It only watches: it creates no service (a pipeline started later must not find one made
//! with the wrong settings), claims no prefix, and leaves dead nodes for the next start to
//! remove, so that it can report them. It works against a pipeline started any way (`run`, a
//! supervisor, systemd, by hand), as long as it is given the same prefix and iceoryx2 root.
//!
//! A process is `up` while its node lives and it reports, `stale` while its node lives but no
//! report came for [`STALE_AFTER`] (stopped by SIGSTOP, say, or hung; seen only by a watch that
//! long), `stopped` once it sent its final report and left, and `down` when its node is dead
//! (killed) or missing.

use anyhow::{Context, Result};
use serde::Serialize;
use shared::domain::{self, NodeEntry};
use shared::ipc::{Inbox, Pipeline, Topic};
use shared::{AttitudeStatus, CommonConfig, Health, ProcessRole};
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// A process that has not reported for this long is `stale` (reports come every second).
pub const STALE_AFTER: Duration = Duration::from_secs(3);

/// How long `--json` listens for reports before it prints, in redraw periods: with the default
/// 1 s, every process (reporting each second) has sent two reports and has a rate.
const JSON_LISTEN_PERIODS: f64 = 2.2;

/// The services every pipeline has, shown even when missing.
const SERVICES: [ProcessRole; 3] = [
    ProcessRole::ImuReader,
    ProcessRole::Fuser,
    ProcessRole::Logger,
];

/// State of one process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum State {
    /// Its node lives and it reports.
    Up,
    /// Its node lives, but it has not reported for a while (stopped, hung), or not yet.
    Stale,
    /// It sent its final report and its node is gone.
    Stopped,
    /// Its node is dead (the process was killed) or there is none.
    Down,
}

/// What iceoryx2 lists for a process's node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NodeSeen {
    /// A node whose process lives.
    Alive,
    /// A node whose process died without removing it (killed): the next start on the prefix
    /// removes it.
    Dead,
    /// No node.
    None,
}

/// One row of the view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessStatus {
    /// `imu-reader`, `fuser`, `logger`, or another node's name (`run`, …).
    pub name: String,
    /// Up, stale, stopped or down.
    pub state: State,
    /// Its iceoryx2 node: alive, dead (left by a killed process) or none.
    pub node: NodeSeen,
    /// OS process id, when known.
    pub pid: Option<u32>,
    /// Seconds since its last report.
    pub last_report_age_s: Option<f64>,
    /// Messages out per second over the last two reports (reader: samples; fuser: attitudes;
    /// logger: messages written).
    pub rate_hz: Option<f64>,
    /// Messages in and out, totals.
    pub samples_in: Option<u64>,
    /// Messages published or written, total.
    pub samples_out: Option<u64>,
    /// Jumps in `seq` on input, and the samples lost in them.
    pub gaps: Option<u64>,
    /// Samples lost in those gaps.
    pub lost_samples: Option<u64>,
    /// Latency percentiles over the last report interval, µs (fuser: read → published;
    /// logger: published → written).
    pub latency_p50_us: Option<f64>,
    /// 99th percentile, µs.
    pub latency_p99_us: Option<f64>,
    /// CPU use over the last two reports, % of one core.
    pub cpu_percent: Option<f64>,
    /// Resident memory, bytes.
    pub rss_bytes: Option<u64>,
    /// Deepest input queue in the last report interval, samples.
    pub queue_depth: Option<u64>,
    /// The fuser's filter: `ok`, or what went wrong in the last interval (`rejected-input`,
    /// `reset`, `gap`, `time-not-advancing`).
    pub filter: Option<String>,
    /// Every status bit the fuser's estimates had in the last interval.
    pub filter_flags: Vec<&'static str>,
    /// Filter resets and rejected inputs, totals (fuser).
    pub resets: Option<u64>,
    /// Inputs rejected, total (fuser; reader: IMU messages of a MAVLink sender that is not the
    /// autopilot).
    pub rejected: Option<u64>,
    /// MAVLink frames refused for want of a valid signature (with signing configured), when
    /// there were any.
    pub auth_rejected: Option<u64>,
    /// The clock sync of the samples' measurement times (imu-reader), or of the autopilot's
    /// clock (the MAVLink output: autopilot minus host, round trip halves as the jitter).
    pub clock: Option<ClockStatus>,
}

/// What a process's clock sync says (the imu-reader's: device time onto the host's clock).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClockStatus {
    /// Whether the fit has converged (before that, samples are marked `TIME_UNSYNCED`).
    pub converged: bool,
    /// Device clock rate minus host clock rate, ppm (positive: the device runs fast).
    pub skew_ppm: f64,
    /// Host measurement time minus device time, s.
    pub offset_s: f64,
    /// Delay jitter (arrival minus measurement time) over the last report interval: median, µs.
    pub jitter_p50_us: f64,
    /// Its 99th percentile, µs.
    pub jitter_p99_us: f64,
    /// Times the fit started over (new sessions, time jumps, delay steps; the MAVLink output:
    /// the autopilot's clock seen anew).
    pub restarts: u64,
    /// MAVLink output: messages stamped in device time because the autopilot's clock was not
    /// known yet.
    pub unsynced_out: u64,
}

impl ClockStatus {
    /// The clock sync in a report, if the process has one.
    pub fn of(h: &Health) -> Option<Self> {
        if h.clock_sync == shared::ClockSyncReport::NONE {
            return None;
        }
        Some(Self {
            converged: h.clock_sync == shared::ClockSyncReport::CONVERGED,
            skew_ppm: round(h.clock_skew_ppb as f64 / 1e3, 3),
            offset_s: round(h.clock_offset_ns as f64 / 1e9, 6),
            jitter_p50_us: round(h.clock_jitter_p50_ns as f64 / 1e3, 1),
            jitter_p99_us: round(h.clock_jitter_p99_ns as f64 / 1e3, 1),
            restarts: h.clock_restarts,
            unsynced_out: h.clock_unsynced_out,
        })
    }

    /// One line for the table's foot: `imu-reader clock: skew +100.000 ppm, …`.
    pub fn line(&self, name: &str) -> String {
        let unsynced = if self.unsynced_out > 0 {
            format!(", {} sent unsynced", self.unsynced_out)
        } else {
            String::new()
        };
        format!(
            "{name} clock: skew {:+.3} ppm, offset {:.6} s, delay jitter p50 {:.1} µs p99 {:.1} µs, {} (restarts {}{unsynced})\n",
            self.skew_ppm,
            self.offset_s,
            self.jitter_p50_us,
            self.jitter_p99_us,
            if self.converged { "converged" } else { "converging" },
            self.restarts
        )
    }
}

impl ProcessStatus {
    /// A row with what the node list says and nothing from health reports yet.
    fn without_reports(name: &str, state: State, node: NodeSeen, pid: Option<u32>) -> Self {
        Self {
            name: name.to_owned(),
            state,
            node,
            pid,
            last_report_age_s: None,
            rate_hz: None,
            samples_in: None,
            samples_out: None,
            gaps: None,
            lost_samples: None,
            latency_p50_us: None,
            latency_p99_us: None,
            cpu_percent: None,
            rss_bytes: None,
            queue_depth: None,
            filter: None,
            filter_flags: Vec::new(),
            resets: None,
            rejected: None,
            auth_rejected: None,
            clock: None,
        }
    }
}

/// The whole view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PipelineStatus {
    /// The prefix watched.
    pub prefix: String,
    /// One row per process: the three services first, then any other node on the prefix.
    pub processes: Vec<ProcessStatus>,
}

/// The last two reports of one process.
#[derive(Debug, Clone, Copy)]
struct Reports {
    last: Health,
    previous: Option<Health>,
    /// When the last one arrived (on this host's clock).
    received: Instant,
}

/// Collects reports and node states.
struct Watcher {
    pipeline: Pipeline,
    config: iceoryx2::prelude::Config,
    common: CommonConfig,
    health: Option<Inbox<Health>>,
    /// By (role name, pid).
    reports: BTreeMap<(String, u32), Reports>,
    /// Pids of pipeline processes seen alive, by name: to report one as down once its node
    /// has been removed.
    seen: BTreeMap<String, u32>,
    /// When watching began.
    started: Instant,
}

impl Watcher {
    fn new(common: &CommonConfig) -> Result<Self> {
        let pipeline = Pipeline::open_monitor("status", common)
            .with_context(|| format!("cannot watch prefix {:?}", common.prefix))?;
        let config = domain::config(common)?;
        Ok(Self {
            pipeline,
            config,
            common: common.clone(),
            health: None,
            reports: BTreeMap::new(),
            seen: BTreeMap::new(),
            started: Instant::now(),
        })
    }

    /// Takes the reports that arrived; subscribes once the pipeline has made its health
    /// service.
    fn poll(&mut self) -> Result<()> {
        if self.health.is_none() {
            self.health = self.pipeline.existing_subscriber::<Health>(Topic::Health)?;
        }
        let Some(inbox) = &self.health else {
            return Ok(());
        };
        let now = Instant::now();
        let reports = &mut self.reports;
        inbox.drain(|h| {
            let name = ProcessRole::from_u32(h.role)
                .map(|r| r.name().to_owned())
                .unwrap_or_else(|| format!("role-{}", h.role));
            let entry = reports.entry((name, h.pid)).or_insert(Reports {
                last: *h,
                previous: None,
                received: now,
            });
            if entry.last.t_host_ns != h.t_host_ns {
                entry.previous = Some(entry.last);
                entry.last = *h;
            }
            entry.received = now;
        })?;
        Ok(())
    }

    /// Whether a service's node lives but no report from it came yet.
    fn awaits_a_report(&self) -> Result<bool> {
        let nodes = domain::list_nodes(&self.common.prefix, &self.config)?;
        Ok(nodes.iter().any(|n| {
            n.alive
                && SERVICES.iter().any(|r| r.name() == n.name)
                && !self.reports.contains_key(&(n.name.clone(), n.pid))
        }))
    }

    /// The view now.
    fn snapshot(&mut self) -> Result<PipelineStatus> {
        let nodes = domain::list_nodes(&self.common.prefix, &self.config)?;
        let me = std::process::id();
        let nodes: Vec<NodeEntry> = nodes.into_iter().filter(|n| n.pid != me).collect();
        for n in nodes.iter().filter(|n| n.alive && n.is_pipeline_process()) {
            self.seen.insert(n.name.clone(), n.pid);
        }
        let mut names: Vec<String> = SERVICES.iter().map(|r| r.name().to_owned()).collect();
        for n in &nodes {
            if !names.contains(&n.name) && !n.name.is_empty() && n.name != "status" {
                names.push(n.name.clone());
            }
        }
        let processes = names
            .iter()
            .map(|name| self.process(name, &nodes))
            .collect();
        Ok(PipelineStatus {
            prefix: self.common.prefix.clone(),
            processes,
        })
    }

    fn process(&self, name: &str, nodes: &[NodeEntry]) -> ProcessStatus {
        // The living node of that name, else a dead one, else the pid last seen.
        let alive = nodes.iter().find(|n| n.name == name && n.alive);
        let dead = nodes.iter().find(|n| n.name == name && !n.alive);
        let pid = alive
            .or(dead)
            .map(|n| n.pid)
            .or_else(|| self.seen.get(name).copied());
        let reports = pid.and_then(|pid| self.reports.get(&(name.to_owned(), pid)));
        let age = reports.map(|r| r.received.elapsed());
        // Silence means something only from a process that reports (a supervisor does not),
        // and once it has been watched for long enough.
        let reporter = SERVICES.iter().any(|r| r.name() == name);
        let silent = reporter && age.unwrap_or_else(|| self.started.elapsed()) > STALE_AFTER;
        let state = match (alive, reports) {
            (Some(_), Some(r)) if r.last.final_report != 0 => State::Stopped,
            (Some(_), _) if !silent => State::Up,
            (Some(_), _) => State::Stale,
            (None, Some(r)) if r.last.final_report != 0 && dead.is_none() => State::Stopped,
            (None, _) => State::Down,
        };
        let node = match (alive, dead) {
            (Some(_), _) => NodeSeen::Alive,
            (None, Some(_)) => NodeSeen::Dead,
            (None, None) => NodeSeen::None,
        };
        let mut row = ProcessStatus::without_reports(name, state, node, pid);
        row.last_report_age_s = age.map(|a| round(a.as_secs_f64(), 1));
        if let Some(r) = reports {
            fill_from_reports(&mut row, r);
        }
        row
    }
}

fn fill_from_reports(row: &mut ProcessStatus, r: &Reports) {
    let h = &r.last;
    row.clock = ClockStatus::of(h);
    row.samples_in = Some(h.samples_in);
    row.samples_out = Some(h.samples_out);
    row.gaps = Some(h.gaps);
    row.lost_samples = Some(h.lost_samples);
    row.rss_bytes = Some(h.rss_bytes);
    let is_fuser = h.role == ProcessRole::Fuser as u32;
    let is_reader = h.role == ProcessRole::ImuReader as u32;
    if !is_reader {
        row.latency_p50_us = Some(round(h.latency_p50_ns as f64 / 1e3, 1));
        row.latency_p99_us = Some(round(h.latency_p99_ns as f64 / 1e3, 1));
        row.queue_depth = Some(h.queue_depth);
    }
    if let Some(p) = &r.previous {
        let dt_s = h.t_host_ns.saturating_sub(p.t_host_ns) as f64 / 1e9;
        if dt_s > 0.0 {
            row.rate_hz = Some(round(
                h.samples_out.saturating_sub(p.samples_out) as f64 / dt_s,
                1,
            ));
            row.cpu_percent = Some(round(
                h.cpu_time_ns.saturating_sub(p.cpu_time_ns) as f64 / 1e9 / dt_s * 100.0,
                1,
            ));
        }
    }
    if is_fuser {
        row.filter_flags = status_names(h.filter_status);
        let problems: Vec<&str> = PROBLEMS
            .iter()
            .filter(|(bit, _)| h.filter_status.contains(*bit))
            .map(|(_, name)| *name)
            .collect();
        row.filter = Some(if problems.is_empty() {
            "ok".to_owned()
        } else {
            problems.join(",")
        });
        row.resets = Some(h.resets);
        row.rejected = Some(h.rejected);
    }
    if is_reader {
        // The reader's rejected inputs: a MAVLink stranger's IMU messages.
        row.rejected = Some(h.rejected);
    }
    if h.auth_rejected > 0 {
        row.auth_rejected = Some(h.auth_rejected);
    }
}

/// The status bits that mean the filter had trouble.
const PROBLEMS: [(AttitudeStatus, &str); 4] = [
    (AttitudeStatus::REJECTED_INPUT, "rejected-input"),
    (AttitudeStatus::RESET, "reset"),
    (AttitudeStatus::GAP, "gap"),
    (AttitudeStatus::TIME_NOT_ADVANCING, "time-not-advancing"),
];

/// Every status bit's name.
const ALL_BITS: [(AttitudeStatus, &str); 10] = [
    (AttitudeStatus::REJECTED_INPUT, "rejected-input"),
    (AttitudeStatus::GAP, "gap"),
    (AttitudeStatus::RESET, "reset"),
    (AttitudeStatus::NO_ACC_UPDATE, "no-acc-update"),
    (AttitudeStatus::INITIALISED, "initialised"),
    (AttitudeStatus::TIME_NOT_ADVANCING, "time-not-advancing"),
    (AttitudeStatus::HEADING_OBSERVED, "heading-observed"),
    (AttitudeStatus::ACC_DISTURBED, "acc-disturbed"),
    (AttitudeStatus::MAG_DISTURBED, "mag-disturbed"),
    (AttitudeStatus::AT_REST, "at-rest"),
];

fn status_names(bits: AttitudeStatus) -> Vec<&'static str> {
    ALL_BITS
        .iter()
        .filter(|(bit, _)| bits.contains(*bit))
        .map(|(_, name)| *name)
        .collect()
}

fn round(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

/// What `attitude status` was asked for.
#[derive(Debug, Clone, Copy)]
pub struct Request {
    /// Print JSON once and exit.
    pub json: bool,
    /// Redraw period of the live view.
    pub interval: Duration,
}

/// Runs `attitude status`: the live view until SIGINT/SIGTERM, or one JSON document.
pub fn run(common: &CommonConfig, request: Request) -> Result<()> {
    let shown = show(common, request);
    // Its node is gone: a run that ended while it watched left its root to it.
    shared::domain::tidy_run_root(common);
    shown
}

fn show(common: &CommonConfig, request: Request) -> Result<()> {
    let mut watcher = Watcher::new(common)?;
    if request.json {
        let start = Instant::now();
        let listen = request.interval.mul_f64(JSON_LISTEN_PERIODS);
        while start.elapsed() < listen {
            watcher.poll()?;
            if shared::ipc::stop_requested(watcher.pipeline.node(), Duration::from_millis(50)) {
                break;
            }
        }
        // A service whose node lives but that has not reported yet is up or stopped (SIGSTOP,
        // hung): listening past the stale limit tells which.
        while start.elapsed() < STALE_AFTER + request.interval.min(STALE_AFTER) / 4
            && watcher.awaits_a_report()?
        {
            watcher.poll()?;
            if shared::ipc::stop_requested(watcher.pipeline.node(), Duration::from_millis(50)) {
                break;
            }
        }
        watcher.poll()?;
        let status = watcher.snapshot()?;
        println!("{}", serde_json::to_string_pretty(&status)?);
        return Ok(());
    }
    let terminal = std::io::stdout().is_terminal();
    let mut next_draw = Instant::now();
    loop {
        watcher.poll()?;
        if Instant::now() >= next_draw {
            next_draw = Instant::now() + request.interval;
            let status = watcher.snapshot()?;
            let mut out = std::io::stdout().lock();
            if terminal {
                // Home and clear: redraw in place.
                write!(out, "\x1b[H\x1b[2J")?;
            }
            write!(out, "{}", render(&status))?;
            out.flush()?;
        }
        if shared::ipc::stop_requested(watcher.pipeline.node(), Duration::from_millis(100)) {
            return Ok(());
        }
    }
}

/// The view as a table.
pub fn render(status: &PipelineStatus) -> String {
    let dash = || "-".to_owned();
    let opt = |v: Option<f64>, decimals: usize| v.map_or_else(dash, |v| format!("{v:.decimals$}"));
    let mut s = format!(
        "pipeline {:?}\n{:<11} {:<8} {:>7} {:>9} {:>6} {:>9} {:>9} {:>9} {:>6} {:>8} {:>6}  {}\n",
        status.prefix,
        "process",
        "state",
        "pid",
        "rate Hz",
        "gaps",
        "lost",
        "p50 µs",
        "p99 µs",
        "cpu %",
        "rss MiB",
        "queue",
        "filter"
    );
    for p in &status.processes {
        let state = match p.state {
            State::Up => "up",
            State::Stale => "stale",
            State::Stopped => "stopped",
            State::Down => "down",
        };
        s.push_str(&format!(
            "{:<11} {:<8} {:>7} {:>9} {:>6} {:>9} {:>9} {:>9} {:>6} {:>8} {:>6}  {}\n",
            p.name,
            state,
            p.pid.map_or_else(dash, |v| v.to_string()),
            opt(p.rate_hz, 1),
            p.gaps.map_or_else(dash, |v| v.to_string()),
            p.lost_samples.map_or_else(dash, |v| v.to_string()),
            opt(p.latency_p50_us, 1),
            opt(p.latency_p99_us, 1),
            opt(p.cpu_percent, 1),
            opt(p.rss_bytes.map(|b| b as f64 / (1 << 20) as f64), 1),
            p.queue_depth.map_or_else(dash, |v| v.to_string()),
            p.filter.clone().unwrap_or_else(dash),
        ));
    }
    for p in &status.processes {
        if let Some(clock) = &p.clock {
            s.push_str(&clock.line(&p.name));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(role: ProcessRole, t_s: u64, out: u64, cpu_ms: u64) -> Health {
        let mut h = Health::new(role);
        h.t_host_ns = t_s * 1_000_000_000;
        h.samples_out = out;
        h.cpu_time_ns = cpu_ms * 1_000_000;
        h
    }

    fn empty_row(name: &str) -> ProcessStatus {
        ProcessStatus::without_reports(name, State::Up, NodeSeen::Alive, Some(1))
    }

    #[test]
    fn rate_and_cpu_come_from_the_last_two_reports() {
        let mut row = empty_row("fuser");
        let r = Reports {
            last: report(ProcessRole::Fuser, 12, 3000, 250),
            previous: Some(report(ProcessRole::Fuser, 10, 1000, 50)),
            received: Instant::now(),
        };
        fill_from_reports(&mut row, &r);
        assert_eq!(row.rate_hz, Some(1000.0));
        assert_eq!(row.cpu_percent, Some(10.0));
        assert_eq!(row.filter.as_deref(), Some("ok"));
    }

    #[test]
    fn a_filter_that_reset_or_rejected_input_is_not_ok() {
        let mut row = empty_row("fuser");
        let mut last = report(ProcessRole::Fuser, 1, 0, 0);
        last.filter_status = AttitudeStatus::RESET | AttitudeStatus::AT_REST;
        fill_from_reports(
            &mut row,
            &Reports {
                last,
                previous: None,
                received: Instant::now(),
            },
        );
        assert_eq!(row.filter.as_deref(), Some("reset"));
        assert_eq!(row.filter_flags, vec!["reset", "at-rest"]);
        assert_eq!(row.rate_hz, None, "one report gives no rate");
    }

    #[test]
    fn the_readers_clock_sync_is_shown_below_the_table() {
        let mut row = empty_row("imu-reader");
        let mut h = report(ProcessRole::ImuReader, 1, 0, 0);
        h.clock_sync = shared::ClockSyncReport::CONVERGED;
        h.clock_skew_ppb = -150_250;
        h.clock_offset_ns = 12_345_678_901;
        h.clock_jitter_p50_ns = 8_000_400;
        h.clock_jitter_p99_ns = 15_800_000;
        fill_from_reports(
            &mut row,
            &Reports {
                last: h,
                previous: None,
                received: Instant::now(),
            },
        );
        let clock = row.clock.clone().expect("the reader's clock");
        assert_eq!((clock.skew_ppm, clock.jitter_p99_us), (-150.25, 15_800.0));
        let table = render(&PipelineStatus {
            prefix: "p".to_owned(),
            processes: vec![row],
        });
        assert!(
            table.contains(
                "imu-reader clock: skew -150.250 ppm, offset 12.345679 s, delay jitter p50 \
                 8000.4 µs p99 15800.0 µs, converged (restarts 0)"
            ),
            "{table}"
        );
    }

    #[test]
    fn the_reader_has_no_latency_or_queue_and_the_table_shows_a_dash() {
        let mut row = empty_row("imu-reader");
        fill_from_reports(
            &mut row,
            &Reports {
                last: report(ProcessRole::ImuReader, 1, 0, 0),
                previous: None,
                received: Instant::now(),
            },
        );
        assert_eq!((row.latency_p50_us, row.queue_depth), (None, None));
        let table = render(&PipelineStatus {
            prefix: "p".to_owned(),
            processes: vec![row],
        });
        assert!(table.lines().nth(2).unwrap().starts_with("imu-reader  up"));
    }
}
