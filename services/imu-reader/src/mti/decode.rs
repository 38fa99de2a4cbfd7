//! Xbus frames → [`ImuSample`]s: the one decode path of the live `mti` source and of
//! `attitude import xbus`.
//!
//! A message with any inertial or orientation data is a sample (its flags say which fields are
//! valid); a GNSS-only message is not, but its PacketCounter still counts, so it is never
//! mistaken for a lost sample. Whatever number format and local frame the device actually sends
//! is decoded (orientation converted to ENU by `xbus`).
//!
//! ```
//! use imu_reader::mti::decode::SampleDecoder;
//! use xbus::{mid, MtData2Sample, OutputFormat};
//! let mut dec = SampleDecoder::new(xbus_modulus());
//! # fn xbus_modulus() -> u64 { imu_reader::mti::time::STF_MODULUS_U32 }
//! let mut payload = [0u8; 256];
//! for pc in [7u16, 9] {
//!     let s = MtData2Sample { packet_counter: Some(pc), sample_time_fine: Some(u32::from(pc) * 100),
//!         acceleration_mps2: Some([0.0, 0.0, 9.81]), ..Default::default() };
//!     let n = xbus::encode_mtdata2(&s, &OutputFormat::default(), &mut payload).unwrap();
//!     let d = dec.on_frame(mid::MT_DATA2, &payload[..n], 1_000).unwrap();
//!     assert_eq!(d.sample.t_device_ns, u64::from(pc) * 100 * 100_000);
//!     assert_eq!(d.lost_before, if pc == 7 { 0 } else { 1 });
//! }
//! ```

use crate::mti::time::{CounterTracker, StfUnwrapper, NS_PER_TICK};
use shared::{ImuSample, SampleFlags};
use xbus::legacy::LegacyConfig;
use xbus::messages::{parse_configuration, PERIOD_TICKS_PER_S};
use xbus::{decode_mtdata, decode_mtdata2_lenient, mid, MtData2Sample};

/// What the decoder saw, for health and logs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// MTData2 messages.
    pub mtdata2: u64,
    /// Legacy MTData messages.
    pub mtdata: u64,
    /// Messages that became samples.
    pub samples: u64,
    /// Data messages without inertial or orientation data (GNSS-only).
    pub not_samples: u64,
    /// Data messages with malformed packets (the rest of the message was kept).
    pub malformed: u64,
    /// Legacy MTData that arrived before any Configuration said its layout (dropped).
    pub legacy_without_layout: u64,
    /// Messages the PacketCounter says were missed.
    pub counter_lost: u64,
}

/// One decoded sample and the samples missed just before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// The sample (`seq` 0; `t_host_ns` = the host read time given).
    pub sample: ImuSample,
    /// Samples missed just before it.
    pub lost_before: u64,
}

/// Turns data frames into samples, keeping device time and gap state across frames.
#[derive(Debug, Clone)]
pub struct SampleDecoder {
    stf: StfUnwrapper,
    counter: CounterTracker,
    legacy: Option<LegacyConfig>,
    /// Legacy sample period, units of 1/115200 s.
    legacy_period: u64,
    legacy_counter_wraps: u64,
    legacy_counter_last: Option<u16>,
    pending_lost: u64,
    period_ticks: Option<u64>,
    period_fixed: bool,
    last_sample_ticks: Option<u64>,
    first_host_ns: Option<u64>,
    stats: DecodeStats,
}

