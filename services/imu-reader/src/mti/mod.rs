//! The `mti` source: an Xsens MTi on a serial port (Xbus protocol, see `xbus.md`).
//!
//! - [`session`]: the device session over `serialport` (wake-up, config mode, requests with
//!   timeouts and acks, identity, output configuration, measurement mode);
//! - [`decode`]: Xbus frames → [`shared::ImuSample`]s (the one decode path of the live source and
//!   of `attitude import xbus`);
//! - [`time`]: SampleTimeFine unwrapping and PacketCounter gap tracking;
//! - [`low_latency`]: the port's `ASYNC_LOW_LATENCY` flag (FTDI adapters deliver in bursts
//!   without it);
//! - [`source`]: [`MtiSource`], the [`crate::source::Source`] that keeps a session alive across
//!   cable faults (reconnect with backoff, reconfigure, gaps counted);
//! - `emulator` (with the `emulator` feature): an MTi emulator on a pseudo-terminal, for tests
//!   and by hand (the `mti-emulator` binary);
//! - [`import`]: a raw Xbus byte dump or MT Manager `.mtb` log → an MCAP recording.
//!
//! ```no_run
//! use imu_reader::mti::{MtiConfig, MtiSource};
//! use imu_reader::source::{Next, Source};
//! let cfg = MtiConfig { port: "/dev/ttyUSB0".into(), ..MtiConfig::default() };
//! let mut source = MtiSource::open(&cfg)?; // configures the device, or says why it could not
//! if let Next::Sample { sample, lost_before } = source.next_sample()? {
//!     println!("{:?} after {lost_before} lost", sample.acc_mps2);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod decode;
#[cfg(feature = "emulator")]
pub mod emulator;
pub mod import;
pub mod low_latency;
pub mod session;
pub mod source;
pub mod time;

pub use source::MtiSource;
pub use time::StfWrap;

use serde::{Deserialize, Serialize};
use xbus::messages::ErrorCode;

/// Baud rates to suggest when a device does not answer, most likely first.
pub const BAUD_SUGGESTIONS: &str = "115200 (the factory default), 921600, 460800, 230400, 2000000";

/// Highest output rate the reader asks for, Hz (the 10/100- and 600-series give 400 Hz of
/// calibrated data; higher rates are HR outputs, which this reader does not request).
pub const MAX_RATE_HZ: f64 = 2000.0;

/// `[reader.mti]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MtiConfig {
    /// Serial port path. Default `/dev/ttyUSB0`.
    pub port: String,
    /// Baud rate, bit/s. Default 115200 (the MTi's factory setting).
    pub baud: u32,
    /// Output rate to configure, Hz (a whole number, 1–2000; the device may apply a nearby
    /// divisor of its base rate, and the reader uses what it applied). Default 100.
    pub rate_hz: f64,
    /// Configure the device (true, default) or only listen to what it already sends (false,
    /// `--no-configure`: for a device set up with MT Manager).
    pub configure: bool,
    /// Ask for the device's own orientation quaternion where the model has one. Default true.
    pub orientation: bool,
    /// Stop after this many seconds of measurement; none (default) = run until SIGINT/SIGTERM.
    /// (`attitude run` sets 10 s when neither the file nor `--duration` says.)
    pub duration_s: Option<f64>,
    /// Where SampleTimeFine wraps: `auto` (by product code: one day on the MTi-10/100 series,
    /// 2³² ticks otherwise), `u32` or `day`. Default `auto`.
    pub sample_time_wrap: StfWrap,
    /// How long to wait for each reply of the device, s. Default 1.
    pub response_timeout_s: f64,
    /// Longest wait between two reconnection attempts after the port failed, s (the first retry
    /// comes after 50 ms, then the wait doubles up to this). Default 1.
    pub reconnect_max_backoff_s: f64,
}

impl Default for MtiConfig {
    fn default() -> Self {
        Self {
            port: "/dev/ttyUSB0".to_owned(),
            baud: 115_200,
            rate_hz: 100.0,
            configure: true,
            orientation: true,
            duration_s: None,
            sample_time_wrap: StfWrap::Auto,
            response_timeout_s: 1.0,
            reconnect_max_backoff_s: 1.0,
        }
    }
}

