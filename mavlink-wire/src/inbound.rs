//! A flight controller's IMU messages as the pipeline's samples.
//!
//! `HIGHRES_IMU` (#105: SI units, µs time) is taken when the autopilot sends it; otherwise
//! `SCALED_IMU` (#26: mG, mrad/s, mgauss, ms time) or `RAW_IMU` (#27, which ArduPilot fills in
//! the same units as `SCALED_IMU`). Once a better message has been seen the others are ignored.
//! Axes go from FRD to FLU ([`shared::frames::frd_to_flu`]); device time is the message's own
//! time stamp.
//!
//! Gaps: every frame the followed sender (system and component of the IMU messages) sends has
//! a sequence number one more than the last. Packets missing before an IMU message are lost
//! samples, as many as the message's time stamp shows (the lost packets may have been other
//! messages: at most as many samples as packets are counted, and none when no packet is
//! missing).
//!
//! ```
//! use mavlink_wire::inbound::ImuStream;
//! use mavlink_wire::codec::{Decoder, Encoder};
//! use mavlink_wire::dialect::{MavMessage, HIGHRES_IMU_DATA};
//! let mut fc = Encoder::new(1, 1);
//! let imu = |t| MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA { time_usec: t, zacc: -9.8, ..Default::default() });
//! let mut dec = Decoder::default();
//! dec.push(fc.encode(&imu(5_000)));
//! let mut stream = ImuStream::new(0);
//! let (sample, lost) = stream.on_frame(&dec.next_frame().unwrap()).unwrap();
//! assert_eq!((sample.t_device_ns, sample.acc_mps2[2] as f32, lost), (5_000_000, 9.8, 0));
//! ```

use crate::codec::Frame;
use crate::dialect::{
    HighresImuUpdatedFlags, MavCmd, MavMessage, COMMAND_LONG_DATA, HIGHRES_IMU_DATA, RAW_IMU_DATA,
    SCALED_IMU_DATA,
};
use shared::frames::{frd_to_flu, STANDARD_GRAVITY_MPS2};
use shared::{ImuSample, SampleFlags};

/// The IMU messages, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum ImuMessage {
    /// `HIGHRES_IMU` (#105).
    Highres,
    /// `SCALED_IMU` (#26).
    Scaled,
    /// `RAW_IMU` (#27).
    Raw,
}

impl ImuMessage {
    /// The MAVLink message id.
    pub fn id(self) -> u32 {
        match self {
            Self::Highres => 105,
            Self::Scaled => 26,
            Self::Raw => 27,
        }
    }

    /// The MAVLink name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Highres => "HIGHRES_IMU",
            Self::Scaled => "SCALED_IMU",
            Self::Raw => "RAW_IMU",
        }
    }
}

/// What the stream did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamCounters {
    /// IMU messages turned into samples.
    pub samples: u64,
    /// IMU messages ignored (another IMU id, a worse message than one already seen, another
    /// sender).
    pub ignored: u64,
    /// Jumps in the sender's sequence number.
    pub sequence_gaps: u64,
    /// Packets those jumps skipped.
    pub packets_missing: u64,
}

/// Follows one sender's IMU stream.
#[derive(Debug, Clone)]
pub struct ImuStream {
    imu_id: u8,
    best: Option<ImuMessage>,
    sender: Option<(u8, u8)>,
    last_sequence: Option<u8>,
    missing_since_sample: u64,
    last_t_ns: Option<u64>,
    interval_ns: Option<u64>,
    counters: StreamCounters,
}

fn v3(x: f32, y: f32, z: f32) -> [f64; 3] {
    [f64::from(x), f64::from(y), f64::from(z)]
}

fn scaled(x: i16, y: i16, z: i16, unit: f64) -> [f64; 3] {
    [
        f64::from(x) * unit,
        f64::from(y) * unit,
        f64::from(z) * unit,
    ]
}

impl ImuStream {
    /// Follows IMU `imu_id` (0 = the first IMU; `HIGHRES_IMU.id`, `RAW_IMU.id`).
    pub fn new(imu_id: u8) -> Self {
        Self {
            imu_id,
            best: None,
            sender: None,
            last_sequence: None,
            missing_since_sample: 0,
            last_t_ns: None,
            interval_ns: None,
            counters: StreamCounters::default(),
        }
    }

