//! An MTi emulator on a pseudo-terminal: the device end of a pty pair, behind a stable symlink.
//!
//! It answers configuration messages as a real device does (acks, identity, Configuration,
//! Error 0x42 for what it does not support), streams MTData2 in any of the four number formats
//! at the configured rate (or legacy MTData when it plays a first-generation device), and
//! injects faults on request: garbage bytes, bad checksums, a truncated frame, a hang-up. On a
//! hang-up the symlink disappears and, after a while, points to a fresh pty, like a USB device
//! re-enumerating under the same name. The device's clock and PacketCounter keep running while
//! the link is down, so the messages it generated meanwhile are lost as they would be on a real
//! cable.
//!
//! The parts: [`Device`] (the device model, stepped by the device time it is given, so it
//! can be tested without a pty or a clock), the pty (`pty.rs`), [`Fault`] (the
//! fault-injection API), and here the [`Emulator`]: a thread that runs the device on the pty
//! in real time.
//!
//! Every generated message is logged ([`Emulator::sent`]) with the values it carried and
//! whether it reached the pty, so a test can compare a recording against exactly what was sent.
//!
//! ```
//! use imu_reader::mti::emulator::{Emulator, EmulatorConfig};
//! use imu_reader::mti::{MtiConfig, MtiSource};
//! use imu_reader::source::{Next, Source};
//! let emu = Emulator::start(EmulatorConfig::default())?;
//! let cfg = MtiConfig { port: emu.port().display().to_string(), ..MtiConfig::default() };
//! let mut source = MtiSource::open(&cfg)?;
//! let first = loop {
//!     if let Next::Sample { sample, .. } = source.next_sample()? { break sample; }
//! };
//! assert!((first.acc_mps2[2] - 9.81).abs() < 0.1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod device;
mod faults;
mod pty;

pub use device::{values_at, DataMessage, Device, Received, Tick, BASE_RATE_HZ};
pub use faults::Fault;

use crate::mti::time::STF_MODULUS_U32;
use faults::WireFaults;
use pty::{Pty, FINE_POLL, POLL};
use shared::time::monotonic_ns;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use xbus::legacy::{OutputMode, OutputSettings};
use xbus::messages::{FirmwareRev, OutputConfigEntry, FREQ_MAX};
use xbus::{data_id, MtData2Sample, Precision};

/// How long a device waits for WakeUpAck after its WakeUp before it starts measuring.
pub const WAKE_UP_WINDOW: Duration = Duration::from_millis(500);

static INSTANCE: AtomicU32 = AtomicU32::new(0);

/// The state the emulated device starts in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartState {
    /// Config mode (as after a WakeUpAck).
    Config,
    /// Measuring with its stored outputs (as after power-up without a WakeUpAck).
    Measurement,
    /// Sends WakeUp, and measures unless WakeUpAck arrives within 500 ms.
    WakeUp,
}

/// The device's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceState {
    /// Config mode.
    Config,
    /// Measuring.
    Measurement,
    /// After WakeUp, until the window closes.
    AwaitingWakeUpAck,
}

/// What the emulated device is and does.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Product code. Default `MTi-30-2A8G4` (a VRU with orientation; SampleTimeFine wraps after
    /// one day).
    pub product_code: String,
    /// Device ID. Default 0x03700001.
    pub device_id: u32,
    /// Firmware. Default 1.8.2 build 37.
    pub firmware: FirmwareRev,
    /// Initial state. Default [`StartState::Config`].
    pub start: StartState,
    /// Stored outputs (MTData2), used until a host sets others. Default: PacketCounter,
    /// SampleTimeFine, StatusWord, acceleration, rate of turn, magnetic field, quaternion at
    /// 100 Hz, float32.
    pub outputs: Vec<OutputConfigEntry>,
    /// Whether the model has its own orientation (IMU-only models answer Error 0x21 when asked).
    pub has_orientation: bool,
    /// Send every real in this number format whatever the host asked (a device that differs
    /// from its request). Default none: as configured.
    pub force_precision: Option<Precision>,
    /// Play a first-generation (MkIII) device: legacy MTData, Error 0x04 for
    /// SetOutputConfiguration. Default false.
    pub legacy: bool,
    /// Legacy output mode. Default calibrated + orientation.
    pub legacy_mode: u16,
    /// Legacy output settings. Default sample counter, quaternion, float.
    pub legacy_settings: u32,
    /// Legacy period, 1/115200 s. Default 1152 (100 Hz).
    pub legacy_period: u16,
    /// SampleTimeFine at start, ticks. Default 0.
    pub stf_start: u32,
    /// Where SampleTimeFine wraps, ticks. Default 2³².
    pub stf_modulus: u64,
    /// Stop generating data after this many messages (the stream then goes silent). Default
    /// none.
    pub max_messages: Option<u64>,
    /// Directory of the port symlink. Default: a new directory under the system temp dir,
    /// removed when the emulator is dropped.
    pub dir: Option<PathBuf>,
    /// How fast the device's clock runs against the host's, ppm (positive: fast; a crystal is
    /// within ±200). Default 0.
    pub clock_skew_ppm: f64,
    /// How the bytes reach the host. Default [`Delivery::Immediate`].
    pub delivery: Delivery,
}

