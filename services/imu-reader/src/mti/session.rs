//! The device session: one open serial port to an MTi, and the configuration dialogue.
//!
//! [`Session`] owns the port and an `xbus::Decoder`: [`Session::pump`] does one read (bounded by
//! a timeout, so callers can check signals), stamps the host time and hands out checked frames;
//! [`Session::request`] sends a message and waits for its ack (MID + 1) or an Error (0x42),
//! resending where the protocol wants it (GoToConfig while data still streams). [`configure`]
//! runs the whole dialogue: config mode (answering a WakeUp), identity, outputs (MTData2 via
//! SetOutputConfiguration, or legacy SetOutputMode / SetOutputSettings / SetPeriod when the
//! device answers Error 0x04), reading back what the device applied; [`go_to_measurement`]
//! starts the stream.
//!
//! ```no_run
//! use imu_reader::mti::{session, MtiConfig};
//! let cfg = MtiConfig { port: "/dev/ttyUSB0".into(), ..MtiConfig::default() };
//! let mut s = session::Session::open(&cfg.port, cfg.baud)?;
//! let setup = session::configure(&mut s, &cfg, &mut |_frame, _t_host_ns| {})?;
//! println!("{} {:x}", setup.identity.product_code, setup.identity.device_id);
//! session::go_to_measurement(&mut s, &cfg, &mut |_frame, _t| {})?;
//! # Ok::<(), imu_reader::mti::MtiError>(())
//! ```

use crate::mti::time::model_has_orientation;
use crate::mti::{MtiConfig, MtiError};
use serialport::{SerialPort, TTYPort};
use shared::time::monotonic_ns;
use std::io::{Read, Write};
use std::path::Path;
use std::time::{Duration, Instant};
use xbus::legacy::{LegacyConfig, OutputMode, OutputSettings};
use xbus::messages::{
    self, Configuration, ErrorCode, FirmwareRev, OutputConfigEntry, OutputConfiguration, FREQ_MAX,
};
use xbus::{data_id, mid, Counters, Decoder, Frame, BID_MASTER};

/// Longest single read: the source must come back at least every 100 ms.
pub const READ_TIMEOUT: Duration = Duration::from_millis(50);
/// GoToConfig is resent this often while the device keeps streaming.
pub const GO_TO_CONFIG_RESEND: Duration = Duration::from_millis(100);
/// The magnetometer rate the reader asks for at most, Hz (the MTi's limit).
pub const MAX_MAG_RATE_HZ: u16 = 100;

/// A callback for frames that are not the awaited reply (data that still streams), with the
/// host time they were read at.
pub type OnFrame<'a> = dyn FnMut(Frame<'_>, u64) + 'a;

/// One open serial port to a device.
pub struct Session {
    port: TTYPort,
    path: String,
    baud: u32,
    decoder: Decoder,
    buf: Vec<u8>,
    timeout: Duration,
    bytes_read: u64,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("path", &self.path)
            .field("baud", &self.baud)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// Opens `path` at `baud` 8N1, exclusively; the error says whether the port is missing, busy
    /// or forbidden.
    pub fn open(path: &str, baud: u32) -> Result<Self, MtiError> {
        let port_missing = || MtiError::PortMissing {
            port: path.to_owned(),
        };
        if !Path::new(path).exists() {
            return Err(port_missing());
        }
        let port = serialport::new(path, baud)
            .timeout(READ_TIMEOUT)
            .open_native()
            .map_err(|e| match e.kind() {
                serialport::ErrorKind::NoDevice => MtiError::PortBusy {
                    port: path.to_owned(),
                },
                serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => port_missing(),
                serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => {
                    MtiError::PortPermission {
                        port: path.to_owned(),
                    }
                }
                _ => MtiError::PortOpen {
                    port: path.to_owned(),
                    baud,
                    source: e,
                },
            })?;
        crate::mti::low_latency::request_low_latency(&port, path);
        Ok(Self {
            port,
            path: path.to_owned(),
            baud,
            // Devices answer with BID 0xFF (or 0x01): fewer false syncs on noise.
            decoder: Decoder::new().with_bid_check(true),
            buf: vec![0u8; 4096],
            timeout: READ_TIMEOUT,
            bytes_read: 0,
        })
    }