impl SampleDecoder {
    /// A decoder for a device whose SampleTimeFine wraps at `stf_modulus` ticks.
    pub fn new(stf_modulus: u64) -> Self {
        Self {
            stf: StfUnwrapper::new(stf_modulus),
            counter: CounterTracker::default(),
            legacy: None,
            legacy_period: 1152,
            legacy_counter_wraps: 0,
            legacy_counter_last: None,
            pending_lost: 0,
            period_ticks: None,
            period_fixed: false,
            last_sample_ticks: None,
            first_host_ns: None,
            stats: DecodeStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Sets the nominal output rate (from the applied configuration): used to turn DeltaQ /
    /// DeltaV into rates and to estimate losses where there is no PacketCounter.
    pub fn set_rate_hz(&mut self, hz: f64) {
        if hz > 0.0 && hz.is_finite() {
            self.period_ticks = Some(((1e4 / hz).round() as u64).max(1));
            self.period_fixed = true;
        }
    }

    /// The layout of legacy MTData and its sample period (1/115200 s units).
    pub fn set_legacy(&mut self, cfg: LegacyConfig, period: u16) {
        self.legacy = Some(cfg);
        self.legacy_period = u64::from(period.max(1));
    }

    /// The legacy layout in use, if any.
    pub fn legacy(&self) -> Option<LegacyConfig> {
        self.legacy
    }

    /// The device was reconfigured: it did not measure in config mode, so the next sample has
    /// nothing lost before it by the counter (time still shows the pause).
    pub fn restart(&mut self) {
        self.counter.forget();
        self.legacy_counter_last = None;
        self.pending_lost = 0;
        self.last_sample_ticks = None;
    }

    /// Decodes one frame read at host time `t_host_ns`; `Some` when it is a sample.
    pub fn on_frame(&mut self, mid: u8, payload: &[u8], t_host_ns: u64) -> Option<Decoded> {
        self.first_host_ns.get_or_insert(t_host_ns);
        match mid {
            mid::MT_DATA2 => self.on_mtdata2(payload, t_host_ns),
            mid::MT_DATA => self.on_mtdata(payload, t_host_ns),
            mid::CONFIGURATION => {
                // A Configuration in a stream (start-up of a 10/100-series device, an .mtb
                // header) says how to parse legacy MTData that may follow.
                if let Ok(c) = parse_configuration(payload) {
                    self.set_legacy(LegacyConfig::from_configuration(&c), c.sample_period);
                }
                None
            }
            _ => None,
        }
    }

    fn host_relative_ns(&self, t_host_ns: u64) -> u64 {
        t_host_ns.saturating_sub(self.first_host_ns.unwrap_or(t_host_ns))
    }

    fn on_mtdata2(&mut self, payload: &[u8], t_host_ns: u64) -> Option<Decoded> {
        self.stats.mtdata2 += 1;
        let (m, err) = decode_mtdata2_lenient(payload);
        if err.is_some() {
            self.stats.malformed += 1;
        }
        if let Some(pc) = m.packet_counter {
            let lost = self.counter.lost_before(pc);
            self.stats.counter_lost += lost;
            self.pending_lost += lost;
        }
        let ticks = m.sample_time_fine.map(|raw| self.stf.unwrap_ticks(raw));
        if !is_sample(&m) {
            self.stats.not_samples += 1;
            return None;
        }
        if m.packet_counter.is_none() {
            self.pending_lost += self.lost_by_time(ticks);
        }
        if let (Some(t), Some(last)) = (ticks, self.last_sample_ticks) {
            if !self.period_fixed && t > last {
                let dt = t - last;
                self.period_ticks = Some(self.period_ticks.map_or(dt, |p| p.min(dt)));
            }
        }
        if ticks.is_some() {
            self.last_sample_ticks = ticks;
        }
        let t_device_ns = match ticks {
            Some(t) => t.saturating_mul(NS_PER_TICK),
            None => self.host_relative_ns(t_host_ns),
        };
        let sample = self.sample_from_mtdata2(&m, t_device_ns, t_host_ns);
        self.stats.samples += 1;
        Some(Decoded {
            sample,
            lost_before: std::mem::take(&mut self.pending_lost),
        })
    }

    /// Samples missed before a sample at `ticks` when no PacketCounter says (time jump / period).
    fn lost_by_time(&self, ticks: Option<u64>) -> u64 {
        match (ticks, self.last_sample_ticks, self.period_ticks) {
            (Some(t), Some(last), Some(p)) if t > last && t - last > p + p / 2 => {
                (t - last + p / 2) / p - 1
            }
            _ => 0,
        }
    }

    fn period_s(&self) -> Option<f64> {
        self.period_ticks.map(|p| p as f64 / 1e4)
    }

    fn sample_from_mtdata2(
        &self,
        m: &MtData2Sample,
        t_device_ns: u64,
        t_host_ns: u64,
    ) -> ImuSample {
        let mut s = ImuSample {
            t_device_ns,
            t_host_ns,
            ..ImuSample::default()
        };
        let acc = m.acceleration_mps2.or(m.acceleration_hr_mps2).or_else(|| {
            let dt = self.period_s()?;
            m.delta_v_mps.map(|dv| dv.map(|v| v / dt))
        });
        if let Some(a) = acc {
            s.acc_mps2 = a;
            s.flags |= SampleFlags::ACC;
        }
        let gyro = m
            .rate_of_turn_radps
            .or(m.rate_of_turn_hr_radps)
            .or_else(|| Some(rate_from_delta_q(m.delta_q?, self.period_s()?)));
        if let Some(g) = gyro {
            s.gyro_radps = g;
            s.flags |= SampleFlags::GYRO;
        }
        if let Some(mag) = m.magnetic_field_au {
            s.mag_au = mag;
            s.flags |= SampleFlags::MAG;
        }
        if let Some(q) = m.orientation_quat() {
            s.reference_q = q;
            s.flags |= SampleFlags::REFERENCE;
        }
        if let Some(t) = m.temperature_c {
            s.temperature_c = t;
            s.flags |= SampleFlags::TEMPERATURE;
        }
        if let Some(w) = m.status_word {
            s.status_word = w;
            s.flags |= SampleFlags::STATUS;
        }
        s
    }

    fn on_mtdata(&mut self, payload: &[u8], t_host_ns: u64) -> Option<Decoded> {
        self.stats.mtdata += 1;
        let Some(cfg) = self.legacy else {
            self.stats.legacy_without_layout += 1;
            return None;
        };
        let Ok(m) = decode_mtdata(payload, &cfg) else {
            self.stats.malformed += 1;
            return None;
        };
        let mut t_device_ns = self.host_relative_ns(t_host_ns);
        if let Some(pc) = m.sample_counter {
            let lost = self.counter.lost_before(pc);
            self.stats.counter_lost += lost;
            self.pending_lost += lost;
            if let Some(last) = self.legacy_counter_last {
                if pc < last && last - pc > 0x8000 {
                    self.legacy_counter_wraps += 1;
                }
            }
            self.legacy_counter_last = Some(pc);
            let count = u128::from(self.legacy_counter_wraps * 65_536 + u64::from(pc));
            let ns = count * u128::from(self.legacy_period) * 1_000_000_000
                / u128::from(PERIOD_TICKS_PER_S);
            t_device_ns = u64::try_from(ns).unwrap_or(u64::MAX);
        }
        let mut s = ImuSample {
            t_device_ns,
            t_host_ns,
            ..ImuSample::default()
        };
        if let Some(a) = m.acceleration_mps2 {
            s.acc_mps2 = a;
            s.flags |= SampleFlags::ACC;
        }
        if let Some(g) = m.rate_of_turn_radps {
            s.gyro_radps = g;
            s.flags |= SampleFlags::GYRO;
        }
        if let Some(mag) = m.magnetic_field_au {
            s.mag_au = mag;
            s.flags |= SampleFlags::MAG;
        }
        let q = m
            .quaternion
            .or_else(|| m.rotation_matrix.map(xbus::orientation::matrix_to_quat))
            .or_else(|| m.euler_deg.map(xbus::orientation::euler_deg_to_quat));
        if let Some(q) = q {
            s.reference_q = q;
            s.flags |= SampleFlags::REFERENCE;
        }
        if let Some(t) = m.temperature_c {
            s.temperature_c = t;
            s.flags |= SampleFlags::TEMPERATURE;
        }
        if let Some(st) = m.status {
            s.status_word = u32::from(st);
            s.flags |= SampleFlags::STATUS;
        }
        if s.flags
            .difference(SampleFlags::STATUS | SampleFlags::TEMPERATURE)
            .is_empty()
        {
            self.stats.not_samples += 1;
            return None;
        }
        self.stats.samples += 1;
        Some(Decoded {
            sample: s,
            lost_before: std::mem::take(&mut self.pending_lost),
        })
    }
}

/// Any inertial or orientation data.
fn is_sample(m: &MtData2Sample) -> bool {
    m.acceleration_mps2.is_some()
        || m.acceleration_hr_mps2.is_some()
        || m.rate_of_turn_radps.is_some()
        || m.rate_of_turn_hr_radps.is_some()
        || m.magnetic_field_au.is_some()
        || m.delta_v_mps.is_some()
        || m.delta_q.is_some()
        || m.orientation_quat().is_some()
}

/// Mean angular rate over `dt_s` from an orientation increment (w, x, y, z), rad/s.
fn rate_from_delta_q(dq: [f64; 4], dt_s: f64) -> [f64; 3] {
    let v = [dq[1], dq[2], dq[3]];
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n == 0.0 || dt_s <= 0.0 {
        return [0.0; 3];
    }
    let angle = 2.0 * n.atan2(dq[0]);
    v.map(|c| c / n * angle / dt_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mti::time::STF_MODULUS_U32;
    use xbus::mtdata2::GnssPvt;
    use xbus::OutputFormat;

    fn frame(s: &MtData2Sample) -> Vec<u8> {
        let mut p = vec![0u8; 2048];
        let n = xbus::encode_mtdata2(s, &OutputFormat::default(), &mut p).unwrap();
        p.truncate(n);
        p
    }

    fn inertial(pc: u16, stf: u32) -> MtData2Sample {
        MtData2Sample {
            packet_counter: Some(pc),
            sample_time_fine: Some(stf),
            acceleration_mps2: Some([0.5, -0.25, 9.75]),
            rate_of_turn_radps: Some([0.125, 0.0, -0.5]),
            ..Default::default()
        }
    }

    #[test]
    fn gnss_only_messages_are_not_samples_and_not_losses() {
        let mut d = SampleDecoder::new(STF_MODULUS_U32);
        assert!(d
            .on_frame(mid::MT_DATA2, &frame(&inertial(1, 100)), 5)
            .is_some());
        let gnss = MtData2Sample {
            packet_counter: Some(2),
            sample_time_fine: Some(50),
            gnss_pvt: Some(GnssPvt::default()),
            ..Default::default()
        };
        assert!(d.on_frame(mid::MT_DATA2, &frame(&gnss), 6).is_none());
        let next = d
            .on_frame(mid::MT_DATA2, &frame(&inertial(3, 200)), 7)
            .unwrap();
        assert_eq!(next.lost_before, 0);
        assert_eq!(next.sample.t_device_ns, 200 * 100_000);
        assert_eq!(next.sample.t_host_ns, 7);
        assert_eq!(d.stats().not_samples, 1);
        assert!(next.sample.has(SampleFlags::ACC | SampleFlags::GYRO));
        assert!(!next.sample.has(SampleFlags::MAG));
    }

    #[test]
    fn orientation_and_magnetic_field_set_their_flags() {
        let mut d = SampleDecoder::new(STF_MODULUS_U32);
        let s = MtData2Sample {
            quaternion: Some([0.5, 0.5, 0.5, 0.5]),
            magnetic_field_au: Some([0.25, 0.5, -0.75]),
            status_word: Some(3),
            ..inertial(1, 1)
        };
        let got = d.on_frame(mid::MT_DATA2, &frame(&s), 0).unwrap().sample;
        assert!(got.has(SampleFlags::REFERENCE | SampleFlags::MAG | SampleFlags::STATUS));
        assert_eq!(got.reference_q, [0.5, 0.5, 0.5, 0.5]);
        assert_eq!(got.mag_au, [0.25, 0.5, -0.75]);
        assert_eq!(got.status_word, 3);
    }

    #[test]
    fn without_a_counter_losses_are_estimated_from_time() {
        let mut d = SampleDecoder::new(STF_MODULUS_U32);
        d.set_rate_hz(100.0);
        for (stf, lost) in [(1000, 0), (1100, 0), (1500, 3), (1600, 0)] {
            let s = MtData2Sample {
                packet_counter: None,
                ..inertial(0, stf)
            };
            assert_eq!(
                d.on_frame(mid::MT_DATA2, &frame(&s), 0)
                    .unwrap()
                    .lost_before,
                lost
            );
        }
    }

    #[test]
    fn delta_q_and_delta_v_become_rates_at_the_known_rate() {
        let mut d = SampleDecoder::new(STF_MODULUS_U32);
        d.set_rate_hz(100.0);
        let half = 0.01f64 / 2.0; // 1 rad/s about z over 10 ms
        let s = MtData2Sample {
            packet_counter: Some(1),
            sample_time_fine: Some(0),
            delta_q: Some([half.cos(), 0.0, 0.0, half.sin()]),
            delta_v_mps: Some([0.0, 0.0, 0.0981]),
            ..Default::default()
        };
        let got = d.on_frame(mid::MT_DATA2, &frame(&s), 0).unwrap().sample;
        assert!(
            (got.gyro_radps[2] - 1.0).abs() < 1e-6,
            "{:?}",
            got.gyro_radps
        );
        assert!((got.acc_mps2[2] - 9.81).abs() < 1e-5, "{:?}", got.acc_mps2);
    }

    #[test]
    fn a_counter_gap_is_reported_with_the_next_sample() {
        let mut d = SampleDecoder::new(STF_MODULUS_U32);
        d.on_frame(mid::MT_DATA2, &frame(&inertial(65534, 0)), 0);
        let got = d
            .on_frame(mid::MT_DATA2, &frame(&inertial(3, 500)), 0)
            .unwrap();
        assert_eq!(got.lost_before, 4);
        d.restart();
        let got = d
            .on_frame(mid::MT_DATA2, &frame(&inertial(9000, 900)), 0)
            .unwrap();
        assert_eq!(got.lost_before, 0);
    }
}
