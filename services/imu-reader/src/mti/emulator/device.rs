//! The device model of the emulated MTi: configuration messages answered as a real device
//! does, MTData2 (or legacy MTData) generated at the configured rate. No I/O and no clock:
//! the device time is given to every call.

use super::{DeviceState, EmulatorConfig, SentMessage, StartState, WAKE_UP_WINDOW};
use xbus::legacy::{LegacyConfig, LegacySample, OutputMode, OutputSettings};
use xbus::messages::{self, Configuration, ErrorCode, OutputConfigEntry, FREQ_MAX};
use xbus::{data_id, mid, CoordFrame, Decoder, MtData2Sample, OutputFormat, Precision, BID_MASTER};

/// The internal base rate: every output rate is 400 Hz divided by a whole number.
pub const BASE_RATE_HZ: u16 = 400;

/// Device time: ticks of 100 µs (the SampleTimeFine unit) since the device was powered.
pub type Tick = u64;

/// [`WAKE_UP_WINDOW`] in ticks.
const WAKE_UP_WINDOW_TICKS: Tick = WAKE_UP_WINDOW.as_micros() as Tick / 100;

/// The device model: what an MTi answers and sends, and when, with no I/O and no clock of its
/// own: every call is given the device time, so a test steps it deterministically.
#[derive(Debug)]
pub struct Device {
    cfg: EmulatorConfig,
    state: DeviceState,
    outputs: Vec<OutputConfigEntry>,
    legacy_mode: u16,
    legacy_settings: u32,
    legacy_period: u16,
    wake_up_at: Tick,
    /// Next message time.
    next_tick: Tick,
    /// Next due tick of every output (by index into `outputs`).
    next_due: Vec<Tick>,
    index: u64,
    decoder: Decoder,
}

/// What the device made of bytes from the host.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Received {
    /// The message IDs of the complete frames found, in order.
    pub requests: Vec<u8>,
    /// The encoded replies to send back.
    pub replies: Vec<u8>,
}

/// One data message the device generated: its encoded frame, and its log entry (not yet
/// delivered; no host time yet).
#[derive(Debug, Clone, PartialEq)]
pub struct DataMessage {
    /// The encoded Xbus frame.
    pub frame: Vec<u8>,
    /// What it carries.
    pub log: SentMessage,
    /// The device time it was measured at.
    pub tick: Tick,
}

impl Device {
    /// A device configured by `cfg`, in its start state, not yet powered (see
    /// [`Device::power_on`]).
    pub fn new(cfg: EmulatorConfig) -> Self {
        let outputs = cfg.outputs.clone();
        let state = match cfg.start {
            StartState::Config => DeviceState::Config,
            StartState::Measurement => DeviceState::Measurement,
            StartState::WakeUp => DeviceState::AwaitingWakeUpAck,
        };
        Self {
            legacy_mode: cfg.legacy_mode,
            legacy_settings: cfg.legacy_settings,
            legacy_period: cfg.legacy_period,
            next_due: vec![0; outputs.len()],
            outputs,
            cfg,
            state,
            wake_up_at: 0,
            next_tick: 0,
            index: 0,
            decoder: Decoder::new(),
        }
    }

    /// The device's state.
    pub fn state(&self) -> DeviceState {
        self.state
    }

    /// Powers the device at `now`: the bytes it sends first (a WakeUp, for a device that
    /// starts with one), and, for one that starts measuring, the start of its stream.
    pub fn power_on(&mut self, now: Tick) -> Vec<u8> {
        let mut out = Vec::new();
        match self.state {
            DeviceState::AwaitingWakeUpAck => {
                self.wake_up_at = now;
                let _ = xbus::encode_frame_vec(BID_MASTER, mid::WAKE_UP, &[], &mut out);
            }
            DeviceState::Measurement => self.start_measuring(now),
            DeviceState::Config => {}
        }
        out
    }

    /// Bytes from the host at `now`: the device answers every complete frame among them (a
    /// frame may span calls).
    pub fn receive(&mut self, bytes: &[u8], now: Tick) -> Received {
        let mut frames = Vec::new();
        self.decoder
            .feed(bytes, |f| frames.push((f.mid, f.payload.to_vec())));
        let mut received = Received::default();
        for (m, payload) in frames {
            received.requests.push(m);
            self.handle(m, &payload, now, &mut received.replies);
        }
        received
    }

    /// The link to the host was made anew: a frame half received before is dropped.
    pub fn reconnected(&mut self) {
        self.decoder.clear();
    }