/// How the emulated transport delivers the device's data messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Delivery {
    /// Each message as soon as it is generated.
    #[default]
    Immediate,
    /// In bursts, as a USB serial adapter's latency timer does: a message waits for the next
    /// tick of a timer of this period (16 ms on an FTDI adapter not at low latency), so its
    /// delay is anything from 0 to the period.
    LatencyTimer(Duration),
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        let e = |data_id, freq_hz| OutputConfigEntry { data_id, freq_hz };
        Self {
            product_code: "MTi-30-2A8G4".to_owned(),
            device_id: 0x0370_0001,
            firmware: FirmwareRev {
                major: 1,
                minor: 8,
                revision: 2,
                build: Some(37),
                scm_ref: Some(70964),
            },
            start: StartState::Config,
            outputs: vec![
                e(data_id::PACKET_COUNTER, FREQ_MAX),
                e(data_id::SAMPLE_TIME_FINE, FREQ_MAX),
                e(data_id::STATUS_WORD, FREQ_MAX),
                e(data_id::ACCELERATION, 100),
                e(data_id::RATE_OF_TURN, 100),
                e(data_id::MAGNETIC_FIELD, 100),
                e(data_id::QUATERNION, 100),
            ],
            has_orientation: true,
            force_precision: None,
            legacy: false,
            legacy_mode: OutputMode::CALIBRATED | OutputMode::ORIENTATION,
            legacy_settings: OutputSettings::SAMPLE_COUNTER,
            legacy_period: 1152,
            stf_start: 0,
            stf_modulus: STF_MODULUS_U32,
            max_messages: None,
            dir: None,
            clock_skew_ppm: 0.0,
            delivery: Delivery::Immediate,
        }
    }
}

/// One generated data message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SentMessage {
    /// Index of the message since start.
    pub index: u64,
    /// Its PacketCounter (legacy: sample counter).
    pub packet_counter: u16,
    /// Its SampleTimeFine, raw.
    pub sample_time_fine: u32,
    /// The values it carried (ENU; before number-format rounding). Legacy messages use the
    /// same fields.
    pub values: MtData2Sample,
    /// The number format of its reals.
    pub precision: Precision,
    /// Whether every byte reached the pty intact.
    pub delivered: bool,
    /// Host monotonic time it was written, ns.
    pub t_host_ns: u64,
    /// Host monotonic time of its SampleTimeFine: when the device measured it, on the host's
    /// clock (the device clock's start and skew taken out), ns. The truth for the reader's
    /// clock sync.
    pub t_measured_host_ns: u64,
}

#[derive(Debug)]
struct Shared {
    stop: bool,
    faults: VecDeque<Fault>,
    sent: Vec<SentMessage>,
    requests: Vec<(Instant, u8)>,
    host_bytes: u64,
    reopened: Vec<Instant>,
    state: DeviceState,
}

/// A running emulator (a thread); stops when dropped.
pub struct Emulator {
    shared: Arc<Mutex<Shared>>,
    link: PathBuf,
    own_dir: Option<PathBuf>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("link", &self.link)
            .finish_non_exhaustive()
    }
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    // A panic in the device thread must not hide what it logged.
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

impl Emulator {
    /// Creates the pty and the symlink and starts the device thread.
    pub fn start(cfg: EmulatorConfig) -> std::io::Result<Self> {
        let (dir, own_dir) = match &cfg.dir {
            Some(d) => (d.clone(), None),
            None => {
                let d = std::env::temp_dir().join(format!(
                    "mti-emulator-{}-{}",
                    std::process::id(),
                    INSTANCE.fetch_add(1, Ordering::Relaxed)
                ));
                (d.clone(), Some(d))
            }
        };
        std::fs::create_dir_all(&dir)?;
        let link = dir.join("ttyMTi0");
        let pty = Pty::open(&link)?;
        let timing = (cfg.clock_skew_ppm, cfg.delivery);
        let device = Device::new(cfg);
        let state = device.state();
        let shared = Arc::new(Mutex::new(Shared {
            stop: false,
            faults: VecDeque::new(),
            sent: Vec::new(),
            requests: Vec::new(),
            host_bytes: 0,
            reopened: Vec::new(),
            state,
        }));
        let thread_shared = Arc::clone(&shared);
        let thread_link = link.clone();
        let thread = std::thread::Builder::new()
            .name("mti-emulator".into())
            .spawn(move || run_device(device, pty, &thread_link, &thread_shared, timing))?;
        Ok(Self {
            shared,
            link,
            own_dir,
            thread: Some(thread),
        })
    }

    /// The stable port path (a symlink to the current pty).
    pub fn port(&self) -> &Path {
        &self.link
    }

    /// Queues a fault.
    pub fn inject(&self, fault: Fault) {
        lock(&self.shared).faults.push_back(fault);
    }

