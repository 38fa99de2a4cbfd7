//! The ground side: `attitude logger --source zenoh --vehicle NAME -o flight.mcap` records a
//! remote vehicle into the same MCAP format as the vehicle's own logger, through the same
//! writer ([`recording::Recorder`]), so `eval`, `plot`, `export` (and, at `full` rates,
//! `verify`) work on it.
//!
//! It subscribes to the full-fidelity topics of one vehicle (`attitude/NAME/imu/sample`,
//! `attitude/NAME/attitude/detail`, `attitude/NAME/diagnostics`) and writes every channel from
//! them, as the vehicle does. Zenoh's receive callbacks only push into a [`DropOldest`] queue,
//! so a slow disk never holds the link (and the vehicle, whose publishers drop rather than
//! wait, is never held either).
//!
//! Outages: every message carries the bridge's link sequence number (see [`crate::keys`]);
//! a jump in it is a gap, counted with the messages it lost, per topic group. With the rates
//! at `full` the recorded `seq`s show the same gap. The `session` metadata record says the
//! recording was received over Zenoh, from which vehicle and endpoints, with the rate limits
//! that applied (asked of the vehicle's bridge); the `zenoh` record, written at the end,
//! holds the counts.

use crate::config::{ZenohConfig, ZenohMode};
use crate::keys;
use crate::queue::DropOldest;
use crate::status::VehicleStatus;
use crate::vehicle::{hostname, SessionRecord};
use crate::zenoh_link::{self, ConnectWait};
use crate::Error;
use recording::cdr;
use recording::{Recorder, RecorderOptions};
use shared::seq::SeqTracker;
use shared::time::{monotonic_ns, realtime_ns};
use shared::{ProcessRole, SessionInfo};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;
use tracing::{info, warn};
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// Messages the ground logger holds between Zenoh and the disk.
pub const QUEUE_SIZE: usize = 65_536;

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundOptions {
    /// The vehicle.
    pub vehicle: String,
    /// The MCAP file.
    pub output: PathBuf,
    /// How to reach it.
    pub zenoh: ZenohConfig,
    /// Client or peer (default: the configuration's, else client).
    pub mode: Option<ZenohMode>,
    /// Stop after this long (default: at SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    /// Replace an existing file.
    pub overwrite: bool,
}

/// Which stream a message belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Group {
    Attitude,
    Imu,
    Diagnostics,
}

impl Group {
    const ALL: [Group; 3] = [Group::Attitude, Group::Imu, Group::Diagnostics];

    fn name(self) -> &'static str {
        match self {
            Group::Attitude => "attitude",
            Group::Imu => "imu",
            Group::Diagnostics => "diagnostics",
        }
    }

    fn channel(self) -> recording::Channel {
        match self {
            Group::Attitude => recording::Channel::AttitudeDetail,
            Group::Imu => recording::Channel::ImuSample,
            Group::Diagnostics => recording::Channel::Diagnostics,
        }
    }
}

#[derive(Debug)]
struct Received {
    group: Group,
    payload: Vec<u8>,
    link_seq: Option<u64>,
    log_time_ns: u64,
}

/// Per-group counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GroupCounts {
    /// Messages received and written.
    pub received: u64,
    /// Jumps in the link sequence number: outages of the link.
    pub link_gaps: u64,
    /// Messages those jumps lost.
    pub link_lost: u64,
    /// Jumps in the samples' own `seq` (at a rate limit, every message is one).
    pub seq_gaps: u64,
    /// Messages that did not decode.
    pub undecodable: u64,
}

/// What the ground logger recorded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundReport {
    /// The file.
    pub output: PathBuf,
    /// Attitudes.
    pub attitude: GroupCounts,
    /// Samples.
    pub imu: GroupCounts,
    /// Health reports.
    pub diagnostics: GroupCounts,
    /// Messages dropped at the ground because the disk was behind.
    pub dropped: u64,
    /// The vehicle's status, if its bridge answered.
    pub vehicle: Option<VehicleStatus>,
}

