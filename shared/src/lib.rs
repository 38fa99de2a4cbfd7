//! What the three processes of the attitude pipeline share: the messages they exchange, the
//! names and QoS of the iceoryx2 services that carry them, the common configuration, time and
//! sequence bookkeeping.
//!
//! This crate (`shared/` in the checkout) is not the `../shared` folder of notes and fixtures
//! beside the checkout.

pub mod clock_sync;
pub mod config;
pub mod domain;
pub mod exit;
pub mod frames;
pub mod host;
pub mod ipc;
pub mod latency;
pub mod logging;
pub mod messages;
pub mod realtime;
pub mod seq;
pub mod time;
pub mod units;
pub mod usage;

pub use config::{CommonConfig, FlowMode};
pub use messages::{
    Attitude, AttitudeStatus, ClockSyncReport, Health, ImuSample, ProcessRole, SampleFlags,
    SessionInfo,
};
