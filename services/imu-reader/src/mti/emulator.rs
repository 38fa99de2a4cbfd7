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

use crate::mti::time::STF_MODULUS_U32;
use serialport::{SerialPort, TTYPort};
use shared::time::monotonic_ns;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use xbus::legacy::{LegacyConfig, LegacySample, OutputMode, OutputSettings};
use xbus::messages::{self, Configuration, ErrorCode, FirmwareRev, OutputConfigEntry, FREQ_MAX};
use xbus::{data_id, mid, CoordFrame, Decoder, MtData2Sample, OutputFormat, Precision, BID_MASTER};

/// The internal base rate: every output rate is 400 Hz divided by a whole number.
pub const BASE_RATE_HZ: u16 = 400;
/// How long a device waits for WakeUpAck after its WakeUp before it starts measuring.
pub const WAKE_UP_WINDOW: Duration = Duration::from_millis(500);
const POLL: Duration = Duration::from_millis(2);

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
        }
    }
}

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Write this many garbage bytes (with stray 0xFA) before the next message.
    Garbage(usize),
    /// Corrupt the checksum of the next N data messages (they are lost to the host).
    BadChecksums(u32),
    /// Send the next data message cut short (it is lost to the host).
    Truncate,
    /// Close the pty and remove the symlink; after `down_for`, a fresh pty behind the same path.
    HangUp {
        /// How long the port is gone.
        down_for: Duration,
    },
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
        let state = match cfg.start {
            StartState::Config => DeviceState::Config,
            StartState::Measurement => DeviceState::Measurement,
            StartState::WakeUp => DeviceState::AwaitingWakeUpAck,
        };
        let shared = Arc::new(Mutex::new(Shared {
            stop: false,
            faults: VecDeque::new(),
            sent: Vec::new(),
            requests: Vec::new(),
            host_bytes: 0,
            reopened: Vec::new(),
            state,
        }));
        let mut device = Device::new(cfg, state);
        let thread_shared = Arc::clone(&shared);
        let thread_link = link.clone();
        let thread = std::thread::Builder::new()
            .name("mti-emulator".into())
            .spawn(move || device.run(pty, &thread_link, &thread_shared))?;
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

/// One pty pair: the master the device talks through, and a slave kept open so the pty lives
/// (and buffers) while no host has it open.
struct Pty {
    master: TTYPort,
    _slave: std::fs::File,
}

impl Pty {
    fn open(link: &Path) -> std::io::Result<Self> {
        let (master, slave, target) = open_pty()?;
        let mut master = master;
        master.set_timeout(POLL).map_err(std::io::Error::from)?;
        // Point the link at the new pty atomically (a reader never sees a half-made link).
        let tmp = link.with_extension("new");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&target, &tmp)?;
        std::fs::rename(&tmp, link)?;
        Ok(Self {
            master,
            _slave: slave,
        })
    }
}

/// A pty pair whose descriptors are close-on-exec from the start, so that processes a test
/// spawns (the reader under test) never inherit the device end: a hang-up must really hang up.
/// (`serialport::TTYPort::pair` leaves both inheritable.)
fn open_pty() -> std::io::Result<(TTYPort, std::fs::File, PathBuf)> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::FromRawFd;
    let last = std::io::Error::last_os_error;
    // SAFETY: plain libc calls on a descriptor this function owns until it is handed to
    // `TTYPort` (which closes it); `name` is a valid buffer of the given length.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC);
        if fd < 0 {
            return Err(last());
        }
        let master = TTYPort::from_raw_fd(fd);
        if libc::grantpt(fd) != 0 || libc::unlockpt(fd) != 0 {
            return Err(last());
        }
        let mut name = [0 as libc::c_char; 128];
        if libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) != 0 {
            return Err(last());
        }
        let path = PathBuf::from(
            std::ffi::CStr::from_ptr(name.as_ptr())
                .to_string_lossy()
                .into_owned(),
        );
        let slave = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY)
            .open(&path)?;
        let sfd = std::os::unix::io::AsRawFd::as_raw_fd(&slave);
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(sfd, &mut t) != 0 {
            return Err(last());
        }
        libc::cfmakeraw(&mut t);
        if libc::tcsetattr(sfd, libc::TCSANOW, &t) != 0 {
            return Err(last());
        }
        Ok((master, slave, path))
    }
}

