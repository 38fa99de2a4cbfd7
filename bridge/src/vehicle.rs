//! The bridge service on the vehicle: the pipeline's iceoryx2 topics out to Foxglove and Zenoh.
//!
//! Two threads and a queue between them. The IPC thread (this process's main thread) takes
//! every sample, attitude and health report off the shared memory on a short tick and pushes
//! it into a [`DropOldest`] queue: it never waits for the network, so the bridge never slows
//! the pipeline. Live, its subscriptions are iceoryx2's live ones (a subscriber that falls
//! behind loses the oldest, and the publisher never waits); as fast as possible, the tick is
//! short enough that the publishers never find its queue full. The sender thread encodes and
//! sends. What is lost on the way is counted: jumps in `seq` at the input (gaps, lost
//! samples) and messages the queue dropped (overruns), in the bridge's own health report on
//! `/diagnostics`, which goes over Zenoh with the others.
//!
//! Zenoh is opened in a third thread, as a client may wait for its router: until it is open
//! the queue keeps the latest messages. Zenoh reconnects by itself (see [`crate::zenoh_link`]).

use crate::config::{BridgeConfig, Rate};
use crate::foxglove_out::FoxgloveOut;
use crate::keys;
use crate::queue::DropOldest;
use crate::ratelimit::RateLimiter;
use crate::status::{StatusBook, StreamStatus, VehicleStatus};
use crate::zenoh_link::{self, ConnectWait, LinkError};
use crate::Error;
use recording::cdr;
use recording::Channel;
use shared::ipc::{stop_requested, Inbox, Pipeline, Topic};
use shared::latency::LatencyWindow;
use shared::seq::SeqTracker;
use shared::time::monotonic_ns;
use shared::{Attitude, CommonConfig, FlowMode, Health, ImuSample, ProcessRole, SessionInfo};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;
use tracing::{info, warn};
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Queryable;
use zenoh::{Session, Wait};

/// How often the IPC thread takes messages off the shared memory when live. Each subscriber
/// queue holds two seconds at 2 kHz, so nothing is lost to the tick.
pub const LIVE_TICK: Duration = Duration::from_millis(10);
/// The tick as fast as possible, where publishers wait for a full subscriber queue.
pub const FAST_TICK: Duration = Duration::from_millis(1);
/// Period of the bridge's own health reports.
pub const HEALTH_PERIOD: Duration = Duration::from_secs(1);
/// How long the sender holds its queue at start for Zenoh to open (then it goes on without).
pub const ZENOH_STARTUP_WAIT: Duration = Duration::from_secs(2);

/// One message on its way from the shared memory to the network.
#[derive(Debug, Clone, Copy)]
enum Item {
    Imu(ImuSample),
    Attitude(Attitude),
    Health(Health),
}

/// Counters both threads update.
#[derive(Debug, Default)]
struct Counters {
    taken: AtomicU64,
    zenoh_sent: AtomicU64,
    zenoh_errors: AtomicU64,
    zenoh_connected: AtomicBool,
    zenoh_reconnects: AtomicU64,
    encode_errors: AtomicU64,
}

/// What both threads and Zenoh's query callbacks share.
struct Shared {
    counters: Counters,
    status: Mutex<StatusBook>,
    sessions: Mutex<Vec<SessionRecord>>,
    latency: Mutex<LatencyWindow>,
    queue: DropOldest<Item>,
}

impl Shared {
    fn status_json(&self) -> String {
        let now = monotonic_ns();
        let mut s = lock(&self.status).snapshot(now);
        let c = &self.counters;
        s.dropped = self.queue.dropped();
        s.zenoh_sent = c.zenoh_sent.load(Ordering::Relaxed);
        s.zenoh_connected = c.zenoh_connected.load(Ordering::Relaxed);
        s.zenoh_reconnects = c.zenoh_reconnects.load(Ordering::Relaxed);
        s.session_records = lock(&self.sessions).len() as u64;
        serde_json::to_string(&s).unwrap_or_else(|_| "{}".to_owned())
    }
}

