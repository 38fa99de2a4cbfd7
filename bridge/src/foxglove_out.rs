//! Foxglove live: a WebSocket server (Foxglove's own SDK) with the recording's channels, the
//! same topics, `ros2msg` schemas and CDR messages, so Foxglove shows a live vehicle exactly
//! as it shows one of its recordings (`/attitude/pose` in the 3D panel, the plots, the
//! diagnostics).
//!
//! Every message goes to a connected client: Foxglove's server keeps a queue per client and
//! drops for a client that cannot keep up, so a slow laptop never slows the bridge.

use crate::config::FoxgloveConfig;
use foxglove::{ChannelBuilder, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use recording::schemas::{MESSAGE_ENCODING, SCHEMA_ENCODING};
use recording::Channel;
use std::collections::BTreeMap;
use std::sync::Arc;

/// The server and its channels.
pub struct FoxgloveOut {
    server: Option<WebSocketServerHandle>,
    channels: BTreeMap<Channel, Arc<RawChannel>>,
    port: u16,
}

impl std::fmt::Debug for FoxgloveOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveOut")
            .field("port", &self.port)
            .finish_non_exhaustive()
    }
}

/// The server could not start.
#[derive(Debug, thiserror::Error)]
#[error("cannot start the Foxglove WebSocket server on {listen}: {message}")]
pub struct FoxgloveError {
    /// Where it was to listen.
    pub listen: String,
    /// Foxglove's error.
    pub message: String,
}

impl FoxgloveOut {
    /// Registers every channel and starts the server on `cfg.listen`.
    pub fn start(cfg: &FoxgloveConfig, vehicle: &str) -> Result<Self, FoxgloveError> {
        let err = |message: String| FoxgloveError {
            listen: cfg.listen.clone(),
            message,
        };
        let (host, port) = cfg.host_port().map_err(|e| err(e.to_string()))?;
        let mut channels = BTreeMap::new();
        for channel in Channel::ALL {
            let schema = channel.schema();
            let raw = ChannelBuilder::new(channel.topic())
                .message_encoding(MESSAGE_ENCODING)
                .schema(Schema::new(
                    schema.name(),
                    SCHEMA_ENCODING,
                    schema.text().into_bytes(),
                ))
                .build_raw()
                .map_err(|e| err(e.to_string()))?;
            channels.insert(channel, raw);
        }
        let server = WebSocketServer::new()
            .name(format!("attitude {vehicle}"))
            .bind(host, port)
            .start_blocking()
            .map_err(|e| err(e.to_string()))?;
        let port = server.port();
        Ok(Self {
            server: Some(server),
            channels,
            port,
        })
    }

    /// The port it listens on (the configured one, or the one picked for port 0).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Whether a client is subscribed to `channel` (otherwise nothing needs encoding for it).
    pub fn wants(&self, channel: Channel) -> bool {
        self.channels.get(&channel).is_some_and(|c| c.has_sinks())
    }

    /// Sends one encoded message on `channel`.
    pub fn log(&self, channel: Channel, cdr: &[u8]) {
        if let Some(c) = self.channels.get(&channel) {
            c.log(cdr);
        }
    }

    /// Stops the server (clients see the connection close).
    pub fn stop(&mut self) {
        for c in self.channels.values() {
            c.close();
        }
        if let Some(server) = self.server.take() {
            let _ = server.stop();
        }
    }
}

impl Drop for FoxgloveOut {
    fn drop(&mut self) {
        self.stop();
    }
}