    /// Every data message generated so far.
    pub fn sent(&self) -> Vec<SentMessage> {
        lock(&self.shared).sent.clone()
    }

    /// How many data messages were generated so far.
    pub fn generated(&self) -> u64 {
        lock(&self.shared).sent.len() as u64
    }

    /// Messages received from the host, with when they arrived.
    pub fn requests(&self) -> Vec<(Instant, u8)> {
        lock(&self.shared).requests.clone()
    }

    /// Bytes received from the host.
    pub fn host_bytes(&self) -> u64 {
        lock(&self.shared).host_bytes
    }

    /// When the port came back after each hang-up.
    pub fn reopened(&self) -> Vec<Instant> {
        lock(&self.shared).reopened.clone()
    }

    /// The device's state.
    pub fn state(&self) -> DeviceState {
        lock(&self.shared).state
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        lock(&self.shared).stop = true;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.link);
        if let Some(d) = &self.own_dir {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// The device thread: runs `device` on the pty in real time (its ticks from a clock started
/// here, running `clock_skew_ppm` fast), applies the faults queued in `shared`, delivers as
/// `delivery` says, logs what it generated, until told to stop.
fn run_device(
    mut device: Device,
    pty: Pty,
    link: &Path,
    shared: &Mutex<Shared>,
    (clock_skew_ppm, delivery): (f64, Delivery),
) {
    let start_ns = monotonic_ns();
    let rate = 1.0 + clock_skew_ppm * 1e-6;
    let rate = if rate.is_finite() && rate > 0.0 {
        rate
    } else {
        1.0
    };
    let now = || ((monotonic_ns() - start_ns) as f64 * rate / 100_000.0) as Tick;
    // The host time of a device tick: the truth a clock sync is measured against.
    let host_ns_of = |tick: Tick| start_ns + (tick as f64 * 100_000.0 / rate).round() as u64;
    let mut pty = Some(pty);
    if let (Some(p), Delivery::LatencyTimer(_)) = (pty.as_mut(), delivery) {
        // The timer's ticks must be kept to well under a millisecond.
        p.set_poll(FINE_POLL);
    }
    let mut wire_faults = WireFaults::default();
    let mut down_until: Option<Instant> = None;
    // Messages generated but not yet delivered: (due, log entry, bytes).
    let mut held: VecDeque<(u64, SentMessage, Vec<u8>)> = VecDeque::new();
    let hello = device.power_on(now());
    if let Some(p) = pty.as_mut().filter(|_| !hello.is_empty()) {
        let _ = p.write_all(&hello);
    }
    let mut buf = [0u8; 1024];
    loop {
        let fault = {
            let mut s = lock(shared);
            if s.stop {
                return;
            }
            s.state = device.state();
            s.faults.pop_front()
        };
        match fault {
            Some(Fault::HangUp { down_for }) => {
                pty = None; // closes master and slave: the host sees a hang-up
                let _ = std::fs::remove_file(link);
                down_until = Some(Instant::now() + down_for);
            }
            Some(fault) => wire_faults.add(fault),
            None => {}
        }
        if let Some(until) = down_until {
            if Instant::now() >= until {
                if let Ok(mut p) = Pty::open(link) {
                    if matches!(delivery, Delivery::LatencyTimer(_)) {
                        p.set_poll(FINE_POLL);
                    }
                    pty = Some(p);
                    device.reconnected();
                    down_until = None;
                    lock(shared).reopened.push(Instant::now());
                }
            } else {
                std::thread::sleep(POLL);
            }
        }
        if let Some(p) = pty.as_mut() {
            if let Ok(n @ 1..) = p.read(&mut buf) {
                let received = device.receive(buf.get(..n).unwrap_or(&[]), now());
                let at = Instant::now();
                {
                    let mut s = lock(shared);
                    s.host_bytes += n as u64;
                    s.requests
                        .extend(received.requests.iter().map(|&m| (at, m)));
                }
                let _ = p.write_all(&received.replies);
            }
        }
        for message in device.advance(now()) {
            let (wire, intact) = wire_faults.apply(message.frame, message.log.index);
            let log = SentMessage {
                delivered: intact,
                t_measured_host_ns: host_ns_of(message.tick),
                ..message.log
            };
            let due = match delivery {
                Delivery::Immediate => 0,
                Delivery::LatencyTimer(period) => {
                    let period = (period.as_nanos() as u64).max(1);
                    (monotonic_ns() - start_ns).div_ceil(period) * period + start_ns
                }
            };
            held.push_back((due, log, wire));
        }
        let now_ns = monotonic_ns();
        while held.front().is_some_and(|(due, _, _)| *due <= now_ns) {
            let Some((_, log, wire)) = held.pop_front() else {
                break;
            };
            // The log is held while writing, so that whoever has read a message finds it logged.
            let mut sent = lock(shared);
            let t_host_ns = monotonic_ns();
            let written = pty.as_mut().is_some_and(|p| p.write_all(&wire).is_ok());
            sent.sent.push(SentMessage {
                delivered: written && log.delivered,
                t_host_ns,
                ..log
            });
        }
    }
}
