//! `attitude mavlink`: the process that sends the pipeline's attitude over MAVLink ([`service`]).
//!
//! The protocol itself (frames, signing, the messages out and in, link URLs, TIMESYNC, the
//! non-blocking link) is the library crate `mavlink-wire`, which the imu-reader's `mavlink:`
//! source uses too; no service depends on another.

pub mod service;
