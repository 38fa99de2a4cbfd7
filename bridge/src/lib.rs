//! The bridge from the pipeline's iceoryx2 topics to Foxglove (live, over WebSocket) and to
//! Zenoh (to a ground station, a fleet, or ROS 2 over rmw_zenoh), and the ground side of it:
//! a logger that records a remote vehicle into the same MCAP format, a remote `status`, and a
//! small Zenoh router.
//!
//! A crate and binary of its own (`attitude-bridge`), so that the `attitude` binary builds
//! without Zenoh, Foxglove and tokio; `attitude run` starts it when the configuration has a
//! `[bridge]` section, and `attitude bridge`, `attitude logger --source zenoh` and
//! `attitude status --remote` hand over to it. It must sit beside the `attitude` executable.
//!
//! Modules: [`config`] (`[bridge]`), [`keys`] (key expressions), [`queue`] (the drop-oldest
//! queue), [`ratelimit`], [`zenoh_link`] (sessions), [`foxglove_out`], [`vehicle`] (the
//! service), [`ground`] (the ground logger), [`status`], [`router`], [`signals`].

pub mod config;
pub mod foxglove_out;
pub mod ground;
pub mod keys;
pub mod queue;
pub mod ratelimit;
pub mod router;
pub mod signals;
pub mod status;
pub mod vehicle;
pub mod zenoh_link;

use shared::config::ConfigError;
use shared::exit;

/// Everything the bridge's commands can fail with, each with its exit code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A bad configuration or command line.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// iceoryx2.
    #[error("{what}: {source}")]
    Ipc {
        /// What was attempted.
        what: &'static str,
        /// Why.
        #[source]
        source: shared::ipc::IpcError,
    },
    /// Zenoh.
    #[error(transparent)]
    Link(#[from] zenoh_link::LinkError),
    /// Foxglove's server.
    #[error(transparent)]
    Foxglove(#[from] foxglove_out::FoxgloveError),
    /// The ground recording.
    #[error(transparent)]
    Write(#[from] recording::WriteError),
    /// Anything else.
    #[error("{0}")]
    Other(String),
}

impl Error {
    /// The process exit code (`shared::exit`).
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Config(_) => exit::USAGE,
            Error::Ipc { source, .. } => match source {
                shared::ipc::IpcError::Interrupted => exit::OK,
                _ => exit::IPC,
            },
            Error::Write(_) => exit::RECORDING,
            Error::Link(_) | Error::Foxglove(_) | Error::Other(_) => exit::FAILURE,
        }
    }
}