    /// What the stream did so far.
    pub fn counters(&self) -> StreamCounters {
        self.counters
    }

    /// The IMU message the samples come from, once one was seen.
    pub fn message(&self) -> Option<ImuMessage> {
        self.best
    }

    /// The system and component the samples come from, once one was seen.
    pub fn sender(&self) -> Option<(u8, u8)> {
        self.sender
    }

    /// Accounts for one frame; gives the sample (body FLU, SI, `seq` and `t_host_ns` unset)
    /// and the samples lost just before it when the frame is an IMU message of the stream.
    pub fn on_frame(&mut self, frame: &Frame) -> Option<(ImuSample, u64)> {
        let from = (frame.system_id, frame.component_id);
        let imu = frame.message.as_ref().and_then(|m| self.convert(m));
        if self.sender.is_none() && imu.is_some() {
            self.sender = Some(from);
        }
        if self.sender != Some(from) {
            if imu.is_some() {
                self.counters.ignored += 1;
            }
            return None;
        }
        if let Some(last) = self.last_sequence {
            let missing = u64::from(frame.sequence.wrapping_sub(last).wrapping_sub(1));
            if missing > 0 {
                self.counters.sequence_gaps += 1;
                self.counters.packets_missing += missing;
                self.missing_since_sample += missing;
            }
        }
        self.last_sequence = Some(frame.sequence);
        let (kind, sample) = imu?;
        match self.best {
            Some(best) if kind > best => {
                self.counters.ignored += 1;
                return None;
            }
            Some(best) if kind < best => {
                tracing::info!("IMU samples now from {} (was {})", kind.name(), best.name());
                self.best = Some(kind);
            }
            Some(_) => {}
            None => self.best = Some(kind),
        }
        let lost = self.lost_before(sample.t_device_ns);
        self.counters.samples += 1;
        Some((sample, lost))
    }

    /// Samples lost before one at `t_ns`: none without a missing packet; else as many as the
    /// time stamp shows at the last gap-free interval, at most the packets missing (unless the
    /// outage was longer than the 8-bit sequence can count).
    fn lost_before(&mut self, t_ns: u64) -> u64 {
        let missing = std::mem::take(&mut self.missing_since_sample);
        let dt = self.last_t_ns.map(|last| t_ns.saturating_sub(last));
        self.last_t_ns = Some(t_ns);
        if missing == 0 {
            if let Some(dt) = dt.filter(|&dt| dt > 0) {
                self.interval_ns = Some(dt);
            }
            return 0;
        }
        match (dt, self.interval_ns) {
            (Some(dt), Some(interval)) => {
                let by_time = ((dt as f64 / interval as f64).round() as u64).saturating_sub(1);
                if by_time > 255 {
                    by_time
                } else {
                    by_time.min(missing)
                }
            }
            _ => missing,
        }
    }

    /// The sample an IMU message gives, if it is one this stream takes.
    fn convert(&self, msg: &MavMessage) -> Option<(ImuMessage, ImuSample)> {
        let mut s = ImuSample {
            flags: SampleFlags::ACC | SampleFlags::GYRO,
            ..ImuSample::default()
        };
        let kind = match msg {
            MavMessage::HIGHRES_IMU(m) => {
                if m.id != self.imu_id {
                    return None;
                }
                highres(m, &mut s);
                ImuMessage::Highres
            }
            MavMessage::SCALED_IMU(m) => {
                if self.imu_id != 0 {
                    return None;
                }
                scaled_imu(m, &mut s);
                ImuMessage::Scaled
            }
            MavMessage::RAW_IMU(m) => {
                if m.id != self.imu_id {
                    return None;
                }
                raw_imu(m, &mut s);
                ImuMessage::Raw
            }
            _ => return None,
        };
        Some((kind, s))
    }
}

fn highres(m: &HIGHRES_IMU_DATA, s: &mut ImuSample) {
    s.t_device_ns = m.time_usec.saturating_mul(1000);
    s.acc_mps2 = frd_to_flu(v3(m.xacc, m.yacc, m.zacc));
    s.gyro_radps = frd_to_flu(v3(m.xgyro, m.ygyro, m.zgyro));
    let mag_bits = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XMAG
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YMAG
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZMAG;
    if m.fields_updated.intersects(mag_bits) {
        // Gauss: the filters use the field's direction and its size relative to its own mean.
        s.mag_au = frd_to_flu(v3(m.xmag, m.ymag, m.zmag));
        s.flags |= SampleFlags::MAG;
    }
    if m.fields_updated
        .contains(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE)
    {
        s.temperature_c = f64::from(m.temperature);
        s.flags |= SampleFlags::TEMPERATURE;
    }
}