/// A pipeline process's session record (how it was set up), as the bridge passes it on.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SessionRecord {
    /// The process's role number ([`ProcessRole`]).
    pub role: u32,
    /// Its JSON text.
    pub text: String,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What the bridge did, for its exit message.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BridgeReport {
    /// Messages taken off the shared memory.
    pub taken: u64,
    /// Messages the queue dropped.
    pub dropped: u64,
    /// Messages sent over Zenoh.
    pub zenoh_sent: u64,
    /// Attitude `seq` jumps at the input.
    pub attitude_gaps: u64,
}

/// The Zenoh side, once open.
struct ZenohOut {
    session: Session,
    publishers: BTreeMap<Channel, Publisher<'static>>,
    _queryables: Vec<Queryable<()>>,
}

fn open_zenoh(
    cfg: &BridgeConfig,
    vehicle: &str,
    shared: &Arc<Shared>,
) -> Result<ZenohOut, LinkError> {
    let config = zenoh_link::zenoh_config(&cfg.zenoh, None, ConnectWait::Forever)?;
    let session = zenoh_link::open(config)?;
    let declare_err = |what: String| move |source| LinkError { what, source };
    let mut publishers = BTreeMap::new();
    for channel in Channel::ALL {
        let key = keys::topic_key(vehicle, channel);
        let priority = match channel {
            Channel::Attitude | Channel::AttitudePose | Channel::AttitudeDetail => {
                Priority::DataHigh
            }
            _ => Priority::Data,
        };
        // Drop, never block: a radio link that cannot keep up loses messages (counted by the
        // receiver from the link sequence numbers), it never holds the bridge up.
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .priority(priority)
            .wait()
            .map_err(declare_err(format!(
                "cannot declare the Zenoh publisher {key}"
            )))?;
        publishers.insert(channel, publisher);
    }
    let status_key = keys::status_key(vehicle);
    let for_status = Arc::clone(shared);
    let reply_key = status_key.clone();
    let status = session
        .declare_queryable(status_key.clone())
        .callback(move |query| {
            let _ = query
                .reply(reply_key.clone(), for_status.status_json())
                .wait();
        })
        .wait()
        .map_err(declare_err(format!(
            "cannot declare the Zenoh queryable {status_key}"
        )))?;
    let session_key = keys::session_key(vehicle);
    let for_sessions = Arc::clone(shared);
    let reply_key = session_key.clone();
    let sessions = session
        .declare_queryable(session_key.clone())
        .callback(move |query| {
            let records = lock(&for_sessions.sessions).clone();
            let json = serde_json::to_string(&records).unwrap_or_else(|_| "[]".to_owned());
            let _ = query.reply(reply_key.clone(), json).wait();
        })
        .wait()
        .map_err(declare_err(format!(
            "cannot declare the Zenoh queryable {session_key}"
        )))?;
    Ok(ZenohOut {
        session,
        publishers,
        _queryables: vec![status, sessions],
    })
}

/// The sender thread's state.
struct Sender {
    shared: Arc<Shared>,
    foxglove: Option<FoxgloveOut>,
    zenoh: Arc<OnceLock<ZenohOut>>,
    attitude_limit: RateLimiter,
    imu_limit: RateLimiter,
    diagnostics_rate: Rate,
    diagnostics_limits: BTreeMap<(u32, u32), RateLimiter>,
    link_seq: [u64; 3],
    previous_health: BTreeMap<(u32, u32), Health>,
    hardware_id: String,
    last_link_check_ns: u64,
    zenoh_enabled: bool,
    /// The realtime stamps of the latest samples by `seq` (a ring): an attitude, which follows
    /// its sample, is stamped with its sample's measurement time.
    measured: Box<[(u64, u64)]>,
}

/// How many samples back an attitude finds its sample's stamp (as the recorder's).
const MEASURED_RING: usize = 1024;

const ATTITUDE_GROUP: usize = 0;
const IMU_GROUP: usize = 1;
const DIAGNOSTICS_GROUP: usize = 2;