/// The device model (the thread's state).
struct Device {
    cfg: EmulatorConfig,
    state: DeviceState,
    outputs: Vec<OutputConfigEntry>,
    legacy_mode: u16,
    legacy_settings: u32,
    legacy_period: u16,
    clock: Instant,
    wake_up_at: Instant,
    /// Next message time, ticks since start.
    next_tick: u64,
    /// Next due tick of every output (by index into `outputs`).
    next_due: Vec<u64>,
    index: u64,
    bad_checksums: u32,
    truncate: bool,
    garbage: usize,
    decoder: Decoder,
}

impl Device {
    fn new(cfg: EmulatorConfig, state: DeviceState) -> Self {
        let outputs = cfg.outputs.clone();
        Self {
            legacy_mode: cfg.legacy_mode,
            legacy_settings: cfg.legacy_settings,
            legacy_period: cfg.legacy_period,
            next_due: vec![0; outputs.len()],
            outputs,
            cfg,
            state,
            clock: Instant::now(),
            wake_up_at: Instant::now(),
            next_tick: 0,
            index: 0,
            bad_checksums: 0,
            truncate: false,
            garbage: 0,
            decoder: Decoder::new(),
        }
    }

    fn ticks_now(&self) -> u64 {
        (self.clock.elapsed().as_nanos() / 100_000) as u64
    }

    /// Message period, ticks.
    fn period_ticks(&self) -> u64 {
        if self.cfg.legacy {
            return (u64::from(self.legacy_period) * 10_000 / 115_200).max(1);
        }
        let max = self
            .outputs
            .iter()
            .filter(|e| e.freq_hz != FREQ_MAX && e.freq_hz != 0)
            .map(|e| e.freq_hz)
            .max()
            .unwrap_or(100);
        (10_000 / u64::from(max.max(1))).max(1)
    }

    fn start_measuring(&mut self) {
        self.state = DeviceState::Measurement;
        let p = self.period_ticks();
        let now = self.ticks_now();
        self.next_tick = now.div_ceil(p) * p;
        self.next_due = vec![self.next_tick; self.outputs.len()];
    }

    fn run(&mut self, pty: Pty, link: &Path, shared: &Mutex<Shared>) {
        let mut pty = Some(pty);
        let mut down_until: Option<Instant> = None;
        if self.state == DeviceState::AwaitingWakeUpAck {
            self.send_wake_up(pty.as_mut());
        } else if self.state == DeviceState::Measurement {
            self.start_measuring();
        }
        let mut buf = [0u8; 1024];
        loop {
            let fault = {
                let mut s = lock(shared);
                if s.stop {
                    return;
                }
                s.state = self.state;
                s.faults.pop_front()
            };
            match fault {
                Some(Fault::Garbage(n)) => self.garbage += n,
                Some(Fault::BadChecksums(n)) => self.bad_checksums += n,
                Some(Fault::Truncate) => self.truncate = true,
                Some(Fault::HangUp { down_for }) => {
                    pty = None; // closes master and slave: the host sees a hang-up
                    let _ = std::fs::remove_file(link);
                    down_until = Some(Instant::now() + down_for);
                }
                None => {}
            }
            if let Some(until) = down_until {
                if Instant::now() >= until {
                    if let Ok(p) = Pty::open(link) {
                        pty = Some(p);
                        self.decoder.clear();
                        down_until = None;
                        lock(shared).reopened.push(Instant::now());
                    }
                } else {
                    std::thread::sleep(POLL);
                }
            }
            if let Some(p) = pty.as_mut() {
                match p.master.read(&mut buf) {
                    Ok(n) if n > 0 => {
                        let mut replies = Vec::new();
                        let mut got = Vec::new();
                        let data = buf.get(..n).unwrap_or(&[]);
                        let mut frames = Vec::new();
                        self.decoder
                            .feed(data, |f| frames.push((f.mid, f.payload.to_vec())));
                        for (m, payload) in frames {
                            got.push((Instant::now(), m));
                            self.handle(m, &payload, &mut replies);
                        }
                        {
                            let mut s = lock(shared);
                            s.host_bytes += n as u64;
                            s.requests.extend(got);
                        }
                        let _ = write_all(&mut p.master, &replies);
                    }
                    _ => {}
                }
            }
            if self.state == DeviceState::AwaitingWakeUpAck
                && self.wake_up_at.elapsed() >= WAKE_UP_WINDOW
            {
                self.start_measuring();
            }
            if self.state == DeviceState::Measurement {
                self.stream(pty.as_mut(), shared);
            }
        }
    }

