//! MAVLink frames out and in, sans I/O.
//!
//! Out: [`Encoder`] numbers the frames of one sender (the `seq` byte a receiver counts gaps by)
//! and writes MAVLink 2. In: [`Decoder`] takes bytes as they come (a datagram, a piece of a
//! serial stream), finds frames of either version, checks the CRC of every message the common
//! dialect defines, and counts what it skipped. A frame of a message the dialect does not know
//! (an ArduPilot-specific one) is still returned, without a message, so that its sequence number
//! counts.
//!
//! ```
//! use mavlink_wire::codec::{Decoder, Encoder};
//! use mavlink_wire::dialect::{MavMessage, HEARTBEAT_DATA};
//! let mut enc = Encoder::new(1, 191);
//! let bytes = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())).to_vec();
//! let mut dec = Decoder::default();
//! dec.push(&bytes);
//! let frame = dec.next_frame().unwrap();
//! assert_eq!((frame.system_id, frame.component_id, frame.sequence), (1, 191, 0));
//! assert!(matches!(frame.message, Some(MavMessage::HEARTBEAT(_))));
//! ```

use crate::dialect::MavMessage;
use crate::signing::{Signer, Verdict, Verifier};
use mavlink::{calculate_crc, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

/// Writes one sender's frames (MAVLink 2), numbering them.
#[derive(Debug, Clone)]
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    raw: MAVLinkV2MessageRaw,
    /// With signing configured: every frame signed ([`crate::signing`]).
    signer: Option<Signer>,
    signed: Vec<u8>,
}

impl Encoder {
    /// A sender with these ids; its first frame has sequence number 0.
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            raw: MAVLinkV2MessageRaw::new(),
            signer: None,
            signed: Vec::new(),
        }
    }

    /// Signs every frame from now on.
    pub fn with_signing(mut self, signer: Option<Signer>) -> Self {
        self.signer = signer;
        self
    }

    /// The frame of `msg`, with the next sequence number.
    pub fn encode(&mut self, msg: &MavMessage) -> &[u8] {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.raw = MAVLinkV2MessageRaw::new();
        self.raw.serialize_message(header, msg);
        match &mut self.signer {
            Some(signer) => {
                self.signed.clear();
                self.signed.extend_from_slice(self.raw.raw_bytes());
                signer.sign(&mut self.signed, MavMessage::extra_crc(msg.message_id()));
                &self.signed
            }
            None => self.raw.raw_bytes(),
        }
    }

    /// The system id frames go out with.
    pub fn system_id(&self) -> u8 {
        self.system_id
    }

    /// The component id frames go out with.
    pub fn component_id(&self) -> u8 {
        self.component_id
    }
}

/// One frame found in the input.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// MAVLink 1 or 2.
    pub version: MavlinkVersion,
    /// The sender's sequence number (0–255, then again from 0).
    pub sequence: u8,
    /// The sender's system id.
    pub system_id: u8,
    /// The sender's component id.
    pub component_id: u8,
    /// The message id.
    pub message_id: u32,
    /// The message, when the dialect knows it (its CRC was then checked).
    pub message: Option<MavMessage>,
}

/// What the decoder skipped and found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeCounters {
    /// Frames found (with or without a known message).
    pub frames: u64,
    /// Frames of known messages whose CRC was wrong (skipped).
    pub checksum_errors: u64,
    /// Times bytes that start no frame were skipped to find the next one.
    pub resyncs: u64,
    /// Bytes so skipped.
    pub bytes_skipped: u64,
    /// Frames of messages the dialect does not know.
    pub unknown_messages: u64,
    /// With signing configured: frames refused (unsigned, MAVLink 1, another key, replayed).
    pub auth_rejected: u64,
}

/// Finds frames in a byte stream.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    counters: DecodeCounters,
    /// With signing configured: only validly signed frames pass ([`crate::signing`]).
    verifier: Option<Verifier>,
}

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: the frame carries a 13-byte signature.
const IFLAG_SIGNED: u8 = 0x01;

