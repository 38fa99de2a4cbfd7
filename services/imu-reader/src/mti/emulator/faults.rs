//! The fault-injection API: the faults a test (or the `mti-emulator` binary) asks for, and
//! what the wire faults do to the next data messages. A hang-up is the link's business (see
//! the device thread in the parent module); the others change the bytes written.

use std::time::Duration;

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

/// The wire faults pending, applied to the data messages as they are written.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(super) struct WireFaults {
    garbage: usize,
    bad_checksums: u32,
    truncate: bool,
}

impl WireFaults {
    /// Queues a wire fault; a [`Fault::HangUp`] is not one and is ignored here.
    pub(super) fn add(&mut self, fault: Fault) {
        match fault {
            Fault::Garbage(n) => self.garbage += n,
            Fault::BadChecksums(n) => self.bad_checksums += n,
            Fault::Truncate => self.truncate = true,
            Fault::HangUp { .. } => {}
        }
    }

    /// The bytes to write for one encoded data message (`seed` makes its garbage
    /// deterministic), and whether the message itself reaches the host intact.
    pub(super) fn apply(&mut self, mut message: Vec<u8>, seed: u64) -> (Vec<u8>, bool) {
        let intact = self.bad_checksums == 0 && !self.truncate;
        if self.bad_checksums > 0 {
            self.bad_checksums -= 1;
            if let Some(checksum) = message.last_mut() {
                *checksum = checksum.wrapping_add(1);
            }
        } else if self.truncate {
            self.truncate = false;
            message.truncate(message.len() / 2);
        }
        let mut wire = garbage_bytes(std::mem::take(&mut self.garbage), seed);
        wire.extend_from_slice(&message);
        (wire, intact)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_checksums_spoil_exactly_the_next_n_messages() {
        let mut faults = WireFaults::default();
        faults.add(Fault::BadChecksums(2));
        let message = vec![0xFA, 0xFF, 0x36, 0x00, 0xCB];
        for _ in 0..2 {
            let (wire, intact) = faults.apply(message.clone(), 0);
            assert!(!intact);
            assert_eq!(wire[..4], message[..4]);
            assert_eq!(wire[4], 0xCC);
        }
        assert_eq!(faults.apply(message.clone(), 0), (message, true));
    }

    #[test]
    fn a_truncated_message_is_cut_in_half_and_lost_once() {
        let mut faults = WireFaults::default();
        faults.add(Fault::Truncate);
        let message: Vec<u8> = (0..10).collect();
        assert_eq!(
            faults.apply(message.clone(), 0),
            (message[..5].to_vec(), false)
        );
        assert_eq!(faults.apply(message.clone(), 0), (message, true));
    }

    #[test]
    fn garbage_goes_before_the_next_message_which_still_arrives_intact() {
        let mut faults = WireFaults::default();
        faults.add(Fault::Garbage(30));
        faults.add(Fault::HangUp {
            down_for: Duration::from_millis(1),
        });
        let message = vec![1, 2, 3];
        let (wire, intact) = faults.apply(message.clone(), 7);
        assert!(intact);
        assert_eq!(wire.len(), 33);
        assert_eq!(wire[30..], message[..]);
        assert!(wire[..30].contains(&0xFA), "stray preambles in the garbage");
        assert_eq!(garbage_bytes(30, 7), wire[..30]);
        assert_eq!(faults.apply(message.clone(), 8), (message, true));
    }
}