impl Sender {
    fn put(&self, z: &ZenohOut, channel: Channel, bytes: Vec<u8>, link_seq: u64) {
        let Some(publisher) = z.publishers.get(&channel) else {
            return;
        };
        let attachment = ZBytes::from(keys::link_seq_attachment(link_seq).to_vec());
        let c = &self.shared.counters;
        match publisher.put(bytes).attachment(attachment).wait() {
            Ok(()) => c.zenoh_sent.fetch_add(1, Ordering::Relaxed),
            Err(_) => c.zenoh_errors.fetch_add(1, Ordering::Relaxed),
        };
    }

    fn encode_failed(&self, what: &str, e: &cdr::CdrError) {
        if self
            .shared
            .counters
            .encode_errors
            .fetch_add(1, Ordering::Relaxed)
            == 0
        {
            warn!("cannot encode {what}: {e} (counting further failures silently)");
        }
    }

    fn fox_wants(&self, channels: &[Channel]) -> bool {
        self.foxglove
            .as_ref()
            .is_some_and(|f| channels.iter().any(|&c| f.wants(c)))
    }

    /// The stamp of the standard ROS messages of sample `s` (what a ROS 2 user's other topics
    /// use, as the recorder's): its measurement time on the host's realtime clock, moved from
    /// the monotonic one by their difference now; device time for a sample without one.
    /// Noted for its attitude.
    fn sample_stamp_ns(&mut self, s: &ImuSample) -> u64 {
        let stamp = cdr::measured_realtime_ns(s, shared::time::realtime_minus_monotonic_ns());
        if let (Some(stamp), Some(slot)) =
            (stamp, self.measured.get_mut(s.seq as usize % MEASURED_RING))
        {
            *slot = (s.seq, stamp);
        }
        stamp.unwrap_or(s.t_device_ns)
    }

    /// The stamp of attitude `a`'s standard ROS messages: its sample's when that was seen
    /// lately (a sample dropped on the way leaves device time).
    fn attitude_stamp_ns(&self, a: &Attitude) -> u64 {
        match self.measured.get(a.seq as usize % MEASURED_RING) {
            Some(&(seq, stamp)) if seq == a.seq => stamp,
            _ => a.t_device_ns,
        }
    }

    fn send_attitude(&mut self, a: &Attitude) {
        const CHANNELS: [Channel; 4] = [
            Channel::Attitude,
            Channel::AttitudePose,
            Channel::AttitudeEstimate,
            Channel::AttitudeDetail,
        ];
        let zenoh = self
            .zenoh
            .get()
            .filter(|_| self.attitude_limit.admit(a.t_device_ns));
        if zenoh.is_none() && !self.fox_wants(&CHANNELS) {
            return;
        }
        let msgs = match cdr::encode_attitude_at(a, self.attitude_stamp_ns(a)) {
            Ok(m) => m,
            Err(e) => return self.encode_failed("an attitude", &e),
        };
        if let Some(f) = &self.foxglove {
            f.log(Channel::Attitude, &msgs.quaternion);
            f.log(Channel::AttitudePose, &msgs.pose);
            f.log(Channel::AttitudeEstimate, &msgs.estimate);
            f.log(Channel::AttitudeDetail, &msgs.detail);
        }
        if let Some(z) = zenoh {
            let seq = self.link_seq[ATTITUDE_GROUP];
            self.link_seq[ATTITUDE_GROUP] += 1;
            self.put(z, Channel::Attitude, msgs.quaternion, seq);
            self.put(z, Channel::AttitudePose, msgs.pose, seq);
            self.put(z, Channel::AttitudeDetail, msgs.detail, seq);
            lock(&self.shared.latency).record(monotonic_ns().saturating_sub(a.t_host_publish_ns));
        }
    }