struct Link {
    _session: Session,
    _subscribers: Vec<Subscriber<()>>,
}

/// What the Zenoh thread learnt from the vehicle's bridge.
#[derive(Debug, Default)]
struct Learnt {
    status: Option<VehicleStatus>,
    sessions: Option<Vec<SessionRecord>>,
}

fn open_link(
    opts: &GroundOptions,
    queue: Arc<DropOldest<Received>>,
    learnt: Arc<Mutex<Learnt>>,
    slot: Arc<OnceLock<Link>>,
) -> Result<(), Error> {
    let mode = opts.mode.or(opts.zenoh.mode).unwrap_or(ZenohMode::Client);
    let config = zenoh_link::zenoh_config(&opts.zenoh, Some(mode), ConnectWait::Forever)?;
    let session = zenoh_link::open(config)?;
    let mut subscribers = Vec::new();
    for group in Group::ALL {
        let key = keys::topic_key(&opts.vehicle, group.channel());
        let queue = Arc::clone(&queue);
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |sample: Sample| {
                queue.push(Received {
                    group,
                    payload: sample.payload().to_bytes().into_owned(),
                    link_seq: sample
                        .attachment()
                        .and_then(|a| keys::link_seq_of(&a.to_bytes())),
                    log_time_ns: realtime_ns(),
                });
            })
            .wait()
            .map_err(|source| zenoh_link::LinkError {
                what: format!("cannot subscribe to {key}"),
                source,
            })?;
        subscribers.push(sub);
    }
    // Tests and scripts wait for this line before they start the vehicle.
    eprintln!(
        "attitude-bridge logger: subscribed to {}/{}/… over Zenoh ({}), recording {}",
        keys::ROOT,
        opts.vehicle,
        mode.name(),
        opts.output.display()
    );
    let status_key = keys::status_key(&opts.vehicle);
    let session_key = keys::session_key(&opts.vehicle);
    let query = |key: &str| -> Option<String> {
        let replies = session
            .get(key)
            .timeout(Duration::from_secs(1))
            .wait()
            .ok()?;
        let reply = replies.recv().ok()?;
        let sample = reply.result().ok()?;
        String::from_utf8(sample.payload().to_bytes().into_owned()).ok()
    };
    // Ask the bridge how it sends until it answers (it may start after us).
    let mut status = None;
    let mut sessions = None;
    for _ in 0..600 {
        if crate::signals::stop_requested() {
            break;
        }
        if status.is_none() {
            status =
                query(&status_key).and_then(|t| serde_json::from_str::<VehicleStatus>(&t).ok());
        }
        if status.is_some() && sessions.is_none() {
            sessions = query(&session_key)
                .and_then(|t| serde_json::from_str::<Vec<SessionRecord>>(&t).ok())
                .filter(|s| !s.is_empty());
        }
        if status.is_some() && sessions.is_some() {
            break;
        }
        {
            let mut l = learnt.lock().unwrap_or_else(|p| p.into_inner());
            if l.status.is_none() {
                l.status.clone_from(&status);
            }
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    {
        let mut l = learnt.lock().unwrap_or_else(|p| p.into_inner());
        l.status = status;
        l.sessions = sessions;
    }
    let _ = slot.set(Link {
        _session: session,
        _subscribers: subscribers,
    });
    Ok(())
}

fn session_metadata(
    opts: &GroundOptions,
    status: Option<&VehicleStatus>,
) -> BTreeMap<String, String> {
    let mode = opts.mode.or(opts.zenoh.mode).unwrap_or(ZenohMode::Client);
    let now = realtime_ns();
    let mut m: BTreeMap<String, String> = [
        ("source", "zenoh".to_owned()),
        ("received_over", "zenoh".to_owned()),
        ("vehicle", opts.vehicle.clone()),
        ("key_expr", format!("{}/{}/**", keys::ROOT, opts.vehicle)),
        ("zenoh_mode", mode.name().to_owned()),
        ("zenoh_connect", opts.zenoh.connect.join(",")),
        ("logger", "attitude-bridge logger".to_owned()),
        ("logger_version", env!("CARGO_PKG_VERSION").to_owned()),
        ("start_time_ns", now.to_string()),
        ("output", opts.output.display().to_string()),
        ("hostname", hostname()),
        ("pid", std::process::id().to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    match status {
        Some(s) => {
            for (group, rate) in &s.rates {
                m.insert(format!("rate_{group}"), rate.clone());
            }
            m.insert("vehicle_host".into(), s.host.clone());
            m.insert("vehicle_prefix".into(), s.prefix.clone());
            m.insert("bridge_version".into(), s.bridge_version.clone());
        }
        None => {
            m.insert(
                "rates".into(),
                "unknown: the vehicle's bridge did not answer".into(),
            );
        }
    }
    m
}

struct Writer {
    rec: Recorder,
    counts: BTreeMap<Group, GroupCounts>,
    link_seq: BTreeMap<Group, SeqTracker>,
    sample_seq: BTreeMap<Group, SeqTracker>,
}

impl Writer {
    fn write(&mut self, m: &Received) -> Result<(), Error> {
        let counts = self.counts.entry(m.group).or_default();
        if let Some(s) = m.link_seq {
            let t = self.link_seq.entry(m.group).or_default();
            t.observe(s);
            counts.link_gaps = t.gaps();
            counts.link_lost = t.lost();
        }
        let seq = match m.group {
            Group::Attitude => cdr::decode_attitude_detail(&m.payload).map(|a| {
                let seq = a.seq;
                (Some(seq), Item::Attitude(a))
            }),
            Group::Imu => cdr::decode_imu_sample(&m.payload).map(|s| (Some(s.seq), Item::Imu(s))),
            Group::Diagnostics => cdr::decode_health(&m.payload).map(|h| (None, Item::Health(h))),
        };
        let (seq, item) = match seq {
            Ok(x) => x,
            Err(e) => {
                if counts.undecodable == 0 {
                    warn!("a {} message does not decode: {e}", m.group.name());
                }
                counts.undecodable += 1;
                return Ok(());
            }
        };
        counts.received += 1;
        if let Some(seq) = seq {
            let t = self.sample_seq.entry(m.group).or_default();
            t.observe(seq);
            counts.seq_gaps = t.gaps();
        }
        match item {
            Item::Attitude(a) => self.rec.write_attitude(&a, m.log_time_ns)?,
            Item::Imu(s) => self.rec.write_imu(&s, m.log_time_ns)?,
            Item::Health(h) => self.rec.write_health(&h, m.log_time_ns)?,
        }
        Ok(())
    }
}

enum Item {
    Attitude(shared::Attitude),
    Imu(shared::ImuSample),
    Health(shared::Health),
}

/// Records until SIGINT/SIGTERM (or `duration`).
pub fn run(opts: &GroundOptions) -> Result<GroundReport, Error> {
    crate::config::validate_vehicle(&opts.vehicle)?;
    crate::signals::install();
    // Every detail that arrives is kept: the link already limits the rate, and the ground side
    // cannot recompute the filter's state between two details (it lacks most samples).
    let plan = recording::ChannelPlan {
        detail_interval_ns: 0,
        ..recording::ChannelPlan::default()
    };
    let options = RecorderOptions {
        overwrite: opts.overwrite,
        hardware_id: opts.vehicle.clone(),
        plan,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(&opts.output, &options)?;
    let queue = Arc::new(DropOldest::new(QUEUE_SIZE));
    let learnt = Arc::new(Mutex::new(Learnt::default()));
    let link: Arc<OnceLock<Link>> = Arc::new(OnceLock::new());
    {
        let (opts, queue, learnt, link) = (
            opts.clone(),
            Arc::clone(&queue),
            Arc::clone(&learnt),
            Arc::clone(&link),
        );
        std::thread::Builder::new()
            .name("zenoh-open".into())
            .spawn(move || {
                if let Err(e) = open_link(&opts, queue, learnt, link) {
                    tracing::error!("{e}");
                    eprintln!("error: {e}");
                    std::process::exit(i32::from(e.exit_code()));
                }
            })
            .map_err(|e| Error::Other(format!("cannot start the Zenoh thread: {e}")))?;
    }
    let mut w = Writer {
        rec,
        counts: BTreeMap::new(),
        link_seq: BTreeMap::new(),
        sample_seq: BTreeMap::new(),
    };
    let started = monotonic_ns();
    let mut session_written = false;
    let mut sessions_written = false;
    let mut last_status = None;
    loop {
        let stop = crate::signals::stop_requested()
            || opts
                .duration
                .is_some_and(|d| monotonic_ns().saturating_sub(started) >= d.as_nanos() as u64);
        let batch = queue.pop_all(if stop {
            Duration::ZERO
        } else {
            Duration::from_millis(100)
        });
        for m in batch.iter().flatten() {
            w.write(m)?;
        }
        {
            let l = learnt.lock().unwrap_or_else(|p| p.into_inner());
            if !session_written && l.status.is_some() {
                w.rec
                    .write_metadata("session", session_metadata(opts, l.status.as_ref()))?;
                last_status.clone_from(&l.status);
                session_written = true;
            }
            if !sessions_written {
                if let Some(records) = &l.sessions {
                    for r in records {
                        let Some(role) = ProcessRole::from_u32(r.role) else {
                            continue;
                        };
                        if let Some(info) = SessionInfo::new(role, &r.text) {
                            w.rec.write_session_info(&info)?;
                        }
                    }
                    sessions_written = true;
                }
            }
        }
        w.rec.flush_if_due(realtime_ns())?;
        if stop {
            break;
        }
    }
    if !session_written {
        w.rec
            .write_metadata("session", session_metadata(opts, None))?;
    }
    let report = GroundReport {
        output: opts.output.clone(),
        attitude: w.counts.get(&Group::Attitude).copied().unwrap_or_default(),
        imu: w.counts.get(&Group::Imu).copied().unwrap_or_default(),
        diagnostics: w
            .counts
            .get(&Group::Diagnostics)
            .copied()
            .unwrap_or_default(),
        dropped: queue.dropped(),
        vehicle: last_status,
    };
    let mut link_record = BTreeMap::new();
    for (name, c) in [
        ("attitude", report.attitude),
        ("imu", report.imu),
        ("diagnostics", report.diagnostics),
    ] {
        link_record.insert(format!("{name}_received"), c.received.to_string());
        link_record.insert(format!("{name}_link_gaps"), c.link_gaps.to_string());
        link_record.insert(format!("{name}_link_lost"), c.link_lost.to_string());
        link_record.insert(format!("{name}_seq_gaps"), c.seq_gaps.to_string());
        link_record.insert(format!("{name}_undecodable"), c.undecodable.to_string());
    }
    link_record.insert("dropped_at_ground".into(), report.dropped.to_string());
    w.rec.write_metadata("zenoh", link_record)?;
    w.rec.finish()?;
    info!(output = %opts.output.display(), "ground recording finished");
    Ok(report)
}

/// The ground logger's closing lines.
pub fn render(r: &GroundReport, vehicle: &str) -> String {
    let mut out = format!(
        "recording    {}  (vehicle {vehicle}, received over Zenoh)\n",
        r.output.display()
    );
    for (name, c) in [
        ("attitude", r.attitude),
        ("imu", r.imu),
        ("diagnostics", r.diagnostics),
    ] {
        out.push_str(&format!(
            "{name:<12} received {}  link gaps {} ({} lost)\n",
            c.received, c.link_gaps, c.link_lost
        ));
    }
    if let Some(s) = &r.vehicle {
        let rates: Vec<String> = s.rates.iter().map(|(k, v)| format!("{k} {v}")).collect();
        out.push_str(&format!("rate limits  {}\n", rates.join(", ")));
    }
    out.push_str(&format!(
        "dropped      {} at the ground (disk behind)\n",
        r.dropped
    ));
    out
}