    fn send_wake_up(&mut self, pty: Option<&mut Pty>) {
        self.wake_up_at = Instant::now();
        self.state = DeviceState::AwaitingWakeUpAck;
        if let Some(p) = pty {
            let mut f = Vec::new();
            let _ = xbus::encode_frame_vec(BID_MASTER, mid::WAKE_UP, &[], &mut f);
            let _ = write_all(&mut p.master, &f);
        }
    }

    /// Generates every message that is due; writes them when the port is up.
    fn stream(&mut self, mut pty: Option<&mut Pty>, shared: &Mutex<Shared>) {
        let now = self.ticks_now();
        let p = self.period_ticks();
        while self.next_tick <= now {
            if self.cfg.max_messages.is_some_and(|max| self.index >= max) {
                return;
            }
            let tick = self.next_tick;
            self.next_tick += p;
            let (mut bytes, msg) = self.message(tick);
            let intact = self.bad_checksums == 0 && !self.truncate;
            if self.bad_checksums > 0 {
                self.bad_checksums -= 1;
                if let Some(cs) = bytes.last_mut() {
                    *cs = cs.wrapping_add(1);
                }
            } else if self.truncate {
                self.truncate = false;
                bytes.truncate(bytes.len() / 2);
            }
            let mut wire = garbage_bytes(std::mem::take(&mut self.garbage), self.index);
            wire.extend_from_slice(&bytes);
            // The log is held while writing, so that whoever has read a message finds it logged.
            let mut log = lock(shared);
            let t_host_ns = monotonic_ns();
            let written = match pty.as_deref_mut() {
                Some(p) => write_all(&mut p.master, &wire).is_ok(),
                None => false,
            };
            log.sent.push(SentMessage {
                delivered: written && intact,
                t_host_ns,
                ..msg
            });
            drop(log);
            self.index += 1;
        }
    }

    fn precision(&self) -> Precision {
        if let Some(p) = self.cfg.force_precision {
            return p;
        }
        self.outputs
            .iter()
            .find(|e| e.data_id & 0xF800 != 0x1000 && e.data_id & 0xF800 != 0xE000)
            .map(|e| Precision::from_bits(e.data_id & 0x3))
            .unwrap_or_default()
    }

    fn frame(&self) -> CoordFrame {
        self.outputs
            .iter()
            .find(|e| e.data_id & 0xFFF0 == data_id::QUATERNION)
            .and_then(|e| CoordFrame::from_bits(e.data_id & 0xC))
            .unwrap_or_default()
    }

    /// The encoded message for `tick` and its log entry.
    fn message(&mut self, tick: u64) -> (Vec<u8>, SentMessage) {
        let stf = ((u64::from(self.cfg.stf_start) + tick) % self.cfg.stf_modulus.max(1)) as u32;
        let pc = self.index as u16;
        let all = values_at(tick as f64 / 1e4, pc, stf);
        let precision = self.precision();
        let mut out = Vec::new();
        if self.cfg.legacy {
            let layout = LegacyConfig::new(
                OutputMode(self.legacy_mode),
                OutputSettings(self.legacy_settings),
            );
            let m = LegacyOutputs::from(&layout);
            let ls = LegacySample {
                temperature_c: m.temperature.then_some(25.0),
                acceleration_mps2: m.acc.then_some(all.acceleration_mps2).flatten(),
                rate_of_turn_radps: m.gyr.then_some(all.rate_of_turn_radps).flatten(),
                magnetic_field_au: m.mag.then_some(all.magnetic_field_au).flatten(),
                quaternion: m.quaternion.then_some(all.quaternion).flatten(),
                sample_counter: m.counter.then_some(pc),
                frame: layout.frame(),
                precision: layout.settings.precision(),
                ..LegacySample::default()
            };
            let values = MtData2Sample {
                packet_counter: ls.sample_counter,
                acceleration_mps2: ls.acceleration_mps2,
                rate_of_turn_radps: ls.rate_of_turn_radps,
                magnetic_field_au: ls.magnetic_field_au,
                quaternion: ls.quaternion,
                temperature_c: ls.temperature_c,
                ..MtData2Sample::default()
            };
            let mut payload = [0u8; 512];
            let n = xbus::encode_mtdata(&ls, &layout, &mut payload).unwrap_or(0);
            let _ = xbus::encode_frame_vec(
                BID_MASTER,
                mid::MT_DATA,
                payload.get(..n).unwrap_or(&[]),
                &mut out,
            );
            return (
                out,
                SentMessage {
                    index: self.index,
                    packet_counter: pc,
                    sample_time_fine: stf,
                    values,
                    precision: layout.settings.precision(),
                    delivered: false,
                    t_host_ns: 0,
                },
            );
        }
        let mut values = MtData2Sample::default();
        for (i, e) in self.outputs.clone().iter().enumerate() {
            let due = e.freq_hz == FREQ_MAX || e.freq_hz == 0 || {
                let slot = self.next_due.get_mut(i);
                match slot {
                    Some(next) if *next <= tick => {
                        let period = 10_000 / u64::from(e.freq_hz.max(1));
                        while *next <= tick {
                            *next += period.max(1);
                        }
                        true
                    }
                    _ => false,
                }
            };
            if due {
                copy_output(e.data_id & 0xFFF0, &all, &mut values);
            }
        }
        let fmt = OutputFormat {
            precision,
            frame: self.frame(),
        };
        let _ = xbus::encode_mtdata2_frame(&values, &fmt, &mut out);
        (
            out,
            SentMessage {
                index: self.index,
                packet_counter: pc,
                sample_time_fine: stf,
                values,
                precision,
                delivered: false,
                t_host_ns: 0,
            },
        )
    }

