//! MAVLink for the attitude pipeline, with the `mavlink` crate's common dialect.
//!
//! - [`url`]: where a link goes (`udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpout:HOST:PORT`,
//!   `serial:/dev/ttyAMA0:921600`);
//! - [`link`]: the link itself, never blocking on a write: a message that cannot go now is
//!   dropped and counted;
//! - [`codec`]: frames out and in (CRC checked, garbage and bad checksums counted);
//! - [`outbound`]: the pipeline's attitude as `ATTITUDE_QUATERNION`, `ATTITUDE`, `ODOMETRY`,
//!   and the `HEARTBEAT`;
//! - [`inbound`]: `HIGHRES_IMU`, `SCALED_IMU`, `RAW_IMU` as the pipeline's samples, gaps in the
//!   sender's sequence, and the `MAV_CMD_SET_MESSAGE_INTERVAL` request;
//! - [`peer`]: whom a `udpin` link sends to (never a datagram's mere sender);
//! - [`autopilot`]: which sender is the autopilot, strangers counted, a reboot seen;
//! - [`signing`]: MAVLink 2 message signing (a key file; signed out, only valid signatures in);
//! - [`timesync`]: `TIMESYNC` with the autopilot and the estimate of its clock;
//! - [`service`]: the `attitude mavlink` process.
//!
//! Frames: MAVLink is body FRD and world NED, the pipeline body FLU and world ENU; the one
//! conversion is in `shared::frames` (`quat_flu_enu_to_frd_ned`, `flu_to_frd`).

pub mod autopilot;
pub mod codec;
pub mod inbound;
pub mod link;
pub mod outbound;
pub mod peer;
pub mod service;
pub mod signing;
pub mod timesync;
pub mod url;

/// The MAVLink dialect every message here is of.
pub use mavlink::dialects::common as dialect;
