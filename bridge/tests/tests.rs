//! Integration tests of `attitude-bridge`: real processes (the `attitude` pipeline beside it,
//! the bridge, a Zenoh router, the ground logger) on loopback, real iceoryx2, real Zenoh, a
//! real WebSocket client speaking Foxglove's protocol.
//!
//! They need the `attitude` binary beside `attitude-bridge` in the target dir: `cargo test
//! --workspace` builds both; alone, run `cargo build --bin attitude` first.

mod foxglove_live;
mod ground;
mod status_remote;
// Built with `--features tls` only: `cargo test -p attitude-bridge --features tls --test integration tls`.
#[cfg(feature = "tls")]
mod tls;
mod util;
mod zenoh_live;