    fn reply(replies: &mut Vec<u8>, m: u8, payload: &[u8]) {
        let _ = xbus::encode_frame_vec(BID_MASTER, m, payload, replies);
    }

    fn error(replies: &mut Vec<u8>, code: ErrorCode) {
        Self::reply(replies, mid::ERROR, &[code.code()]);
    }

    /// Answers one host message.
    fn handle(&mut self, m: u8, payload: &[u8], r: &mut Vec<u8>) {
        let ack = m.wrapping_add(1);
        let in_config = self.state == DeviceState::Config;
        match m {
            mid::GO_TO_CONFIG => {
                self.state = DeviceState::Config;
                Self::reply(r, ack, &[]);
            }
            mid::GO_TO_MEASUREMENT => {
                self.start_measuring();
                Self::reply(r, ack, &[]);
            }
            mid::WAKE_UP_ACK => {
                if self.state == DeviceState::AwaitingWakeUpAck {
                    self.state = DeviceState::Config;
                }
            }
            mid::RESET => {
                Self::reply(r, ack, &[]);
                self.wake_up_at = Instant::now();
                self.state = DeviceState::AwaitingWakeUpAck;
                Self::reply(r, mid::WAKE_UP, &[]);
            }
            mid::REQ_DID => {
                let mut p = Vec::new();
                messages::encode_device_id(u64::from(self.cfg.device_id), &mut p);
                Self::reply(r, ack, &p);
            }
            mid::REQ_PRODUCT_CODE => {
                let mut p = Vec::new();
                if messages::encode_product_code(&self.cfg.product_code, &mut p).is_ok() {
                    Self::reply(r, ack, &p);
                } else {
                    Self::error(r, ErrorCode::DeviceError);
                }
            }
            mid::REQ_FW_REV => {
                let mut p = Vec::new();
                messages::encode_firmware_rev(&self.cfg.firmware, &mut p);
                Self::reply(r, ack, &p);
            }
            mid::REQ_HARDWARE_VERSION => Self::reply(r, ack, &[1, 0]),
            mid::REQ_CONFIGURATION => {
                let layout = LegacyConfig::new(
                    OutputMode(self.legacy_mode),
                    OutputSettings(self.legacy_settings),
                );
                let c = Configuration {
                    master_device_id: self.cfg.device_id,
                    sample_period: self.legacy_period,
                    num_devices: 1,
                    device_id: self.cfg.device_id,
                    data_length: layout.data_length().unwrap_or(0) as u16,
                    output_mode: self.legacy_mode,
                    output_settings: self.legacy_settings,
                    ..Configuration::default()
                };
                Self::reply(r, ack, &messages::encode_configuration(&c));
            }
            mid::SET_OUTPUT_CONFIGURATION if !self.cfg.legacy => {
                if payload.is_empty() {
                    let mut p = Vec::new();
                    let _ = messages::encode_output_configuration(&self.outputs, &mut p);
                    Self::reply(r, ack, &p);
                } else if !in_config {
                    Self::error(r, ErrorCode::InvalidMessage);
                } else {
                    match self.apply_outputs(payload) {
                        Ok(applied) => {
                            let mut p = Vec::new();
                            let _ = messages::encode_output_configuration(&applied, &mut p);
                            self.outputs = applied;
                            self.next_due = vec![0; self.outputs.len()];
                            Self::reply(r, ack, &p);
                        }
                        Err(code) => Self::error(r, code),
                    }
                }
            }
            mid::SET_OUTPUT_MODE | mid::SET_OUTPUT_SETTINGS | mid::SET_PERIOD
                if self.cfg.legacy =>
            {
                if !payload.is_empty() && !in_config {
                    return Self::error(r, ErrorCode::InvalidMessage);
                }
                match (m, payload.len()) {
                    (mid::SET_OUTPUT_MODE, 0) => {
                        Self::reply(r, ack, &self.legacy_mode.to_be_bytes())
                    }
                    (mid::SET_OUTPUT_MODE, 2) => {
                        self.legacy_mode = u16::from_be_bytes([payload[0], payload[1]]);
                        Self::reply(r, ack, &[]);
                    }
                    (mid::SET_OUTPUT_SETTINGS, 0) => {
                        Self::reply(r, ack, &self.legacy_settings.to_be_bytes())
                    }
                    (mid::SET_OUTPUT_SETTINGS, 4) => {
                        self.legacy_settings =
                            u32::from_be_bytes([payload[0], payload[1], payload[2], payload[3]]);
                        Self::reply(r, ack, &[]);
                    }
                    (mid::SET_PERIOD, 0) => Self::reply(r, ack, &self.legacy_period.to_be_bytes()),
                    (mid::SET_PERIOD, 2) => {
                        let p = u16::from_be_bytes([payload[0], payload[1]]);
                        if !(225..=11_520).contains(&p) {
                            return Self::error(r, ErrorCode::PeriodOutOfRange);
                        }
                        self.legacy_period = p;
                        Self::reply(r, ack, &[]);
                    }
                    _ => Self::error(r, ErrorCode::InvalidParameter),
                }
            }
            _ => Self::error(r, ErrorCode::InvalidMessage),
        }
    }

