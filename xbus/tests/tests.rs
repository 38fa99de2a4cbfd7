//! The Xbus codec's integration tests, in one binary (it links once): real captures, round
//! trips, resynchronisation, chunked reads, and no panic on arbitrary bytes.

mod chunked;
mod common;
mod fixtures;
mod legacy_real;
mod no_panic;
mod resync;
mod roundtrip;
