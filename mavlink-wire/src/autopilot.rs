//! [`Autopilot`]: which sender on a link is the vehicle's autopilot, and when it rebooted.
//!
//! A link can carry more than the autopilot: a ground station, a second vehicle, a stranger on
//! the network. Samples are taken from the configured autopilot only (its system id, 1 as PX4
//! and ArduPilot ship, and its component, `MAV_COMP_ID_AUTOPILOT1`); an IMU message of any
//! other sender is counted and its sender named once in the log, with the setting that would
//! make it the autopilot.
//!
//! A reboot: the autopilot's time stamps are its time since boot, and its frame sequence
//! number starts from 0 at boot. After a sample of the autopilot's, the next one starts a new
//! boot when
//!
//! - its time went back by more than [`REBOOT_BACK`] to within [`NEAR_BOOT`] of a boot (a time
//!   stamp that only went back, far from a boot, is a clock fault the fuser's harness handles);
//! - or the autopilot was silent for at least [`REBOOT_SILENCE`] and its clock is younger than
//!   the silence (it started while nothing came: an autopilot up for a second only, too);
//! - or its sequence number started again from 0 (not a wrap from 255) and its time went back.
//!
//! ```
//! use mavlink_wire::autopilot::Autopilot;
//! use mavlink_wire::codec::{Decoder, Encoder};
//! use mavlink_wire::dialect::{MavMessage, HIGHRES_IMU_DATA};
//! use std::time::Instant;
//! let mut ap = Autopilot::new(1, 1);
//! let mut stranger = Encoder::new(77, 1);
//! let mut dec = Decoder::default();
//! dec.push(stranger.encode(&MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA::default())));
//! assert!(!ap.admit(&dec.next_frame().unwrap(), Instant::now()));
//! assert_eq!(ap.ignored(), 1);
//! assert!(!ap.rebooted(30_000_000_000) && ap.rebooted(1_000_000));
//! ```

use crate::codec::Frame;
use crate::inbound::ImuMessage;
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// A time stamp this far back is a restarted clock (near a boot) …
pub const REBOOT_BACK: Duration = Duration::from_secs(1);
/// … when it is within this of a boot: an autopilot streams within seconds of power-up.
pub const NEAR_BOOT: Duration = Duration::from_secs(60);
/// A silence this long, after which the clock is younger than the silence, was a reboot.
pub const REBOOT_SILENCE: Duration = Duration::from_millis(500);
/// Strangers named in the log, at most (each once).
const MAX_NAMED: usize = 64;

/// The autopilot of one link.
#[derive(Debug, Clone)]
pub struct Autopilot {
    system_id: u8,
    component_id: u8,
    named: BTreeSet<(u8, u8)>,
    ignored: u64,
    last_frame_at: Option<Instant>,
    last_sequence: Option<u8>,
    sequence_restarted: bool,
    silence_before_sample: Duration,
    last_t_ns: Option<u64>,
    reboots: u64,
}