    /// The port path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The decoder's counters (frames, checksum failures, resyncs) of this session.
    pub fn counters(&self) -> Counters {
        self.decoder.counters()
    }

    /// Bytes read so far.
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    fn io_err(&self, op: &'static str) -> impl FnOnce(std::io::Error) -> MtiError + '_ {
        move |source| MtiError::Io {
            port: self.path.clone(),
            op,
            source,
        }
    }

    /// Sends one message (BID 0xFF).
    pub fn send(&mut self, message_id: u8, payload: &[u8]) -> Result<(), MtiError> {
        let mut frame = Vec::with_capacity(xbus::frame_len(payload.len()));
        xbus::encode_frame_vec(BID_MASTER, message_id, payload, &mut frame).map_err(|source| {
            MtiError::BadReply {
                request: "encoding a request",
                source,
            }
        })?;
        let result = self.port.write_all(&frame);
        result.map_err(self.io_err("write"))
    }

    /// One read of at most `timeout`: every complete frame goes to `on_frame` with the host
    /// time of the read. Returns the bytes read (0 on timeout). A hang-up or I/O failure is an
    /// error.
    pub fn pump(
        &mut self,
        timeout: Duration,
        on_frame: &mut OnFrame<'_>,
    ) -> Result<usize, MtiError> {
        let timeout = timeout.clamp(Duration::from_millis(1), READ_TIMEOUT);
        if timeout != self.timeout {
            self.port.set_timeout(timeout).map_err(|e| MtiError::Io {
                port: self.path.clone(),
                op: "set the read timeout",
                source: e.into(),
            })?;
            self.timeout = timeout;
        }
        let n = match self.port.read(&mut self.buf) {
            Ok(0) => {
                return Err(MtiError::Io {
                    port: self.path.clone(),
                    op: "read",
                    source: std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "the port hung up",
                    ),
                })
            }
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                return Ok(0)
            }
            Err(e) => return Err(self.io_err("read")(e)),
        };
        self.bytes_read += n as u64;
        let t_host_ns = monotonic_ns();
        let data = self.buf.get(..n).unwrap_or(&[]);
        self.decoder.feed(data, |frame| on_frame(frame, t_host_ns));
        Ok(n)
    }

    /// Sends `message_id` with `payload` and waits up to `timeout` for its ack (MID + 1),
    /// resending every `resend_every` when given. Returns the ack's payload. An Error (0x42)
    /// reply is [`MtiError::DeviceError`]; silence is [`MtiError::NoAnswer`]. Other frames go to
    /// `on_other`; a WakeUp is answered with WakeUpAck.
    pub fn request(
        &mut self,
        what: &'static str,
        message_id: u8,
        payload: &[u8],
        timeout: Duration,
        resend_every: Option<Duration>,
        on_other: &mut OnFrame<'_>,
    ) -> Result<Vec<u8>, MtiError> {
        let reply_id = message_id.wrapping_add(1);
        let start = Instant::now();
        let bytes_before = self.bytes_read;
        let frames_before = self.counters().frames_ok;
        self.send(message_id, payload)?;
        let mut last_sent = Instant::now();
        loop {
            let mut reply: Option<Result<Vec<u8>, MtiError>> = None;
            let mut woke = false;
            let remaining = timeout.saturating_sub(start.elapsed());
            self.pump(remaining, &mut |frame, t| match frame.mid {
                m if m == reply_id && reply.is_none() => reply = Some(Ok(frame.payload.to_vec())),
                mid::ERROR if reply.is_none() => {
                    reply = Some(Err(MtiError::device_error(what, frame.payload)))
                }
                mid::WAKE_UP => woke = true,
                _ => on_other(frame, t),
            })?;
            if woke {
                self.send(mid::WAKE_UP_ACK, &[])?;
            }
            if let Some(r) = reply {
                return r;
            }
            if start.elapsed() >= timeout {
                let frames = self.counters().frames_ok - frames_before;
                return Err(MtiError::NoAnswer {
                    port: self.path.clone(),
                    baud: self.baud,
                    request: what,
                    waited_ms: start.elapsed().as_millis() as u64,
                    bytes_seen: self.bytes_read - bytes_before,
                    frames_note: if frames > 0 {
                        format!(", {frames} valid frames")
                    } else {
                        String::new()
                    },
                });
            }
            if let Some(every) = resend_every {
                if last_sent.elapsed() >= every {
                    self.send(message_id, payload)?;
                    last_sent = Instant::now();
                }
            }
        }
    }
}

