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
//! holds the counts. The bridge is asked again while we record (its status every few seconds,
//! its session records when it holds more, both at once when a link sequence number goes
//! back: a new bridge), so a late vehicle, a late process record or a restarted pipeline
//! still gets its records into the file.

use crate::config::{ZenohConfig, ZenohMode};
use crate::keys;
use crate::queue::DropOldest;
use crate::status::VehicleStatus;
use crate::vehicle::SessionRecord;
use crate::zenoh_link::{self, ConnectWait};
use crate::Error;
use recording::cdr;
use recording::{Recorder, RecorderOptions};
use shared::host::hostname;
use shared::seq::{SeqEvent, SeqTracker};
use shared::time::{monotonic_ns, realtime_ns};
use shared::{ProcessRole, SessionInfo};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};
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
    session: Session,
    _subscribers: Vec<Subscriber<()>>,
}

/// What the Zenoh thread learnt from the vehicle's bridge.
#[derive(Debug, Default)]
struct Learnt {
    status: Option<VehicleStatus>,
    sessions: Option<Vec<SessionRecord>>,
    /// Set by the writer when a link sequence number went back: a new bridge (the vehicle's
    /// pipeline restarted, perhaps set up anew), whose status and records are to be asked for.
    bridge_restarted: bool,
}

/// How often the vehicle is asked while it has not answered (it may start after us) and in
/// the first seconds after it did (its processes' records reach its bridge one by one), then
/// how often its status is asked (to see new session records). The status is a few kB: every
/// 5 s is little beside the data, even on a radio link.
const ASK_SOON: Duration = Duration::from_millis(500);
const SETTLING: Duration = Duration::from_secs(10);
const ASK_LATER: Duration = Duration::from_secs(5);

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
    let session = &slot
        .get_or_init(|| Link {
            session,
            _subscribers: subscribers,
        })
        .session;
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
    // Ask the bridge how it sends and how its pipeline was set up, and ask again for as long
    // as we record: the vehicle may start after us, its processes' records may come after its
    // first answer, and a restarted pipeline is a new bridge with new records.
    let mut have: Option<Vec<SessionRecord>> = None;
    let mut answered: Option<Instant> = None;
    let mut last_ask: Option<Instant> = None;
    while !crate::signals::stop_requested() {
        let restarted = {
            let mut l = learnt.lock().unwrap_or_else(|p| p.into_inner());
            std::mem::take(&mut l.bridge_restarted)
        };
        if restarted {
            have = None;
            answered = None;
        }
        let every = if answered.is_some_and(|t| t.elapsed() >= SETTLING) {
            ASK_LATER
        } else {
            ASK_SOON
        };
        if restarted || last_ask.is_none_or(|t| t.elapsed() >= every) {
            last_ask = Some(Instant::now());
            let status =
                query(&status_key).and_then(|t| serde_json::from_str::<VehicleStatus>(&t).ok());
            if let Some(status) = status {
                let known = have.as_ref().map_or(0, |h| h.len() as u64);
                if have.is_none() || status.session_records > known {
                    let records = query(&session_key)
                        .and_then(|t| serde_json::from_str::<Vec<SessionRecord>>(&t).ok())
                        .filter(|s| !s.is_empty());
                    if records.is_some() {
                        have = records;
                    }
                }
                if have.is_some() && answered.is_none() {
                    answered = Some(Instant::now());
                }
                let mut l = learnt.lock().unwrap_or_else(|p| p.into_inner());
                l.status = Some(status);
                l.sessions.clone_from(&have);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// Whether two answers of the vehicle's bridge describe the same set-up (what goes into the
/// `session` record).
fn same_setup(a: &VehicleStatus, b: &VehicleStatus) -> bool {
    (&a.rates, &a.host, &a.prefix, &a.bridge_version)
        == (&b.rates, &b.host, &b.prefix, &b.bridge_version)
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
    /// A link sequence number went back since the Zenoh thread was last told.
    bridge_restarted: bool,
}

impl Writer {
    fn write(&mut self, m: &Received) -> Result<(), Error> {
        let counts = self.counts.entry(m.group).or_default();
        if let Some(s) = m.link_seq {
            let t = self.link_seq.entry(m.group).or_default();
            // One publisher's messages arrive in order: a number that goes back is a new
            // bridge, numbering from 0 again.
            if t.observe(s) == SeqEvent::OutOfOrder {
                self.bridge_restarted = true;
            }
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
        bridge_restarted: false,
    };
    let started = monotonic_ns();
    // The vehicle's status as last written in a `session` record, and the records written:
    // each is written once, a new one (a restarted, reconfigured pipeline) when it comes, so
    // the file's last `session`, `imu-reader` and `fuser` records are the latest pipeline's.
    let mut session_written: Option<VehicleStatus> = None;
    let mut records_written: Vec<SessionRecord> = Vec::new();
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
            let mut l = learnt.lock().unwrap_or_else(|p| p.into_inner());
            if std::mem::take(&mut w.bridge_restarted) {
                l.bridge_restarted = true;
            }
            if let Some(status) = &l.status {
                if session_written
                    .as_ref()
                    .is_none_or(|s| !same_setup(s, status))
                {
                    w.rec
                        .write_metadata("session", session_metadata(opts, Some(status)))?;
                    session_written = Some(status.clone());
                }
                last_status = Some(status.clone());
            }
            for r in l.sessions.iter().flatten() {
                if records_written.contains(r) {
                    continue;
                }
                records_written.push(r.clone());
                let Some(role) = ProcessRole::from_u32(r.role) else {
                    continue;
                };
                if let Some(info) = SessionInfo::new(role, &r.text) {
                    w.rec.write_session_info(&info)?;
                }
            }
        }
        w.rec.flush_if_due(realtime_ns())?;
        if stop {
            break;
        }
    }
    if session_written.is_none() {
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
