//! The recording file formats, with no IPC: schemas standard tools understand (`ros2msg` +
//! CDR), MCAP writing (the live [`Recorder`] and the faster offline [`write_session`]),
//! reading recordings back (truncated ones included), recordings in parts, and CSV. Used by
//! the logger service, the imu-reader's replay and import, and the offline tools.
//!
//! ```
//! use recording::{read_recording, Recorder, RecorderOptions};
//! use shared::{Attitude, ImuSample};
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("session.mcap");
//! let mut rec = Recorder::create(&path, &RecorderOptions::default())?;
//! rec.write_imu(&ImuSample::default(), 1)?;
//! rec.write_attitude(&Attitude::default(), 2)?;
//! rec.finish()?;
//! let back = read_recording(&path)?;
//! assert_eq!((back.samples.len(), back.attitudes.len()), (1, 1));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Modules: [`schemas`] (schema texts), [`cdr`] (encoding and decoding), [`estimate`] (attitudes recorded
//! without the filter's internal state), [`writer`] (the
//! [`Recorder`]), [`reader`] ([`read_recording`]), [`csv`] (samples and attitudes as CSV),
//! [`split`] (recordings in parts), [`input`] (inputs that are regular files only), [`stream`] (iterating in bounded memory), [`offline_writer`] (the faster writer of
//! [`write_session`], for offline tools).

pub mod cdr;
pub mod csv;
pub mod estimate;
pub mod input;
pub mod offline_writer;
pub mod reader;
pub mod schemas;
mod session;
pub mod split;
pub mod stream;
pub mod writer;

pub use reader::{
    read_metadata, read_recording, read_recording_streamed, read_recording_visit,
    read_recording_with, Batch, Damage, ReadError, ReadOptions, Recording,
};
pub use writer::{
    write_session, Channel, ChannelPlan, Profile, Recorder, RecorderOptions, RecorderStats,
    WriteError,
};
