//! Integration tests: each starts the real `attitude` binary as processes, with its own
//! iceoryx2 prefix and temporary directory, and reads the real MCAP files back.

mod mavlink;
mod mti;
mod offline;
mod pipeline;
mod replay;
mod services;
mod synth;
mod tune_bench;
mod util;