impl Decoder {
    /// A decoder that passes only frames signed with the verifier's key (none: every frame).
    pub fn with_signing(verifier: Option<Verifier>) -> Self {
        Self {
            verifier,
            ..Self::default()
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// What was found and skipped so far.
    pub fn counters(&self) -> DecodeCounters {
        self.counters
    }

    /// Drops the bytes of an unfinished frame (counted as skipped): a datagram holds whole
    /// frames, so what one leaves unfinished is never completed by the next one.
    pub fn discard_partial(&mut self) {
        if !self.buf.is_empty() {
            let n = self.buf.len();
            self.skip(n);
        }
    }

    fn skip(&mut self, n: usize) {
        self.buf.drain(..n);
        self.counters.resyncs += 1;
        self.counters.bytes_skipped += n as u64;
    }

    /// The next complete frame, or `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let start = self.buf.iter().position(|&b| b == STX_V1 || b == STX_V2);
            match start {
                None => {
                    if !self.buf.is_empty() {
                        let n = self.buf.len();
                        self.skip(n);
                    }
                    return None;
                }
                Some(0) => {}
                Some(n) => self.skip(n),
            }
            let v2 = self.buf[0] == STX_V2;
            let header_len = if v2 { 10 } else { 6 };
            if self.buf.len() < header_len {
                return None;
            }
            let payload_len = usize::from(self.buf[1]);
            if v2 && self.buf[2] & !IFLAG_SIGNED != 0 {
                // An incompatibility flag we do not know: not a frame we could read.
                self.skip(1);
                continue;
            }
            let signature = if v2 && self.buf[2] & IFLAG_SIGNED != 0 {
                13
            } else {
                0
            };
            let crc_at = header_len + payload_len;
            let total = crc_at + 2 + signature;
            if self.buf.len() < total {
                return None;
            }
            let (sequence, system_id, component_id, message_id) = if v2 {
                let b = &self.buf;
                (b[4], b[5], b[6], u32::from_le_bytes([b[7], b[8], b[9], 0]))
            } else {
                let b = &self.buf;
                (b[2], b[3], b[4], u32::from(b[5]))
            };
            let version = if v2 {
                MavlinkVersion::V2
            } else {
                MavlinkVersion::V1
            };
            let known = MavMessage::default_message_from_id(message_id).is_some();
            let message = if known {
                let crc = u16::from_le_bytes([self.buf[crc_at], self.buf[crc_at + 1]]);
                let expected =
                    calculate_crc(&self.buf[1..crc_at], MavMessage::extra_crc(message_id));
                if crc != expected {
                    self.counters.checksum_errors += 1;
                    self.skip(1);
                    continue;
                }
                MavMessage::parse(version, message_id, &self.buf[header_len..crc_at]).ok()
            } else {
                self.counters.unknown_messages += 1;
                None
            };
            if let Some(verifier) = &mut self.verifier {
                if verifier.check(&self.buf[..total]) != Verdict::Valid {
                    // A whole frame, but not from someone with the key: it never counts as
                    // heard (no peer moves for it, no sample or TIMESYNC is taken from it).
                    self.counters.auth_rejected += 1;
                    self.buf.drain(..total);
                    continue;
                }
            }
            self.buf.drain(..total);
            self.counters.frames += 1;
            return Some(Frame {
                version,
                sequence,
                system_id,
                component_id,
                message_id,
                message,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{ATTITUDE_DATA, HEARTBEAT_DATA};

    fn attitude(roll: f32) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            roll,
            ..ATTITUDE_DATA::default()
        })
    }

    #[test]
    fn frames_split_at_every_byte_decode_as_a_whole() {
        let mut enc = Encoder::new(7, 1);
        let mut bytes = enc.encode(&attitude(0.5)).to_vec();
        bytes.extend_from_slice(enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        for split in 0..bytes.len() {
            let mut dec = Decoder::default();
            dec.push(&bytes[..split]);
            let mut frames = Vec::new();
            while let Some(f) = dec.next_frame() {
                frames.push(f);
            }
            dec.push(&bytes[split..]);
            while let Some(f) = dec.next_frame() {
                frames.push(f);
            }
            assert_eq!(frames.len(), 2, "split at {split}");
            assert_eq!(frames[0].message, Some(attitude(0.5)));
            assert_eq!((frames[0].sequence, frames[1].sequence), (0, 1));
            assert_eq!(dec.counters().resyncs, 0);
        }
    }

    #[test]
    fn garbage_and_a_bad_checksum_are_skipped_and_counted() {
        let mut enc = Encoder::new(1, 1);
        let good = enc.encode(&attitude(1.0)).to_vec();
        let mut bad = enc.encode(&attitude(2.0)).to_vec();
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        let mut dec = Decoder::default();
        dec.push(b"\x00\x01garbage");
        dec.push(&bad);
        dec.push(&good);
        let f = dec.next_frame().expect("the good frame");
        assert_eq!(f.message, Some(attitude(1.0)));
        assert!(dec.next_frame().is_none());
        let c = dec.counters();
        assert_eq!(c.checksum_errors, 1);
        assert!(c.resyncs >= 2 && c.bytes_skipped >= 9, "{c:?}");
    }

    #[test]
    fn a_message_the_dialect_does_not_know_still_gives_its_sequence_number() {
        // An ArduPilot-only message (id 178, AHRS2) as MAVLink 2, CRC not checkable here.
        let frame = [0xFD, 2, 0, 0, 42, 1, 1, 178, 0, 0, 0xAA, 0xBB, 0x12, 0x34];
        let mut dec = Decoder::default();
        dec.push(&frame);
        let f = dec.next_frame().unwrap();
        assert_eq!(
            (f.message_id, f.sequence, f.message.is_none()),
            (178, 42, true)
        );
        assert_eq!(dec.counters().unknown_messages, 1);
    }
}