    /// Checks and applies a SetOutputConfiguration: rates become 400 Hz / n; time and status
    /// outputs are sent with every message (reported as 0xFFFF).
    fn apply_outputs(&self, payload: &[u8]) -> Result<Vec<OutputConfigEntry>, ErrorCode> {
        let cfg = messages::parse_output_configuration(payload)
            .map_err(|_| ErrorCode::InvalidParameter)?;
        let mut applied = Vec::new();
        for e in cfg.as_slice() {
            let base = e.data_id & 0xFFF0;
            let always = matches!(
                base,
                data_id::PACKET_COUNTER
                    | data_id::SAMPLE_TIME_FINE
                    | data_id::STATUS_WORD
                    | data_id::STATUS_BYTE
            );
            let data = matches!(
                base,
                data_id::ACCELERATION
                    | data_id::RATE_OF_TURN
                    | data_id::MAGNETIC_FIELD
                    | data_id::DELTA_V
                    | data_id::DELTA_Q
                    | data_id::TEMPERATURE
            );
            let orientation = matches!(
                base,
                data_id::QUATERNION | data_id::EULER_ANGLES | data_id::ROTATION_MATRIX
            );
            if (orientation && !self.cfg.has_orientation) || !(always || data || orientation) {
                return Err(ErrorCode::InvalidParameter);
            }
            if xbus::DataFormat::from_data_id(e.data_id).is_none() {
                return Err(ErrorCode::InvalidParameter);
            }
            let freq_hz = if always || e.freq_hz == 0 || e.freq_hz == FREQ_MAX {
                if always {
                    FREQ_MAX
                } else {
                    BASE_RATE_HZ
                }
            } else {
                let n = (f64::from(BASE_RATE_HZ) / f64::from(e.freq_hz))
                    .round()
                    .max(1.0);
                BASE_RATE_HZ / (n as u16)
            };
            applied.push(OutputConfigEntry {
                data_id: e.data_id,
                freq_hz,
            });
        }
        Ok(applied)
    }
}

/// Which legacy blocks a layout has.
struct LegacyOutputs {
    temperature: bool,
    acc: bool,
    gyr: bool,
    mag: bool,
    quaternion: bool,
    counter: bool,
}

