//! Whom a `udpin` link sends to: [`PeerChoice`].
//!
//! A `udpin` link listens on a port and must find out where to send. Anyone on the network can
//! send a datagram to that port, so the sender of the last datagram is not to be trusted: the
//! peer is chosen from the frames a datagram held, never from its mere arrival.
//!
//! - a configured peer (`[mavlink] peer`) is kept, whatever arrives;
//! - otherwise the first sender of a valid frame (its CRC checked against the dialect) becomes
//!   the peer; garbage, a frame with a bad CRC, or one of a message the dialect does not know
//!   (whose CRC cannot be checked) never does;
//! - after that only a valid frame from the system the policy [`Prefer`]s moves it (the ground
//!   station's system id for the attitude output, the autopilot's for the reader's source).
//!
//! ```
//! use mavlink_wire::peer::{PeerChoice, Prefer, Seen};
//! let gcs = "10.0.0.2:14550".parse().unwrap();
//! let stranger = "10.0.0.66:4000".parse().unwrap();
//! let mut choice = PeerChoice::new(None, Prefer::FirstThenSystem(255));
//! assert_eq!(choice.on_datagram(gcs, &[Seen { system_id: 255, valid: true }]), Some(gcs));
//! // A stranger's valid frames, but not from system 255, and its garbage: the peer stays.
//! assert_eq!(choice.on_datagram(stranger, &[Seen { system_id: 77, valid: true }]), None);
//! assert_eq!(choice.on_datagram(stranger, &[]), None);
//! assert_eq!(choice.peer(), Some(gcs));
//! ```

use crate::codec::Frame;
use std::net::SocketAddr;

/// Which senders may become the peer once one is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prefer {
    /// The first sender of a valid frame; later only a sender of valid frames from this system
    /// (a ground station's system id: 255 for QGroundControl and Mission Planner).
    FirstThenSystem(u8),
    /// Only a sender of valid frames from this system and component (the autopilot), first
    /// and later alike.
    Only(u8, u8),
}

/// One frame of a datagram, as far as the choice cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    /// The frame's system id.
    pub system_id: u8,
    /// Whether its CRC was checked and right (a message of the dialect that parsed).
    pub valid: bool,
}

/// The peer of a `udpin` link.
#[derive(Debug, Clone)]
pub struct PeerChoice {
    configured: Option<SocketAddr>,
    prefer: Prefer,
    peer: Option<SocketAddr>,
    /// Datagrams that moved nothing: garbage, strangers.
    ignored: u64,
}

impl Seen {
    /// A decoded frame.
    pub fn of(frame: &Frame) -> Self {
        Self {
            system_id: frame.system_id,
            valid: frame.message.is_some(),
        }
    }
}

impl PeerChoice {
    /// With `configured` the peer never changes.
    pub fn new(configured: Option<SocketAddr>, prefer: Prefer) -> Self {
        Self {
            configured,
            prefer,
            peer: configured,
            ignored: 0,
        }
    }

    /// Where to send now.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Datagrams that chose no peer.
    pub fn ignored(&self) -> u64 {
        self.ignored
    }

    /// One datagram from `from` held `frames`: the new peer, when it changes.
    pub fn on_datagram(&mut self, from: SocketAddr, frames: &[Seen]) -> Option<SocketAddr> {
        let system_of = |seen: &Seen| seen.valid.then_some(seen.system_id);
        let moves = self.configured.is_none()
            && self.peer != Some(from)
            && match self.prefer {
                Prefer::FirstThenSystem(gcs) => frames
                    .iter()
                    .filter_map(system_of)
                    .any(|s| self.peer.is_none() || s == gcs),
                // Frames' components are not in `Seen`: see `on_frames`.
                Prefer::Only(..) => false,
            };
        self.decide(from, moves)
    }