/// mG, mrad/s, mgauss (and c°C) as `SCALED_IMU` and ArduPilot's `RAW_IMU` carry them.
fn milli_units(
    acc: (i16, i16, i16),
    gyro: (i16, i16, i16),
    mag: (i16, i16, i16),
    temperature_cdeg: i16,
    s: &mut ImuSample,
) {
    s.acc_mps2 = frd_to_flu(scaled(acc.0, acc.1, acc.2, STANDARD_GRAVITY_MPS2 * 1e-3));
    s.gyro_radps = frd_to_flu(scaled(gyro.0, gyro.1, gyro.2, 1e-3));
    if mag != (0, 0, 0) {
        s.mag_au = frd_to_flu(scaled(mag.0, mag.1, mag.2, 1e-3));
        s.flags |= SampleFlags::MAG;
    }
    // 0 means "not sent" in these messages; 1 stands for a true 0.
    if temperature_cdeg != 0 {
        s.temperature_c = f64::from(temperature_cdeg) * 0.01;
        s.flags |= SampleFlags::TEMPERATURE;
    }
}

fn scaled_imu(m: &SCALED_IMU_DATA, s: &mut ImuSample) {
    s.t_device_ns = u64::from(m.time_boot_ms) * 1_000_000;
    milli_units(
        (m.xacc, m.yacc, m.zacc),
        (m.xgyro, m.ygyro, m.zgyro),
        (m.xmag, m.ymag, m.zmag),
        m.temperature,
        s,
    );
}

fn raw_imu(m: &RAW_IMU_DATA, s: &mut ImuSample) {
    s.t_device_ns = m.time_usec.saturating_mul(1000);
    milli_units(
        (m.xacc, m.yacc, m.zacc),
        (m.xgyro, m.ygyro, m.zgyro),
        (m.xmag, m.ymag, m.zmag),
        m.temperature,
        s,
    );
}

/// `COMMAND_LONG` `MAV_CMD_SET_MESSAGE_INTERVAL`: ask `target` to send `message` every
/// `interval_us` µs.
pub fn set_message_interval(target: (u8, u8), message: ImuMessage, interval_us: f32) -> MavMessage {
    command(
        target,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        message,
        interval_us,
    )
}

/// `COMMAND_LONG` `MAV_CMD_GET_MESSAGE_INTERVAL`: ask `target` which interval it applies to
/// `message` (it answers `MESSAGE_INTERVAL`). Deprecated in favour of `MAV_CMD_REQUEST_MESSAGE`,
/// but the form both PX4 and ArduPilot answer.
pub fn get_message_interval(target: (u8, u8), message: ImuMessage) -> MavMessage {
    #[allow(deprecated)]
    command(target, MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL, message, 0.0)
}