impl Autopilot {
    /// The autopilot is `system_id`, component `component_id`.
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            named: BTreeSet::new(),
            ignored: 0,
            last_frame_at: None,
            last_sequence: None,
            sequence_restarted: false,
            silence_before_sample: Duration::ZERO,
            last_t_ns: None,
            reboots: 0,
        }
    }

    /// Its system and component.
    pub fn target(&self) -> (u8, u8) {
        (self.system_id, self.component_id)
    }

    /// IMU messages of other senders, ignored.
    pub fn ignored(&self) -> u64 {
        self.ignored
    }

    /// Reboots seen.
    pub fn reboots(&self) -> u64 {
        self.reboots
    }

    /// Whether `frame`, received at `now`, is the autopilot's (and then accounts for it); a
    /// stranger's IMU message is counted, and its sender named once.
    pub fn admit(&mut self, frame: &Frame, now: Instant) -> bool {
        if (frame.system_id, frame.component_id) != self.target() {
            self.stranger(frame);
            return false;
        }
        if let Some(last) = self.last_frame_at {
            self.silence_before_sample = self.silence_before_sample.max(now - last);
        }
        self.last_frame_at = Some(now);
        if frame.sequence == 0 && self.last_sequence.is_some_and(|s| s != 255) {
            self.sequence_restarted = true;
        }
        self.last_sequence = Some(frame.sequence);
        true
    }

    fn stranger(&mut self, frame: &Frame) {
        let imu = [ImuMessage::Highres, ImuMessage::Scaled, ImuMessage::Raw]
            .into_iter()
            .find(|m| m.id() == frame.message_id);
        let Some(imu) = imu else {
            return;
        };
        self.ignored += 1;
        let from = (frame.system_id, frame.component_id);
        if self.named.len() >= MAX_NAMED || !self.named.insert(from) {
            return;
        }
        let name = imu.name();
        if from.0 == self.system_id {
            tracing::warn!(
                "{name} from system {} component {} ignored; set autopilot_component_id = {} if \
                 that is the autopilot",
                from.0,
                from.1,
                from.1
            );
        } else {
            tracing::warn!(
                "{name} from system {} ignored; set system_id = {} if that is the autopilot",
                from.0,
                from.0
            );
        }
    }

    /// At each sample of the autopilot's, its device time: whether the autopilot rebooted
    /// since the last one (see the module's documentation).
    pub fn rebooted(&mut self, t_device_ns: u64) -> bool {
        let silence = std::mem::take(&mut self.silence_before_sample);
        let sequence_restarted = std::mem::take(&mut self.sequence_restarted);
        let Some(last_ns) = self.last_t_ns.replace(t_device_ns) else {
            return false;
        };
        let ns = |d: Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        let back_ns = last_ns.saturating_sub(t_device_ns);
        let clock_restarted = back_ns > ns(REBOOT_BACK) && t_device_ns < ns(NEAR_BOOT);
        let booted_while_silent = silence >= REBOOT_SILENCE && t_device_ns < ns(silence);
        let renumbered = sequence_restarted && back_ns > 0;
        let reboot = clock_restarted || booted_while_silent || renumbered;
        if reboot {
            self.reboots += 1;
            tracing::warn!(
                "the autopilot rebooted (its time went from {:.3} s to {:.3} s after {:.3} s \
                 of silence): a new session",
                last_ns as f64 * 1e-9,
                t_device_ns as f64 * 1e-9,
                silence.as_secs_f64()
            );
        }
        reboot
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Decoder, Encoder};
    use crate::dialect::{MavMessage, HEARTBEAT_DATA};

    fn heartbeat(enc: &mut Encoder) -> Frame {
        let mut dec = Decoder::default();
        dec.push(enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        dec.next_frame().unwrap()
    }

    const S: u64 = 1_000_000_000;

    #[test]
    fn a_steady_stream_and_a_link_outage_are_no_reboot() {
        let mut ap = Autopilot::new(1, 1);
        let mut fc = Encoder::new(1, 1);
        let t0 = Instant::now();
        // 2 s of samples at 200 Hz, over the sequence's wrap.
        for i in 0..400u64 {
            assert!(ap.admit(&heartbeat(&mut fc), t0 + Duration::from_millis(i * 5)));
            assert!(!ap.rebooted(10 * S + i * 5_000_000), "sample {i}");
        }
        // Nothing for 3 s, then the clock 3 s on: the link, not the autopilot.
        assert!(ap.admit(&heartbeat(&mut fc), t0 + Duration::from_secs(5)));
        assert!(!ap.rebooted(15 * S));
        assert_eq!(ap.reboots(), 0);
    }

    #[test]
    fn a_clock_back_near_zero_a_young_clock_after_silence_and_a_renumbered_stream_are_reboots() {
        let t0 = Instant::now();
        // The clock back to near 0, no silence.
        let mut ap = Autopilot::new(1, 1);
        assert!(!ap.rebooted(30 * S));
        assert!(ap.rebooted(S / 100));
        // Up only 0.2 s, silent for 2 s, then 1.5 s since boot: it booted in the silence.
        let mut ap = Autopilot::new(1, 1);
        let mut fc = Encoder::new(1, 1);
        ap.admit(&heartbeat(&mut fc), t0);
        assert!(!ap.rebooted(S / 5));
        ap.admit(
            &heartbeat(&mut Encoder::new(1, 1)),
            t0 + Duration::from_secs(2),
        );
        assert!(ap.rebooted(S * 3 / 2));
        // Far from a boot the clock going back alone is not a reboot; with the sequence
        // starting over it is.
        let mut ap = Autopilot::new(1, 1);
        let mut fc = Encoder::new(1, 1);
        for _ in 0..5 {
            ap.admit(&heartbeat(&mut fc), t0);
        }
        assert!(!ap.rebooted(500 * S));
        assert!(!ap.rebooted(400 * S));
        ap.admit(&heartbeat(&mut Encoder::new(1, 1)), t0);
        assert!(ap.rebooted(300 * S));
        assert_eq!(ap.reboots(), 1);
    }

    #[test]
    fn strangers_are_counted_and_named_once_and_heartbeats_are_not_counted() {
        let mut ap = Autopilot::new(1, 1);
        let imu = MavMessage::HIGHRES_IMU(Default::default());
        for (system, component) in [(77, 1), (77, 1), (1, 42), (2, 1)] {
            let mut dec = Decoder::default();
            let mut enc = Encoder::new(system, component);
            dec.push(enc.encode(&imu));
            assert!(!ap.admit(&dec.next_frame().unwrap(), Instant::now()));
            assert!(!ap.admit(&heartbeat(&mut enc), Instant::now()));
        }
        assert_eq!(ap.ignored(), 4);
        assert_eq!(ap.named.len(), 3);
    }
}