/// Who the device is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// Device ID (4 bytes; 8 on the 600-series).
    pub device_id: u64,
    /// Product code, e.g. `MTi-30-2A8G4`.
    pub product_code: String,
    /// Firmware revision, when the device says.
    pub firmware: Option<FirmwareRev>,
}

impl Identity {
    /// `1.8.2 build 37 rev 70964`, or `unknown`.
    pub fn firmware_text(&self) -> String {
        match &self.firmware {
            None => "unknown".to_owned(),
            Some(f) => {
                let mut s = format!("{}.{}.{}", f.major, f.minor, f.revision);
                if let (Some(b), Some(r)) = (f.build, f.scm_ref) {
                    s.push_str(&format!(" build {b} rev {r}"));
                }
                s
            }
        }
    }
}

/// What the device applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AppliedOutputs {
    /// MTData2 outputs, as the SetOutputConfiguration ack listed them.
    MtData2(OutputConfiguration),
    /// Legacy MTData with this layout, from the Configuration reply.
    Legacy {
        /// Layout of MTData.
        layout: LegacyConfig,
        /// The Configuration reply.
        configuration: Configuration,
    },
}

impl AppliedOutputs {
    /// For logs and metadata: `0x1020@max 0x4020@100 …` or `legacy mode 0x0006 settings …`.
    pub fn describe(&self) -> String {
        match self {
            AppliedOutputs::MtData2(c) => describe_outputs(c.as_slice()),
            AppliedOutputs::Legacy {
                layout,
                configuration,
            } => format!(
                "legacy MTData: output mode 0x{:04X}, output settings 0x{:08X}, period {}/115200 s, {} bytes",
                layout.mode.0,
                layout.settings.0,
                configuration.sample_period,
                configuration.data_length
            ),
        }
    }
}

