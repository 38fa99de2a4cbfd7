//! Integration tests: each starts the real `attitude` binary as processes, with its own
//! iceoryx2 prefix and temporary directory, and reads the real MCAP files back.

mod absurd_input;
mod calibrate;
mod clock;
mod compact;
mod config;
mod damage;
mod docs;
mod hostile;
mod hostile_inputs;
mod mavlink;
mod mavlink_hostile;
mod mavlink_signing;
mod mavlink_timesync;
mod mti;
mod offline;
mod operations;
mod pipeline;
mod prefix;
mod pymavlink;
mod recording_safety;
mod replay;
mod services;
mod status;
mod supervision;
mod synth;
mod tune_bench;
mod units;
mod util;
mod warm_start;