fn command(target: (u8, u8), cmd: MavCmd, message: ImuMessage, param2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: target.0,
        target_component: target.1,
        command: cmd,
        confirmation: 0,
        param1: message.id() as f32,
        param2,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Encoder;
    use crate::dialect::HEARTBEAT_DATA;

    fn frame(enc: &mut Encoder, msg: MavMessage) -> Frame {
        let mut dec = crate::codec::Decoder::default();
        dec.push(enc.encode(&msg));
        dec.next_frame().unwrap()
    }

    fn imu(t_us: u64) -> MavMessage {
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: t_us,
            xacc: 1.0,
            yacc: 2.0,
            zacc: -9.0,
            xgyro: 0.1,
            ygyro: 0.2,
            zgyro: 0.3,
            ..Default::default()
        })
    }

    #[test]
    fn highres_imu_becomes_a_flu_sample_with_device_time_from_time_usec() {
        let mut fc = Encoder::new(1, 1);
        let mut stream = ImuStream::new(0);
        let (s, lost) = stream.on_frame(&frame(&mut fc, imu(1_234_567))).unwrap();
        assert_eq!(s.t_device_ns, 1_234_567_000);
        assert_eq!(s.acc_mps2, [1.0, -2.0, 9.0]);
        assert_eq!(
            s.gyro_radps,
            [0.1f32 as f64, -(0.2f32 as f64), -(0.3f32 as f64)]
        );
        assert_eq!(lost, 0);
        assert!(!s.has(SampleFlags::MAG));
    }

    #[test]
    fn scaled_imu_is_converted_from_milli_g_and_milli_rad() {
        let mut fc = Encoder::new(1, 1);
        let msg = MavMessage::SCALED_IMU(SCALED_IMU_DATA {
            time_boot_ms: 250,
            xacc: 0,
            yacc: 0,
            zacc: -1000,
            xgyro: 100,
            ygyro: -200,
            zgyro: 0,
            xmag: 200,
            ymag: 0,
            zmag: 400,
            temperature: 2150,
        });
        let (s, _) = ImuStream::new(0).on_frame(&frame(&mut fc, msg)).unwrap();
        assert_eq!(s.t_device_ns, 250_000_000);
        assert!((s.acc_mps2[2] - STANDARD_GRAVITY_MPS2).abs() < 1e-12);
        assert_eq!(s.gyro_radps, [0.1, 0.2, 0.0]);
        assert!(s.has(SampleFlags::MAG) && s.has(SampleFlags::TEMPERATURE));
        assert_eq!(s.mag_au, [0.2, 0.0, -0.4]);
        assert!((s.temperature_c - 21.5).abs() < 1e-12);
    }

    #[test]
    fn one_dropped_imu_message_is_one_lost_sample() {
        let mut fc = Encoder::new(1, 1);
        let mut stream = ImuStream::new(0);
        let mut lost = Vec::new();
        for i in 0..10u64 {
            let f = frame(&mut fc, imu(i * 5_000));
            if i == 6 {
                continue; // lost on the way
            }
            lost.push(stream.on_frame(&f).unwrap().1);
        }
        assert_eq!(lost, [0, 0, 0, 0, 0, 0, 1, 0, 0]);
        assert_eq!(stream.counters().sequence_gaps, 1);
    }

    #[test]
    fn a_lost_heartbeat_between_imu_messages_loses_no_sample() {
        let mut fc = Encoder::new(1, 1);
        let mut stream = ImuStream::new(0);
        let mut lost = Vec::new();
        for i in 0..6u64 {
            lost.push(stream.on_frame(&frame(&mut fc, imu(i * 5_000))).unwrap().1);
            let hb = frame(&mut fc, MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
            if i != 3 {
                assert!(stream.on_frame(&hb).is_none());
            }
        }
        assert_eq!(lost, [0; 6]);
        assert_eq!(stream.counters().packets_missing, 1);
    }

    #[test]
    fn once_highres_imu_is_seen_the_scaled_messages_are_ignored() {
        let mut fc = Encoder::new(1, 1);
        let mut stream = ImuStream::new(0);
        let scaled = || {
            MavMessage::SCALED_IMU(SCALED_IMU_DATA {
                time_boot_ms: 1,
                ..Default::default()
            })
        };
        assert!(stream.on_frame(&frame(&mut fc, scaled())).is_some());
        assert!(stream.on_frame(&frame(&mut fc, imu(2_000))).is_some());
        assert!(stream.on_frame(&frame(&mut fc, scaled())).is_none());
        assert_eq!(stream.message(), Some(ImuMessage::Highres));
    }

    #[test]
    fn another_sender_and_another_imu_are_not_followed() {
        let mut fc = Encoder::new(1, 1);
        let mut other = Encoder::new(2, 1);
        let mut stream = ImuStream::new(0);
        assert!(stream.on_frame(&frame(&mut fc, imu(0))).is_some());
        assert!(stream.on_frame(&frame(&mut other, imu(0))).is_none());
        let second_imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            id: 1,
            ..Default::default()
        });
        assert!(stream.on_frame(&frame(&mut fc, second_imu)).is_none());
        assert_eq!(stream.counters().ignored, 1);
    }

    #[test]
    fn the_interval_command_names_the_message_and_the_interval() {
        let MavMessage::COMMAND_LONG(c) = set_message_interval((1, 1), ImuMessage::Highres, 5000.0)
        else {
            panic!()
        };
        assert_eq!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
        assert_eq!((c.param1, c.param2, c.target_system), (105.0, 5000.0, 1));
    }
}