    /// Advances the device to `now`: the WakeUp window closes (the device then measures), and
    /// every data message due by `now` is generated, in order.
    pub fn advance(&mut self, now: Tick) -> Vec<DataMessage> {
        if self.state == DeviceState::AwaitingWakeUpAck
            && now.saturating_sub(self.wake_up_at) >= WAKE_UP_WINDOW_TICKS
        {
            self.start_measuring(now);
        }
        if self.state != DeviceState::Measurement {
            return Vec::new();
        }
        let p = self.period_ticks();
        let mut out = Vec::new();
        while self.next_tick <= now {
            if self.cfg.max_messages.is_some_and(|max| self.index >= max) {
                break;
            }
            let tick = self.next_tick;
            self.next_tick += p;
            let (frame, log) = self.message(tick);
            out.push(DataMessage { frame, log, tick });
            self.index += 1;
        }
        out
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

    fn start_measuring(&mut self, now: Tick) {
        self.state = DeviceState::Measurement;
        let p = self.period_ticks();
        self.next_tick = now.div_ceil(p) * p;
        self.next_due = vec![self.next_tick; self.outputs.len()];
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
    fn message(&mut self, tick: Tick) -> (Vec<u8>, SentMessage) {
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
                    t_measured_host_ns: 0,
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
                t_measured_host_ns: 0,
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
    fn handle(&mut self, m: u8, payload: &[u8], now: Tick, r: &mut Vec<u8>) {
        let ack = m.wrapping_add(1);
        let in_config = self.state == DeviceState::Config;
        match m {
            mid::GO_TO_CONFIG => {
                self.state = DeviceState::Config;
                Self::reply(r, ack, &[]);
            }
            mid::GO_TO_MEASUREMENT => {
                self.start_measuring(now);
                Self::reply(r, ack, &[]);
            }
            mid::WAKE_UP_ACK => {
                if self.state == DeviceState::AwaitingWakeUpAck {
                    self.state = DeviceState::Config;
                }
            }
            mid::RESET => {
                Self::reply(r, ack, &[]);
                self.wake_up_at = now;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(m: u8, payload: &[u8]) -> Vec<u8> {
        let mut f = Vec::new();
        xbus::encode_frame_vec(BID_MASTER, m, payload, &mut f).expect("a small frame");
        f
    }

    /// The frames in `bytes`: message ID and payload.
    fn frames(bytes: &[u8]) -> Vec<(u8, Vec<u8>)> {
        let mut out = Vec::new();
        Decoder::new().feed(bytes, |f| out.push((f.mid, f.payload.to_vec())));
        out
    }

    fn ticks(messages: &[DataMessage]) -> Vec<u32> {
        messages.iter().map(|m| m.log.sample_time_fine).collect()
    }

    fn measuring() -> EmulatorConfig {
        EmulatorConfig {
            start: StartState::Measurement,
            ..EmulatorConfig::default()
        }
    }

    #[test]
    fn a_measuring_device_sends_one_message_per_period_of_the_device_time_it_is_given() {
        // GIVEN a device measuring at 100 Hz (100 ticks a message), powered at tick 0
        let mut device = Device::new(measuring());
        assert!(device.power_on(0).is_empty());
        // WHEN its time advances to 0, 99 and then 350
        let first = device.advance(0);
        let none = device.advance(99);
        let next = device.advance(350);
        // THEN it sends at ticks 0, 100, 200, 300, counting its messages
        assert_eq!(ticks(&first), [0]);
        assert!(none.is_empty());
        assert_eq!(ticks(&next), [100, 200, 300]);
        let counters: Vec<u16> = next.iter().map(|m| m.log.packet_counter).collect();
        assert_eq!(counters, [1, 2, 3]);
        // AND each frame is the MTData2 of the values it logged
        let (m, payload) = frames(&next[2].frame).remove(0);
        assert_eq!(m, mid::MT_DATA2);
        let decoded = xbus::decode_mtdata2(&payload).expect("MTData2");
        assert_eq!(decoded.sample_time_fine, Some(300));
        assert_eq!(
            decoded.acceleration_mps2.map(|v| v.map(|x| x as f32)),
            next[2]
                .log
                .values
                .acceleration_mps2
                .map(|v| v.map(|x| x as f32))
        );
    }

    #[test]
    fn a_wake_up_turns_into_measurement_unless_acked_within_the_window() {
        let cfg = EmulatorConfig {
            start: StartState::WakeUp,
            ..EmulatorConfig::default()
        };
        // GIVEN a device that says WakeUp when powered at tick 1000
        let mut device = Device::new(cfg.clone());
        let hello = device.power_on(1000);
        assert_eq!(frames(&hello), [(mid::WAKE_UP, vec![])]);
        // WHEN no ack comes: it still waits 1 tick before the window closes, then measures
        assert!(device.advance(1000 + WAKE_UP_WINDOW_TICKS - 1).is_empty());
        assert_eq!(device.state(), DeviceState::AwaitingWakeUpAck);
        assert_eq!(device.advance(1000 + WAKE_UP_WINDOW_TICKS).len(), 1);
        assert_eq!(device.state(), DeviceState::Measurement);
        // AND a device acked in time stays in config mode, silent
        let mut acked = Device::new(cfg);
        acked.power_on(0);
        acked.receive(&frame(mid::WAKE_UP_ACK, &[]), 100);
        assert!(acked.advance(100_000).is_empty());
        assert_eq!(acked.state(), DeviceState::Config);
    }

    #[test]
    fn go_to_measurement_is_acked_and_the_stream_starts_at_the_next_whole_period() {
        let mut device = Device::new(EmulatorConfig::default());
        device.power_on(0);
        let received = device.receive(&frame(mid::GO_TO_MEASUREMENT, &[]), 1234);
        assert_eq!(received.requests, [mid::GO_TO_MEASUREMENT]);
        assert_eq!(
            frames(&received.replies),
            [(mid::GO_TO_MEASUREMENT + 1, vec![])]
        );
        assert!(device.advance(1299).is_empty());
        assert_eq!(ticks(&device.advance(1300)), [1300]);
    }

    #[test]
    fn a_frame_split_across_reads_is_answered_once_whole() {
        let mut device = Device::new(EmulatorConfig::default());
        let request = frame(mid::REQ_DID, &[]);
        let (a, b) = request.split_at(2);
        assert_eq!(device.receive(a, 0), Received::default());
        let received = device.receive(b, 1);
        assert_eq!(received.requests, [mid::REQ_DID]);
        let (m, payload) = frames(&received.replies).remove(0);
        assert_eq!(m, mid::REQ_DID + 1);
        assert_eq!(payload, 0x0370_0001u32.to_be_bytes());
    }

    #[test]
    fn requested_rates_become_divisors_of_the_base_rate_and_orientation_needs_a_model_with_it() {
        let e = |data_id, freq_hz| OutputConfigEntry { data_id, freq_hz };
        let mut request = Vec::new();
        messages::encode_output_configuration(
            &[
                e(data_id::PACKET_COUNTER, 10),
                e(data_id::ACCELERATION, 150),
                e(data_id::RATE_OF_TURN, 300),
            ],
            &mut request,
        )
        .expect("encodable");
        // GIVEN a device in config mode
        let mut device = Device::new(EmulatorConfig::default());
        // WHEN asked for 150 Hz and 300 Hz
        let r = device.receive(&frame(mid::SET_OUTPUT_CONFIGURATION, &request), 0);
        // THEN it applies 400/3 and 400/1 Hz, and the counter with every message
        let (m, payload) = frames(&r.replies).remove(0);
        assert_eq!(m, mid::SET_OUTPUT_CONFIGURATION + 1);
        let applied = messages::parse_output_configuration(&payload).expect("the applied outputs");
        assert_eq!(
            applied.as_slice(),
            [
                e(data_id::PACKET_COUNTER, FREQ_MAX),
                e(data_id::ACCELERATION, 133),
                e(data_id::RATE_OF_TURN, BASE_RATE_HZ),
            ]
        );
        // AND an IMU-only model refuses a quaternion with Error 0x21
        let mut imu_only = Device::new(EmulatorConfig {
            has_orientation: false,
            ..EmulatorConfig::default()
        });
        let mut quaternion = Vec::new();
        messages::encode_output_configuration(&[e(data_id::QUATERNION, 100)], &mut quaternion)
            .expect("encodable");
        let r = imu_only.receive(&frame(mid::SET_OUTPUT_CONFIGURATION, &quaternion), 0);
        assert_eq!(
            frames(&r.replies),
            [(mid::ERROR, vec![ErrorCode::InvalidParameter.code()])]
        );
    }

    #[test]
    fn the_stream_goes_silent_after_max_messages() {
        let mut device = Device::new(EmulatorConfig {
            max_messages: Some(3),
            ..measuring()
        });
        device.power_on(0);
        assert_eq!(ticks(&device.advance(10_000)), [0, 100, 200]);
        assert!(device.advance(20_000).is_empty());
    }
}
