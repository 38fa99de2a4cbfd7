//! The fuser: attitude filters and the service that runs one on every sample as it arrives.
//!
//! - [`frames`]: conventions, quaternion and Euler helpers, the paper-axes mapping;
//! - [`filter`]: the registry: the filters there are, their configuration, and how one is built
//!   (a new filter registers there, see [`filter::FilterKind`]); nothing below imports it;
//! - [`params`]: what every filter's parameters share (the range error and checks);
//! - [`harness`]: the [`harness::Filter`] trait the runner drives, and the one harness every
//!   filter runs in (timing, input checks, gaps, resets);
//! - [`paper`]: the paper's filter as pure functions (`predict`, `update_acc`);
//! - [`error_state`]: the error-state quaternion Kalman core of `mekf` and `keel`;
//! - [`mekf`]: the plain multiplicative quaternion filter;
//! - [`keel`]: the default filter (the accelerometer averaged in the world frame, bias learning,
//!   magnetometer heading);
//! - [`keel_v1`]: the default until 2026-12-22, kept to reproduce the recordings made with it;
//! - [`allan`]: Allan deviation and the noise terms read off it (`attitude tune`);
//! - [`baselines`]: accelerometer-only and gyro-only solutions the paper compares against;
//! - [`eval`]: attitude errors against a reference;
//! - [`compare`]: bit-for-bit comparison of attitudes (`attitude verify`);
//! - [`calibration`]: the sensor calibration applied to every sample before the filter;
//! - [`warm`]: the warm start's state file (saved, checked, taken);
//! - [`keeper`]: the warm start while the service runs (loads, decides, saves);
//! - [`service`]: the event-driven fuser process.

pub mod allan;
pub mod baselines;
pub mod calibration;
pub mod compare;
pub mod error_state;
pub mod eval;
pub mod exit;
pub mod filter;
pub use shared::frames;
pub mod harness;
pub mod keel;
pub mod keel_v1;
pub mod keeper;
pub mod mekf;
pub mod multirotor;
pub mod paper;
pub mod params;
pub mod service;
pub mod warm;

/// Runs `filter` over `samples` offline, exactly as the service does (no IPC): the same code,
/// so the same bits.
pub fn fuse_offline(
    filter: &mut dyn filter::Filter,
    samples: &[shared::ImuSample],
) -> Vec<shared::Attitude> {
    samples.iter().map(|s| filter.step(s)).collect()
}
