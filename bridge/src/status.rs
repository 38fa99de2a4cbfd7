//! What a bridge answers on `attitude/<vehicle>/status`, and how `status --remote` shows it.
//!
//! The bridge keeps the latest health report of every process of its pipeline (from
//! `/diagnostics`, its own included) and counts what it receives, so a query is answered at
//! once from memory, whatever the rate limits of the link.

use serde::{Deserialize, Serialize};
use shared::{Attitude, Health, ProcessRole};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One vehicle's status, as JSON on the wire.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleStatus {
    /// The vehicle name.
    pub vehicle: String,
    /// Its pipeline's iceoryx2 prefix.
    pub prefix: String,
    /// The vehicle's host name.
    pub host: String,
    /// The bridge's version.
    pub bridge_version: String,
    /// Seconds since the bridge started.
    pub uptime_s: f64,
    /// Rate limits over Zenoh (`"50 Hz"`, `"full"`), by topic group.
    pub rates: BTreeMap<String, String>,
    /// Where Foxglove connects (`ws://…`), if served.
    pub foxglove: Option<String>,
    /// Attitudes as the bridge receives them from the fuser.
    pub attitude: StreamStatus,
    /// Samples as the bridge receives them from the reader.
    pub imu: StreamStatus,
    /// The last attitude received.
    pub last_attitude: Option<AttitudeView>,
    /// Messages the bridge dropped because the network side was behind.
    pub dropped: u64,
    /// Messages sent over Zenoh.
    pub zenoh_sent: u64,
    /// Whether Zenoh is connected to a router or peer now.
    pub zenoh_connected: bool,
    /// Times the Zenoh link came back after being lost.
    pub zenoh_reconnects: u64,
    /// Every process's latest health report.
    pub processes: Vec<ProcessStatus>,
    /// How many session records (`attitude/<vehicle>/session`) the bridge holds: a ground
    /// logger asks for them again when this grows. Absent from older bridges.
    #[serde(default)]
    pub session_records: u64,
}

/// Rate and loss of one stream.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StreamStatus {
    /// Messages per second over the last second or so.
    pub rate_hz: f64,
    /// Received in all.
    pub received: u64,
    /// Jumps in `seq`.
    pub gaps: u64,
    /// Messages those jumps skipped.
    pub lost: u64,
}

/// An attitude for people.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AttitudeView {
    /// Its `seq`.
    pub seq: u64,
    /// Roll, pitch, yaw, degrees.
    pub rpy_deg: [f64; 3],
    /// Filter status bits.
    pub status: u32,
}

/// One process's latest health report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessStatus {
    /// `imu-reader`, `fuser`, `logger`, `bridge`.
    pub name: String,
    /// OS process id.
    pub pid: u32,
    /// Seconds since the report arrived at the bridge.
    pub age_s: f64,
    /// Messages out per second, between its last two reports.
    pub rate_hz: Option<f64>,
    /// The report's counters by name (as `/diagnostics` names them).
    pub counters: BTreeMap<String, u64>,
    /// Whether it was the process's last report (it stopped).
    pub final_report: bool,
}

/// The bridge's book of what it received (vehicle side).
#[derive(Debug)]
pub struct StatusBook {
    /// The parts that do not change.
    pub base: VehicleStatus,
    started_ns: u64,
    health: BTreeMap<(u32, u32), HealthEntry>,
    rate_marks: Option<(u64, u64, u64)>,
}

#[derive(Debug, Clone, Copy)]
struct HealthEntry {
    latest: Health,
    received_ns: u64,
    previous: Option<Health>,
}

impl StatusBook {
    /// A book for `base` (vehicle, prefix, rates, …), started at monotonic `now_ns`.
    pub fn new(base: VehicleStatus, now_ns: u64) -> Self {
        Self {
            base,
            started_ns: now_ns,
            health: BTreeMap::new(),
            rate_marks: None,
        }
    }

    /// Notes a health report received at monotonic `now_ns`.
    pub fn health(&mut self, h: &Health, now_ns: u64) {
        let key = (h.role, h.pid);
        let previous = self.health.get(&key).map(|e| e.latest);
        self.health.insert(
            key,
            HealthEntry {
                latest: *h,
                received_ns: now_ns,
                previous,
            },
        );
    }

    /// Notes an attitude.
    pub fn attitude(&mut self, a: &Attitude) {
        self.base.last_attitude = Some(AttitudeView {
            seq: a.seq,
            rpy_deg: a.rpy_rad.map(f64::to_degrees),
            status: a.status.bits(),
        });
    }

    /// Updates the stream rates from the received totals, at most once a second.
    pub fn update_rates(&mut self, now_ns: u64) {
        let (att, imu) = (self.base.attitude.received, self.base.imu.received);
        match self.rate_marks {
            Some((t, a0, i0)) if now_ns >= t + 1_000_000_000 => {
                let dt = (now_ns - t) as f64 * 1e-9;
                self.base.attitude.rate_hz = (att - a0) as f64 / dt;
                self.base.imu.rate_hz = (imu - i0) as f64 / dt;
                self.rate_marks = Some((now_ns, att, imu));
            }
            Some(_) => {}
            None => self.rate_marks = Some((now_ns, att, imu)),
        }
    }