/// `0x1020@max 0x4020@100 …`
pub fn describe_outputs(entries: &[OutputConfigEntry]) -> String {
    entries
        .iter()
        .map(|e| {
            let f = if e.freq_hz == FREQ_MAX || e.freq_hz == 0 {
                "max".to_owned()
            } else {
                e.freq_hz.to_string()
            };
            format!("0x{:04X}@{f}", e.data_id)
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The outcome of [`configure`].
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceSetup {
    /// Who the device is.
    pub identity: Identity,
    /// What it applied.
    pub outputs: AppliedOutputs,
    /// The rate it applied to acceleration (MTData2) or by its period (legacy), Hz.
    pub rate_hz: f64,
}

/// The MTData2 outputs the reader asks for at `rate_hz`: SampleTimeFine, PacketCounter,
/// StatusWord; acceleration, rate of turn, magnetic field (at most 100 Hz); the quaternion when
/// `orientation`. All float32, ENU.
pub fn requested_outputs(rate_hz: u16, orientation: bool) -> Vec<OutputConfigEntry> {
    let e = |data_id, freq_hz| OutputConfigEntry { data_id, freq_hz };
    let mut v = vec![
        e(data_id::PACKET_COUNTER, FREQ_MAX),
        e(data_id::SAMPLE_TIME_FINE, FREQ_MAX),
        e(data_id::STATUS_WORD, FREQ_MAX),
        e(data_id::ACCELERATION, rate_hz),
        e(data_id::RATE_OF_TURN, rate_hz),
        e(data_id::MAGNETIC_FIELD, rate_hz.min(MAX_MAG_RATE_HZ)),
    ];
    if orientation {
        v.push(e(data_id::QUATERNION, rate_hz));
    }
    v
}

fn timeout_of(cfg: &MtiConfig) -> Duration {
    shared::config::duration_s(cfg.response_timeout_s)
}

/// Brings the device into config mode, reads its identity and sets its outputs (module docs).
/// Data frames that still arrive meanwhile go to `on_data`.
pub fn configure(
    s: &mut Session,
    cfg: &MtiConfig,
    on_data: &mut OnFrame<'_>,
) -> Result<DeviceSetup, MtiError> {
    let t = timeout_of(cfg);
    // A streaming device may need several GoToConfig before it obeys (xbus.md §3).
    s.request(
        "GoToConfig",
        mid::GO_TO_CONFIG,
        &[],
        t.max(Duration::from_secs(2)),
        Some(GO_TO_CONFIG_RESEND),
        on_data,
    )?;
    let id = s.request("ReqDID", mid::REQ_DID, &[], t, None, on_data)?;
    let device_id = messages::parse_device_id(&id).map_err(|source| MtiError::BadReply {
        request: "ReqDID",
        source,
    })?;
    let pc = s.request(
        "ReqProductCode",
        mid::REQ_PRODUCT_CODE,
        &[],
        t,
        None,
        on_data,
    )?;
    let product_code = messages::parse_product_code(&pc)
        .map_err(|source| MtiError::BadReply {
            request: "ReqProductCode",
            source,
        })?
        .to_owned();
    let firmware = match s.request("ReqFWRev", mid::REQ_FW_REV, &[], t, None, on_data) {
        Ok(p) => messages::parse_firmware_rev(&p).ok(),
        Err(MtiError::DeviceError { .. }) => None,
        Err(e) => return Err(e),
    };
    let identity = Identity {
        device_id,
        product_code,
        firmware,
    };
    tracing::info!(
        device_id = format!("{device_id:08X}"),
        product_code = identity.product_code,
        firmware = identity.firmware_text(),
        "MTi identified"
    );

    let rate = cfg.rate_hz.round().clamp(1.0, f64::from(u16::MAX - 1)) as u16;
    let orientation = cfg.orientation && model_has_orientation(&identity.product_code);
    let wanted = requested_outputs(rate, orientation);
    let mut payload = Vec::new();
    messages::encode_output_configuration(&wanted, &mut payload).map_err(|source| {
        MtiError::BadReply {
            request: "SetOutputConfiguration",
            source,
        }
    })?;
    let ack = match s.request(
        "SetOutputConfiguration",
        mid::SET_OUTPUT_CONFIGURATION,
        &payload,
        t,
        None,
        on_data,
    ) {
        Ok(ack) => ack,
        Err(MtiError::DeviceError {
            code: ErrorCode::InvalidMessage,
            ..
        }) => {
            // A first-generation (MkIII) device does not know MTData2.
            tracing::info!("the device does not know SetOutputConfiguration: legacy MTData");
            return configure_legacy(s, cfg, identity, orientation, on_data);
        }
        Err(e) => return Err(e),
    };
    let applied =
        messages::parse_output_configuration(&ack).map_err(|source| MtiError::BadReply {
            request: "SetOutputConfiguration",
            source,
        })?;
    let find = |id: u16| {
        applied
            .as_slice()
            .iter()
            .find(|e| e.data_id & 0xFFF0 == id)
            .copied()
    };
    for (id, name) in [
        (data_id::SAMPLE_TIME_FINE, "SampleTimeFine"),
        (data_id::ACCELERATION, "Acceleration"),
        (data_id::RATE_OF_TURN, "RateOfTurn"),
    ] {
        if find(id).is_none() {
            return Err(MtiError::OutputUnavailable {
                product_code: identity.product_code.clone(),
                output: name,
                applied: describe_outputs(applied.as_slice()),
            });
        }
    }
    for (id, name) in [
        (data_id::MAGNETIC_FIELD, "MagneticField"),
        (data_id::QUATERNION, "Quaternion"),
        (data_id::PACKET_COUNTER, "PacketCounter"),
    ] {
        let asked = wanted.iter().any(|e| e.data_id == id);
        if asked && find(id).is_none() {
            tracing::warn!(
                product_code = identity.product_code,
                "the device did not apply {name}: samples will not have it"
            );
        }
    }
    let rate_hz = find(data_id::ACCELERATION)
        .map(|e| match e.freq_hz {
            0 | FREQ_MAX => cfg.rate_hz,
            f => f64::from(f),
        })
        .unwrap_or(cfg.rate_hz);
    if (rate_hz - cfg.rate_hz).abs() > 1e-9 {
        tracing::warn!(
            requested = cfg.rate_hz,
            applied = rate_hz,
            "the device applied another output rate"
        );
    }
    let outputs = AppliedOutputs::MtData2(applied);
    tracing::info!(outputs = outputs.describe(), rate_hz, "MTi outputs applied");
    Ok(DeviceSetup {
        identity,
        outputs,
        rate_hz,
    })
}

/// Legacy devices: SetOutputMode (calibrated + orientation), SetOutputSettings (sample
/// counter, quaternion, float), SetPeriod, then the Configuration reply for the layout.
fn configure_legacy(
    s: &mut Session,
    cfg: &MtiConfig,
    identity: Identity,
    orientation: bool,
    on_data: &mut OnFrame<'_>,
) -> Result<DeviceSetup, MtiError> {
    let t = timeout_of(cfg);
    let mut mode = OutputMode::CALIBRATED;
    if orientation {
        mode |= OutputMode::ORIENTATION;
    }
    let settings = OutputSettings::SAMPLE_COUNTER;
    let hz = cfg.rate_hz.round() as u32;
    let period = messages::period_for_hz(hz).ok_or(MtiError::Config {
        key: "mti.rate_hz",
        value: cfg.rate_hz.to_string(),
        expected: "a rate a legacy device can set (SetPeriod: 2 Hz to 115200 Hz)",
    })?;
    s.request(
        "SetOutputMode",
        mid::SET_OUTPUT_MODE,
        &messages::set_output_mode_payload(mode),
        t,
        None,
        on_data,
    )?;
    s.request(
        "SetOutputSettings",
        mid::SET_OUTPUT_SETTINGS,
        &messages::set_output_settings_payload(settings),
        t,
        None,
        on_data,
    )?;
    s.request(
        "SetPeriod",
        mid::SET_PERIOD,
        &messages::set_period_payload(period),
        t,
        None,
        on_data,
    )?;
    let c = s.request(
        "ReqConfiguration",
        mid::REQ_CONFIGURATION,
        &[],
        t,
        None,
        on_data,
    )?;
    let configuration = messages::parse_configuration(&c).map_err(|source| MtiError::BadReply {
        request: "ReqConfiguration",
        source,
    })?;
    let layout = LegacyConfig::from_configuration(&configuration);
    let rate_hz =
        f64::from(messages::PERIOD_TICKS_PER_S) / f64::from(configuration.sample_period.max(1));
    let outputs = AppliedOutputs::Legacy {
        layout,
        configuration,
    };
    tracing::info!(
        outputs = outputs.describe(),
        rate_hz,
        "MTi legacy outputs applied"
    );
    Ok(DeviceSetup {
        identity,
        outputs,
        rate_hz,
    })
}

/// GoToMeasurement and its ack.
pub fn go_to_measurement(
    s: &mut Session,
    cfg: &MtiConfig,
    on_data: &mut OnFrame<'_>,
) -> Result<(), MtiError> {
    s.request(
        "GoToMeasurement",
        mid::GO_TO_MEASUREMENT,
        &[],
        timeout_of(cfg),
        Some(Duration::from_millis(250)),
        on_data,
    )
    .map(|_| ())
}