    /// As [`Self::on_datagram`], from the decoded frames themselves (needed by
    /// [`Prefer::Only`], which looks at the component too).
    pub fn on_frames(&mut self, from: SocketAddr, frames: &[Frame]) -> Option<SocketAddr> {
        match self.prefer {
            Prefer::FirstThenSystem(_) => {
                let seen: Vec<Seen> = frames.iter().map(Seen::of).collect();
                self.on_datagram(from, &seen)
            }
            Prefer::Only(system, component) => {
                let moves = self.configured.is_none()
                    && self.peer != Some(from)
                    && frames.iter().any(|f| {
                        f.message.is_some() && (f.system_id, f.component_id) == (system, component)
                    });
                self.decide(from, moves)
            }
        }
    }

    fn decide(&mut self, from: SocketAddr, moves: bool) -> Option<SocketAddr> {
        if moves {
            self.peer = Some(from);
            Some(from)
        } else {
            if self.peer != Some(from) {
                self.ignored += 1;
            }
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Decoder, Encoder};
    use crate::dialect::{MavMessage, HEARTBEAT_DATA};

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    fn frames(bytes: &[u8]) -> Vec<Frame> {
        let mut dec = Decoder::default();
        dec.push(bytes);
        std::iter::from_fn(|| dec.next_frame()).collect()
    }

    fn heartbeat(system: u8, component: u8) -> Vec<u8> {
        Encoder::new(system, component)
            .encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
            .to_vec()
    }

    #[test]
    fn garbage_a_bad_crc_and_an_unknown_message_choose_no_peer() {
        let mut choice = PeerChoice::new(None, Prefer::FirstThenSystem(255));
        let mut bad = heartbeat(255, 190);
        let last = bad.len() - 1;
        bad[last] ^= 1;
        let unknown = [
            0xFD, 2, 0, 0, 42, 255, 190, 178, 0, 0, 0xAA, 0xBB, 0x12, 0x34,
        ];
        for datagram in [&b"garbage"[..], &bad, &unknown] {
            assert_eq!(choice.on_frames(addr(1), &frames(datagram)), None);
        }
        assert_eq!((choice.peer(), choice.ignored()), (None, 3));
        assert_eq!(
            choice.on_frames(addr(2), &frames(&heartbeat(42, 1))),
            Some(addr(2))
        );
    }

    #[test]
    fn once_known_only_the_ground_station_s_system_moves_the_peer() {
        let mut choice = PeerChoice::new(None, Prefer::FirstThenSystem(255));
        assert_eq!(
            choice.on_frames(addr(1), &frames(&heartbeat(1, 1))),
            Some(addr(1))
        );
        assert_eq!(choice.on_frames(addr(2), &frames(&heartbeat(77, 1))), None);
        assert_eq!(
            choice.on_frames(addr(3), &frames(&heartbeat(255, 190))),
            Some(addr(3))
        );
        assert_eq!(choice.peer(), Some(addr(3)));
    }

    #[test]
    fn a_configured_peer_never_moves() {
        let mut choice = PeerChoice::new(Some(addr(9)), Prefer::FirstThenSystem(255));
        assert_eq!(
            choice.on_frames(addr(3), &frames(&heartbeat(255, 190))),
            None
        );
        assert_eq!(choice.peer(), Some(addr(9)));
    }

    #[test]
    fn the_autopilot_alone_is_followed() {
        let mut choice = PeerChoice::new(None, Prefer::Only(1, 1));
        assert_eq!(choice.on_frames(addr(1), &frames(&heartbeat(77, 1))), None);
        assert_eq!(choice.on_frames(addr(1), &frames(&heartbeat(1, 42))), None);
        assert_eq!(
            choice.on_frames(addr(2), &frames(&heartbeat(1, 1))),
            Some(addr(2))
        );
        // The autopilot restarted on another port: followed there.
        assert_eq!(
            choice.on_frames(addr(3), &frames(&heartbeat(1, 1))),
            Some(addr(3))
        );
    }
}