    fn send_imu(&mut self, s: &ImuSample) {
        const CHANNELS: [Channel; 4] = [
            Channel::ImuData,
            Channel::ImuSample,
            Channel::ImuReference,
            Channel::ImuMag,
        ];
        // Every sample, sent or not, so that its attitude finds its stamp.
        let stamp = self.sample_stamp_ns(s);
        let zenoh = self
            .zenoh
            .get()
            .filter(|_| self.imu_limit.admit(s.t_device_ns));
        if zenoh.is_none() && !self.fox_wants(&CHANNELS) {
            return;
        }
        let msgs = match cdr::encode_imu_at(s, stamp) {
            Ok(m) => m,
            Err(e) => return self.encode_failed("a sample", &e),
        };
        if let Some(f) = &self.foxglove {
            f.log(Channel::ImuData, &msgs.imu);
            f.log(Channel::ImuSample, &msgs.sample);
            if let Some(r) = &msgs.reference {
                f.log(Channel::ImuReference, r);
            }
            if let Some(m) = &msgs.mag {
                f.log(Channel::ImuMag, m);
            }
        }
        if let Some(z) = zenoh {
            let seq = self.link_seq[IMU_GROUP];
            self.link_seq[IMU_GROUP] += 1;
            self.put(z, Channel::ImuData, msgs.imu, seq);
            self.put(z, Channel::ImuSample, msgs.sample, seq);
            if let Some(r) = msgs.reference {
                self.put(z, Channel::ImuReference, r, seq);
            }
            if let Some(m) = msgs.mag {
                self.put(z, Channel::ImuMag, m, seq);
            }
        }
    }

    fn send_health(&mut self, h: &Health) {
        let key = (h.role, h.pid);
        let rate = self.diagnostics_rate;
        let admitted = self
            .diagnostics_limits
            .entry(key)
            .or_insert_with(|| RateLimiter::new(rate.period_ns()))
            // The last report of a stopping process always goes.
            .admit(h.t_host_ns)
            || h.final_report != 0;
        let zenoh = self.zenoh.get().filter(|_| admitted);
        if zenoh.is_some() || self.fox_wants(&[Channel::Diagnostics]) {
            match cdr::encode_health(h, self.previous_health.get(&key), &self.hardware_id) {
                Ok(bytes) => {
                    if let Some(f) = &self.foxglove {
                        f.log(Channel::Diagnostics, &bytes);
                    }
                    if let Some(z) = zenoh {
                        let seq = self.link_seq[DIAGNOSTICS_GROUP];
                        self.link_seq[DIAGNOSTICS_GROUP] += 1;
                        self.put(z, Channel::Diagnostics, bytes, seq);
                    }
                }
                Err(e) => self.encode_failed("a health report", &e),
            }
        }
        self.previous_health.insert(key, *h);
    }

    fn check_link(&mut self, now_ns: u64) {
        if now_ns.saturating_sub(self.last_link_check_ns) < 500_000_000 {
            return;
        }
        self.last_link_check_ns = now_ns;
        let Some(z) = self.zenoh.get() else {
            return;
        };
        let connected = zenoh_link::is_connected(&z.session);
        let c = &self.shared.counters;
        let was = c.zenoh_connected.swap(connected, Ordering::Relaxed);
        if connected && !was {
            if c.zenoh_reconnects.load(Ordering::Relaxed) > 0
                || c.zenoh_sent.load(Ordering::Relaxed) > 0
            {
                info!("Zenoh link is back");
            } else {
                info!("Zenoh connected");
            }
            // The first connection is not a reconnect.
            if c.zenoh_sent.load(Ordering::Relaxed) > 0 {
                c.zenoh_reconnects.fetch_add(1, Ordering::Relaxed);
            }
        } else if was && !connected {
            warn!("Zenoh link lost: reconnecting");
        }
    }