impl MtiConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), MtiError> {
        let bad = |key: &'static str, value: String, expected: &'static str| {
            Err(MtiError::Config {
                key,
                value,
                expected,
            })
        };
        if self.port.is_empty() {
            return bad("mti.port", "\"\"".into(), "a serial port path (--port)");
        }
        let r = self.rate_hz;
        if !(r.is_finite() && (1.0..=MAX_RATE_HZ).contains(&r) && r.fract() == 0.0) {
            return bad(
                "mti.rate_hz",
                r.to_string(),
                "a whole number of Hz, 1 to 2000",
            );
        }
        if self.baud == 0 {
            return bad("mti.baud", "0".into(), "a baud rate such as 115200");
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && (0.0..=shared::config::MAX_SECONDS).contains(&d)) {
                return bad("mti.duration_s", d.to_string(), "0 to 31622400 s (a year)");
            }
        }
        for (key, v) in [
            ("mti.response_timeout_s", self.response_timeout_s),
            ("mti.reconnect_max_backoff_s", self.reconnect_max_backoff_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 60.0) {
                return bad(key, v.to_string(), "more than 0 and at most 60 s");
            }
        }
        Ok(())
    }
}

/// Everything that can go wrong talking to an MTi.
#[derive(Debug, thiserror::Error)]
pub enum MtiError {
    /// A configuration value is out of range.
    #[error("{key} = {value} is out of range: expected {expected}")]
    Config {
        /// The key.
        key: &'static str,
        /// Its value.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// The port path does not exist.
    #[error(
        "serial port {port} does not exist: is the MTi plugged in, and is the path right (--port)?"
    )]
    PortMissing {
        /// The path.
        port: String,
    },
    /// Another program holds the port.
    #[error("serial port {port} is busy: another program holds it (MT Manager, ModemManager, another imu-reader?)")]
    PortBusy {
        /// The path.
        port: String,
    },
    /// No permission to open the port.
    #[error("no permission to open serial port {port}: add the user to the dialout group, or fix the udev rule")]
    PortPermission {
        /// The path.
        port: String,
    },
    /// The port could not be opened for another reason.
    #[error("cannot open serial port {port} at {baud} baud: {source}")]
    PortOpen {
        /// The path.
        port: String,
        /// The baud rate.
        baud: u32,
        /// What the OS said.
        source: serialport::Error,
    },
    /// Reading or writing the port failed (cable pulled, device gone).
    #[error("serial port {port}: {op} failed: {source}")]
    Io {
        /// The path.
        port: String,
        /// What was being done.
        op: &'static str,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The device did not answer a request in time.
    #[error(
        "no answer from the device on {port} at {baud} baud to {request} within {waited_ms} ms \
         ({bytes_seen} bytes seen{frames_note}): check cable and power, or try another baud rate \
         with --baud: {BAUD_SUGGESTIONS}"
    )]
    NoAnswer {
        /// The path.
        port: String,
        /// The baud rate.
        baud: u32,
        /// Which request.
        request: &'static str,
        /// How long the reader waited, ms.
        waited_ms: u64,
        /// Bytes that did arrive meanwhile (garbage at a wrong baud rate shows here).
        bytes_seen: u64,
        /// ", N valid frames" when some arrived (a device that streams but does not obey).
        frames_note: String,
    },
    /// The device answered a request with an Error message (MID 0x42).
    #[error("the device refused {request}: Error 0x{code_byte:02X}, {code}")]
    DeviceError {
        /// Which request.
        request: &'static str,
        /// The code's meaning.
        code: ErrorCode,
        /// The raw code.
        code_byte: u8,
    },
    /// A reply could not be parsed.
    #[error("the device's reply to {request} is malformed: {source}")]
    BadReply {
        /// Which request.
        request: &'static str,
        /// The parse error.
        source: xbus::Error,
    },
    /// The device did not apply an output the reader needs.
    #[error(
        "the device ({product_code}) cannot give {output}: it applied only [{applied}]; \
         this model may not have it"
    )]
    OutputUnavailable {
        /// The device's product code.
        product_code: String,
        /// Which output.
        output: &'static str,
        /// What the device applied.
        applied: String,
    },
}

impl MtiError {
    /// The error for an Error (0x42) reply to `request`.
    pub fn device_error(request: &'static str, payload: &[u8]) -> Self {
        let code_byte = payload.first().copied().unwrap_or(0);
        MtiError::DeviceError {
            request,
            code: ErrorCode::from_u8(code_byte),
            code_byte,
        }
    }
}
