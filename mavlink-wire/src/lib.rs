//! MAVLink for the attitude pipeline, with the `mavlink` crate's common dialect, written
//! sans-io: every module but [`link`] takes bytes and times and gives messages and decisions,
//! so the reader's `mavlink:` source and the `attitude mavlink` service share one protocol and
//! test it without a socket.
//!
//! - [`url`]: where a link goes (`udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpout:HOST:PORT`,
//!   `serial:/dev/ttyAMA0:921600`);
//! - [`codec`]: frames out and in (CRC checked, garbage and bad checksums counted);
//! - [`signing`]: MAVLink 2 message signing (a key file; signed out, only valid signatures in);
//! - [`outbound`]: the pipeline's attitude as `ATTITUDE_QUATERNION`, `ATTITUDE`, `ODOMETRY`,
//!   and the `HEARTBEAT`;
//! - [`inbound`]: `HIGHRES_IMU`, `SCALED_IMU`, `RAW_IMU` as the pipeline's samples, gaps in the
//!   sender's sequence, and the `MAV_CMD_SET_MESSAGE_INTERVAL` request;
//! - [`peer`]: whom a `udpin` link sends to (never a datagram's mere sender);
//! - [`autopilot`]: which sender is the autopilot, strangers counted, a reboot seen;
//! - [`timesync`]: `TIMESYNC` with the autopilot and the estimate of its clock;
//! - [`link`] (feature `link`, on by default): the one I/O layer, a link that never blocks on
//!   a write (a message that cannot go now is dropped and counted). Both the reader and the
//!   service drive a link, so it lives here beside the protocol rather than in either of them.
//!
//! Frames: MAVLink is body FRD and world NED, the pipeline body FLU and world ENU; the one
//! conversion is in `shared::frames` (`quat_flu_enu_to_frd_ned`, `flu_to_frd`).

pub mod autopilot;
pub mod codec;
pub mod inbound;
#[cfg(feature = "link")]
pub mod link;
pub mod outbound;
pub mod peer;
pub mod signing;
pub mod timesync;
pub mod url;

/// The MAVLink dialect every message here is of.
pub use mavlink::dialects::common as dialect;