    fn run(mut self) {
        // A client waits for its router: hold the queue (it keeps the latest messages) a little
        // while, so a link that comes up with the pipeline gets it from the first sample.
        let started = monotonic_ns();
        while self.zenoh_enabled
            && self.zenoh.get().is_none()
            && monotonic_ns().saturating_sub(started) < ZENOH_STARTUP_WAIT.as_nanos() as u64
        {
            std::thread::sleep(Duration::from_millis(5));
        }
        loop {
            let batch = self.shared.queue.pop_all(Duration::from_millis(100));
            let now = monotonic_ns();
            self.check_link(now);
            let Some(batch) = batch else {
                break;
            };
            for item in &batch {
                match item {
                    Item::Attitude(a) => self.send_attitude(a),
                    Item::Imu(s) => self.send_imu(s),
                    Item::Health(h) => self.send_health(h),
                }
            }
            lock(&self.shared.status).update_rates(now);
        }
    }
}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(common: &CommonConfig, cfg: &BridgeConfig) -> Result<BridgeReport, Error> {
    common.validate()?;
    cfg.validate(common)?;
    // Before any thread starts: the threads started from here on inherit it.
    lower_priority(cfg.nice);
    let vehicle = cfg.vehicle_name(common);
    let host = shared::host::hostname();
    let foxglove = if cfg.foxglove.enabled {
        let f = FoxgloveOut::start(&cfg.foxglove, &vehicle)?;
        info!(
            port = f.port(),
            "Foxglove WebSocket server listening on {}", cfg.foxglove.listen
        );
        Some(f)
    } else {
        None
    };
    let foxglove_url = foxglove.as_ref().map(|f| {
        let host_part = cfg.foxglove.listen.rsplit_once(':').map_or("", |(h, _)| h);
        format!("ws://{host_part}:{}", f.port())
    });
    let rates = &cfg.zenoh.rates;
    let base = VehicleStatus {
        vehicle: vehicle.clone(),
        prefix: common.prefix.clone(),
        host: host.clone(),
        bridge_version: env!("CARGO_PKG_VERSION").to_owned(),
        rates: [
            ("attitude", rates.attitude),
            ("imu", rates.imu),
            ("diagnostics", rates.diagnostics),
        ]
        .into_iter()
        .map(|(k, r)| (k.to_owned(), r.to_string()))
        .collect(),
        foxglove: foxglove_url,
        ..VehicleStatus::default()
    };
    let shared = Arc::new(Shared {
        counters: Counters::default(),
        status: Mutex::new(StatusBook::new(base, monotonic_ns())),
        sessions: Mutex::new(Vec::new()),
        latency: Mutex::new(LatencyWindow::new()),
        queue: DropOldest::new(cfg.queue_size),
    });

    let zenoh: Arc<OnceLock<ZenohOut>> = Arc::new(OnceLock::new());
    if cfg.zenoh.enabled {
        let (cfg, vehicle, shared, slot) = (
            cfg.clone(),
            vehicle.clone(),
            Arc::clone(&shared),
            Arc::clone(&zenoh),
        );
        std::thread::Builder::new()
            .name("zenoh-open".into())
            .spawn(move || match open_zenoh(&cfg, &vehicle, &shared) {
                Ok(z) => {
                    info!(vehicle, "publishing on Zenoh under attitude/{vehicle}/…");
                    let _ = slot.set(z);
                }
                Err(e) => {
                    tracing::error!("Zenoh is not available, the bridge goes on without it: {e}")
                }
            })
            .map_err(|e| Error::Other(format!("cannot start the Zenoh thread: {e}")))?;
    }

    let sender = Sender {
        shared: Arc::clone(&shared),
        foxglove,
        zenoh: Arc::clone(&zenoh),
        attitude_limit: RateLimiter::new(rates.attitude.period_ns()),
        measured: vec![(u64::MAX, 0); MEASURED_RING].into_boxed_slice(),
        imu_limit: RateLimiter::new(rates.imu.period_ns()),
        diagnostics_rate: rates.diagnostics,
        diagnostics_limits: BTreeMap::new(),
        link_seq: [0; 3],
        previous_health: BTreeMap::new(),
        hardware_id: host,
        last_link_check_ns: 0,
        zenoh_enabled: cfg.zenoh.enabled,
    };
    let sender = std::thread::Builder::new()
        .name("bridge-send".into())
        .spawn(move || sender.run())
        .map_err(|e| Error::Other(format!("cannot start the sender thread: {e}")))?;

    let outcome = ipc_loop(common, &shared);
    shared.queue.close();
    let _ = sender.join();
    if let Some(z) = zenoh.get() {
        // Closing sends what Zenoh still holds before the link goes.
        let _ = z.session.close().wait();
    }
    let c = &shared.counters;
    let mut report = outcome?;
    report.taken = c.taken.load(Ordering::Relaxed);
    report.dropped = shared.queue.dropped();
    report.zenoh_sent = c.zenoh_sent.load(Ordering::Relaxed);
    info!(
        taken = report.taken,
        dropped = report.dropped,
        zenoh_sent = report.zenoh_sent,
        "bridge stopped"
    );
    Ok(report)
}

