//! The recording crate's integration tests, in one binary (it links once): files written
//! through the public API and read back, by this crate's reader and by an independent one.

mod common;
mod layout;
mod offline_writer;
mod python_reader;
mod round_trip;
mod truncated;