    /// The status now.
    pub fn snapshot(&self, now_ns: u64) -> VehicleStatus {
        let mut s = self.base.clone();
        s.uptime_s = now_ns.saturating_sub(self.started_ns) as f64 * 1e-9;
        s.processes = self
            .health
            .values()
            .map(|e| {
                let h = &e.latest;
                let rate_hz = e.previous.and_then(|p| {
                    let dt = h.t_host_ns.checked_sub(p.t_host_ns)? as f64 * 1e-9;
                    (dt > 0.0).then(|| h.samples_out.saturating_sub(p.samples_out) as f64 / dt)
                });
                ProcessStatus {
                    name: ProcessRole::from_u32(h.role)
                        .map(|r| r.name().to_owned())
                        .unwrap_or_else(|| format!("role-{}", h.role)),
                    pid: h.pid,
                    age_s: now_ns.saturating_sub(e.received_ns) as f64 * 1e-9,
                    rate_hz,
                    counters: h
                        .counters()
                        .iter()
                        .map(|(k, v)| ((*k).to_owned(), *v))
                        .collect(),
                    final_report: h.final_report != 0,
                }
            })
            .collect();
        s
    }
}

fn us(ns: Option<&u64>) -> String {
    match ns {
        Some(&ns) => format!("{:.1} µs", ns as f64 / 1e3),
        None => "-".to_owned(),
    }
}

/// `status --remote` for one vehicle: its rates, gaps and latency.
pub fn render(s: &VehicleStatus) -> String {
    let mut out = String::new();
    let rates: Vec<String> = s.rates.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let _ = writeln!(
        out,
        "vehicle      {}  (prefix {}, host {}, bridge {} up {:.0} s)",
        s.vehicle, s.prefix, s.host, s.bridge_version, s.uptime_s
    );
    let _ = writeln!(
        out,
        "link         zenoh {}  reconnects {}  sent {}  dropped at the bridge {}  limits: {}",
        if s.zenoh_connected {
            "connected"
        } else {
            "not connected"
        },
        s.zenoh_reconnects,
        s.zenoh_sent,
        s.dropped,
        rates.join(", ")
    );
    if let Some(f) = &s.foxglove {
        let _ = writeln!(out, "foxglove     {f}");
    }
    for (name, st) in [("attitude", &s.attitude), ("imu", &s.imu)] {
        let _ = writeln!(
            out,
            "{name:<12} {:.1} Hz  received {}  gaps {} ({} lost)",
            st.rate_hz, st.received, st.gaps, st.lost
        );
    }
    if let Some(a) = &s.last_attitude {
        let _ = writeln!(
            out,
            "last         seq {}  roll {:.2}°  pitch {:.2}°  yaw {:.2}°",
            a.seq, a.rpy_deg[0], a.rpy_deg[1], a.rpy_deg[2]
        );
    }
    let _ = writeln!(
        out,
        "{:<12} {:>7} {:>10} {:>10} {:>6} {:>8} {:>12} {:>12} {:>12} {:>6}",
        "process", "pid", "rate", "out", "gaps", "lost", "latency p50", "p99", "max", "age"
    );
    for p in &s.processes {
        let c = &p.counters;
        let get = |k: &str| c.get(k).copied().unwrap_or(0);
        let _ = writeln!(
            out,
            "{:<12} {:>7} {:>10} {:>10} {:>6} {:>8} {:>12} {:>12} {:>12} {:>5.1}s{}",
            p.name,
            p.pid,
            p.rate_hz
                .map(|r| format!("{r:.1} Hz"))
                .unwrap_or_else(|| "-".into()),
            get("samples_out"),
            get("gaps"),
            get("lost_samples"),
            us(c.get("latency_p50_ns")),
            us(c.get("latency_p99_ns")),
            us(c.get("latency_max_ns")),
            p.age_s,
            if p.final_report { " (stopped)" } else { "" }
        );
    }
    out
}

/// `status --remote` without a vehicle: one line per vehicle seen.
pub fn render_list(all: &[VehicleStatus]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<20} {:<20} {:>12} {:>8} {:>8}  link",
        "vehicle", "host", "attitude", "gaps", "dropped"
    );
    for s in all {
        let _ = writeln!(
            out,
            "{:<20} {:<20} {:>9.1} Hz {:>8} {:>8}  {}",
            s.vehicle,
            s.host,
            s.attitude.rate_hz,
            s.attitude.gaps,
            s.dropped,
            if s.zenoh_connected {
                "connected"
            } else {
                "not connected"
            }
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_rate_comes_from_its_last_two_reports() {
        let mut book = StatusBook::new(VehicleStatus::default(), 0);
        let mut h = Health::new(ProcessRole::Fuser);
        h.t_host_ns = 1_000_000_000;
        h.samples_out = 1000;
        book.health(&h, 1);
        h.t_host_ns = 3_000_000_000;
        h.samples_out = 3000;
        book.health(&h, 2);
        let s = book.snapshot(2_000_000_000);
        assert_eq!(s.processes.len(), 1);
        assert_eq!(s.processes[0].name, "fuser");
        assert_eq!(s.processes[0].rate_hz, Some(1000.0));
        let text = render(&s);
        assert!(text.contains("1000.0 Hz"), "{text}");
    }

    #[test]
    fn a_status_survives_its_json() {
        let mut s = VehicleStatus {
            vehicle: "v".into(),
            ..VehicleStatus::default()
        };
        s.rates.insert("attitude".into(), "50 Hz".into());
        let back: VehicleStatus =
            serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }
}