struct Inboxes {
    imu: Inbox<ImuSample>,
    attitude: Inbox<Attitude>,
    health: Inbox<Health>,
    session: Inbox<SessionInfo>,
}

struct IpcSide<'a> {
    shared: &'a Shared,
    imu_seq: SeqTracker,
    attitude_seq: SeqTracker,
    /// The attitudes of one drain, held until the samples are drained after them (reused).
    attitudes: Vec<Attitude>,
}

impl IpcSide<'_> {
    fn drain(&mut self, inboxes: &Inboxes) -> Result<(), Error> {
        let ipc = |what: &'static str| move |source| Error::Ipc { what, source };
        let shared = self.shared;
        let mut taken = 0u64;
        {
            let mut book = lock(&shared.status);
            inboxes
                .session
                .drain(|s| {
                    let record = SessionRecord {
                        role: s.role,
                        text: s.text().to_owned(),
                    };
                    let mut sessions = lock(&shared.sessions);
                    if !sessions.contains(&record) {
                        sessions.push(record);
                    }
                })
                .map_err(ipc("receive session records"))?;
            // Attitudes first, samples second, queued samples first: a sample is published
            // before its attitude, so every attitude taken here has its sample taken after it
            // (the other way round, a sample published between the two drains would follow
            // its attitude, which would find no measurement time for its stamp).
            let attitude_seq = &mut self.attitude_seq;
            let attitudes = &mut self.attitudes;
            attitudes.clear();
            inboxes
                .attitude
                .drain(|a| {
                    attitude_seq.observe(a.seq);
                    attitudes.push(*a);
                })
                .map_err(ipc("receive attitudes"))?;
            let imu_seq = &mut self.imu_seq;
            inboxes
                .imu
                .drain(|s| {
                    imu_seq.observe(s.seq);
                    shared.queue.push(Item::Imu(*s));
                    taken += 1;
                })
                .map_err(ipc("receive samples"))?;
            let last = self.attitudes.last().copied();
            for a in &self.attitudes {
                shared.queue.push(Item::Attitude(*a));
                taken += 1;
            }
            if let Some(a) = &last {
                book.attitude(a);
            }
            let now = monotonic_ns();
            inboxes
                .health
                .drain(|h| {
                    book.health(h, now);
                    shared.queue.push(Item::Health(*h));
                    taken += 1;
                })
                .map_err(ipc("receive health"))?;
            book.base.attitude = stream(&self.attitude_seq, book.base.attitude.rate_hz);
            book.base.imu = stream(&self.imu_seq, book.base.imu.rate_hz);
        }
        shared.counters.taken.fetch_add(taken, Ordering::Relaxed);
        Ok(())
    }

    fn health(&self, final_report: bool) -> Health {
        let c = &self.shared.counters;
        let lat = lock(&self.shared.latency).take_summary();
        let mut h = Health::new(ProcessRole::Bridge);
        h.t_host_ns = monotonic_ns();
        h.samples_in = c.taken.load(Ordering::Relaxed);
        h.samples_out = c.zenoh_sent.load(Ordering::Relaxed);
        h.gaps = self.attitude_seq.gaps();
        h.lost_samples = self.attitude_seq.lost();
        h.overruns = self.shared.queue.dropped();
        h.reconnects = c.zenoh_reconnects.load(Ordering::Relaxed);
        h.rejected =
            c.encode_errors.load(Ordering::Relaxed) + c.zenoh_errors.load(Ordering::Relaxed);
        h.latency_p50_ns = lat.p50_ns;
        h.latency_p99_ns = lat.p99_ns;
        h.latency_max_ns = lat.max_ns;
        h.final_report = u32::from(final_report);
        h
    }
}

fn stream(seq: &SeqTracker, rate_hz: f64) -> StreamStatus {
    StreamStatus {
        rate_hz,
        received: seq.received(),
        gaps: seq.gaps(),
        lost: seq.lost(),
    }
}