impl From<&LegacyConfig> for LegacyOutputs {
    fn from(c: &LegacyConfig) -> Self {
        let cal = c.mode.has(OutputMode::CALIBRATED);
        Self {
            temperature: c.mode.has(OutputMode::TEMPERATURE),
            acc: cal && !c.settings.has(OutputSettings::OMIT_ACC),
            gyr: cal && !c.settings.has(OutputSettings::OMIT_GYR),
            mag: cal && !c.settings.has(OutputSettings::OMIT_MAG),
            quaternion: c.mode.has(OutputMode::ORIENTATION)
                && c.settings.0
                    & (OutputSettings::ORIENTATION_EULER | OutputSettings::ORIENTATION_MATRIX)
                    == 0,
            counter: c.settings.has(OutputSettings::SAMPLE_COUNTER),
        }
    }
}

fn copy_output(base: u16, all: &MtData2Sample, v: &mut MtData2Sample) {
    match base {
        data_id::PACKET_COUNTER => v.packet_counter = all.packet_counter,
        data_id::SAMPLE_TIME_FINE => v.sample_time_fine = all.sample_time_fine,
        data_id::STATUS_WORD => v.status_word = all.status_word,
        data_id::STATUS_BYTE => {
            v.status_word = all.status_word.map(|w| w & 0xFF);
            v.status_from_byte = true;
        }
        data_id::ACCELERATION => v.acceleration_mps2 = all.acceleration_mps2,
        data_id::RATE_OF_TURN => v.rate_of_turn_radps = all.rate_of_turn_radps,
        data_id::MAGNETIC_FIELD => v.magnetic_field_au = all.magnetic_field_au,
        data_id::DELTA_V => v.delta_v_mps = all.delta_v_mps,
        data_id::DELTA_Q => v.delta_q = all.delta_q,
        data_id::TEMPERATURE => v.temperature_c = all.temperature_c,
        data_id::QUATERNION => v.quaternion = all.quaternion,
        data_id::EULER_ANGLES => {
            v.euler_deg = all.quaternion.map(xbus::orientation::quat_to_euler_deg)
        }
        data_id::ROTATION_MATRIX => {
            v.rotation_matrix = all.quaternion.map(xbus::orientation::quat_to_matrix)
        }
        _ => {}
    }
}

/// Every quantity the device can send, at `t` seconds: a device level on a turntable swinging
/// ±0.3 rad in yaw at 0.1 Hz, with a little vibration; physically consistent, so a filter run
/// on it can be compared with the device quaternion.
pub fn values_at(t: f64, packet_counter: u16, sample_time_fine: u32) -> MtData2Sample {
    use std::f64::consts::TAU;
    let w = TAU * 0.1;
    let yaw = 0.3 * (w * t).sin();
    let yaw_rate = 0.3 * w * (w * t).cos();
    let (s, c) = (yaw / 2.0).sin_cos();
    let vib = 0.02 * (TAU * 3.0 * t).sin();
    MtData2Sample {
        packet_counter: Some(packet_counter),
        sample_time_fine: Some(sample_time_fine),
        status_word: Some(0x0000_0003),
        temperature_c: Some(25.0 + 0.5 * (TAU * 0.01 * t).sin()),
        acceleration_mps2: Some([vib, -vib, 9.81]),
        rate_of_turn_radps: Some([0.0, 0.0, yaw_rate]),
        // Earth field (north, down) seen from a body yawed by `yaw` in ENU.
        magnetic_field_au: Some([0.4 * yaw.sin(), 0.4 * yaw.cos(), -0.8]),
        delta_v_mps: Some([0.0, 0.0, 0.0981]),
        delta_q: Some([1.0, 0.0, 0.0, 0.0]),
        quaternion: Some([c, 0.0, 0.0, s]),
        ..MtData2Sample::default()
    }
}

/// Garbage with stray preambles, deterministic.
fn garbage_bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|i| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            if i % 7 == 0 {
                0xFA
            } else {
                x as u8
            }
        })
        .collect()
}

fn write_all(port: &mut TTYPort, mut data: &[u8]) -> std::io::Result<()> {
    while !data.is_empty() {
        let n = port.write(data)?;
        if n == 0 {
            return Err(std::io::ErrorKind::WriteZero.into());
        }
        data = data.get(n..).unwrap_or(&[]);
    }
    Ok(())
}
