//! The imu-reader: sources of IMU samples and the service that publishes them.
//!
//! - [`source`]'s synthetic IMU: the `synthetic` crate (the paper's simulations and a general
//!   motion/noise generator), which the fuser's tests and `attitude synth` use too;
//! - [`mti`]: an Xsens MTi on a serial port (device session, decode, emulator, `import xbus`);
//! - [`replay`]: a recording's samples, at 1×, N× or full speed;
//! - [`mavlink`]: a flight controller's IMU over MAVLink (`HIGHRES_IMU`, `SCALED_IMU`, `RAW_IMU`);
//! - [`source`]: the [`source::Source`] trait the service reads;
//! - [`clock`]: every sample's measurement time on the host's clock (one-way clock sync);
//! - [`service`]: the imu-reader process (seq, host time, pacing, publishing, health).

pub mod clock;
pub mod exit;
pub mod mavlink;
pub mod mti;
pub mod replay;
pub mod service;
pub mod source;