fn ipc_loop(common: &CommonConfig, shared: &Shared) -> Result<BridgeReport, Error> {
    let ipc = |what: &'static str| move |source| Error::Ipc { what, source };
    let pipeline = Pipeline::open(ProcessRole::Bridge, common).map_err(ipc("open the node"))?;
    // Polled subscribers: a wake-up per message would cost the fuser a syscall per attitude.
    let inboxes = Inboxes {
        session: pipeline
            .polled_subscriber::<SessionInfo>(Topic::Session)
            .map_err(ipc("subscribe to session records"))?,
        health: pipeline
            .polled_subscriber::<Health>(Topic::Health)
            .map_err(ipc("subscribe to health"))?,
        imu: pipeline
            .polled_subscriber::<ImuSample>(Topic::Imu)
            .map_err(ipc("subscribe to samples"))?,
        attitude: pipeline
            .polled_subscriber::<Attitude>(Topic::Attitude)
            .map_err(ipc("subscribe to attitudes"))?,
    };
    let health_out = pipeline
        .publisher::<Health>(Topic::Health)
        .map_err(ipc("publish health"))?;
    info!(prefix = %common.prefix, "bridge subscribed to the pipeline");
    let tick = match common.flow {
        FlowMode::Live => LIVE_TICK,
        FlowMode::AsFastAsPossible => FAST_TICK,
    };
    let mut side = IpcSide {
        shared,
        imu_seq: SeqTracker::default(),
        attitudes: Vec::new(),
        attitude_seq: SeqTracker::default(),
    };
    let mut last_health = monotonic_ns();
    while !stop_requested(pipeline.node(), tick) {
        side.drain(&inboxes)?;
        if monotonic_ns().saturating_sub(last_health) >= HEALTH_PERIOD.as_nanos() as u64 {
            last_health = monotonic_ns();
            // Advisory: a failed publish must not stop the bridge.
            if let Err(e) = health_out.publish(side.health(false)) {
                warn!("cannot publish the bridge's health: {e}");
            }
        }
    }
    side.drain(&inboxes)?;
    let last = side.health(true);
    let _ = health_out.publish(last);
    // Our own last report goes out too, though our subscriber may not see it again.
    shared.queue.push(Item::Health(last));
    Ok(BridgeReport {
        attitude_gaps: side.attitude_seq.gaps(),
        ..BridgeReport::default()
    })
}

/// Makes this thread, and the threads it starts from now on (they inherit it), `nice` steps
/// less favoured by the scheduler (never more favoured than it already is): the bridge must
/// not take the CPU from the fuser when both want it.
fn lower_priority(nice: i32) {
    if nice == 0 {
        return;
    }
    // SAFETY: getpriority/setpriority only read and change this thread's scheduling weight (on
    // Linux `who = 0` is the calling thread). A failed getpriority returns -1, below any
    // `nice` asked for, so it cannot make the bridge more favoured.
    let result = unsafe {
        let current = libc::getpriority(libc::PRIO_PROCESS, 0);
        libc::setpriority(libc::PRIO_PROCESS, 0, current.max(nice))
    };
    if result != 0 {
        warn!(
            nice,
            "cannot lower the bridge's priority: {}",
            std::io::Error::last_os_error()
        );
    }
}

#[cfg(test)]
mod priority_tests {
    use super::lower_priority;

    fn nice_of_this_thread() -> i32 {
        // SAFETY: reads this thread's nice value.
        unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
    }

    #[test]
    fn the_bridge_lowers_its_priority_and_never_raises_it() {
        // In a thread of its own: the nice value is per thread and inherited by new threads.
        std::thread::spawn(|| {
            lower_priority(10);
            assert_eq!(nice_of_this_thread(), 10);
            assert_eq!(std::thread::spawn(nice_of_this_thread).join().unwrap(), 10);
            lower_priority(5);
            assert_eq!(nice_of_this_thread(), 10, "never more favoured than before");
            lower_priority(0);
            assert_eq!(nice_of_this_thread(), 10);
        })
        .join()
        .unwrap();
    }
}
