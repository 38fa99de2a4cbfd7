//! Opening a Zenoh session from `[bridge.zenoh]` (plus the command line), the same way on the
//! vehicle and on the ground.
//!
//! The keys of `[bridge.zenoh]` go on top of `config_file` (a full Zenoh JSON5 configuration:
//! TLS certificates, access control), and on top of both go the connection policy of our tools:
//! connections are retried forever (every 0.25 s at first, then at most every 2 s), so a link
//! that fails comes back by itself and a vehicle can start before its ground station.

use crate::config::{ZenohConfig, ZenohMode};
use std::time::Duration;
use zenoh::{Config, Session, Wait};

/// Zenoh's errors, as its API returns them.
pub type ZenohError = zenoh::Error;

/// How long opening may wait for the first connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnectWait {
    /// Until connected (a client with nothing to connect to waits forever; a peer does not
    /// wait at all and connects in the background).
    Forever,
    /// At most this long, then fail (`status --remote`).
    AtMost(Duration),
}

/// The failure to make a Zenoh configuration or session, with what was attempted.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source}")]
pub struct LinkError {
    /// What was attempted.
    pub what: String,
    /// Zenoh's error.
    #[source]
    pub source: ZenohError,
}

fn insert(config: &mut Config, key: &str, value: &str) -> Result<(), LinkError> {
    config.insert_json5(key, value).map_err(|source| LinkError {
        what: format!("cannot set Zenoh's {key} to {value}"),
        source,
    })
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// The Zenoh configuration for `cfg` in `mode` (the configured mode when `None`).
pub fn zenoh_config(
    cfg: &ZenohConfig,
    mode: Option<ZenohMode>,
    wait: ConnectWait,
) -> Result<Config, LinkError> {
    let mut config = match &cfg.config_file {
        Some(path) => Config::from_file(path).map_err(|source| LinkError {
            what: format!("cannot read the Zenoh configuration {}", path.display()),
            source,
        })?,
        None => Config::default(),
    };
    if let Some(mode) = mode.or(cfg.mode) {
        insert(&mut config, "mode", &format!("{:?}", mode.name()))?;
    }
    if !cfg.connect.is_empty() {
        insert(&mut config, "connect/endpoints", &json_list(&cfg.connect))?;
    }
    if !cfg.listen.is_empty() {
        insert(&mut config, "listen/endpoints", &json_list(&cfg.listen))?;
    }
    // Without a file of their own, endpoints are explicit: nothing is found by multicast.
    let multicast = cfg
        .multicast_scouting
        .or(cfg.config_file.is_none().then_some(false));
    if let Some(on) = multicast {
        insert(&mut config, "scouting/multicast/enabled", &on.to_string())?;
    }
    let timeout_ms: i64 = match wait {
        ConnectWait::Forever => -1,
        ConnectWait::AtMost(d) => d.as_millis().clamp(1, i64::MAX as u128) as i64,
    };
    insert(&mut config, "connect/timeout_ms", &timeout_ms.to_string())?;
    // A peer connects in the background and retries by itself; a client's session exists only
    // once connected, which `timeout_ms` bounds.
    insert(&mut config, "connect/exit_on_failure", "false")?;
    insert(
        &mut config,
        "connect/retry",
        "{period_init_ms: 250, period_max_ms: 2000, period_increase_factor: 2}",
    )?;
    Ok(config)
}

/// Opens a session.
pub fn open(config: Config) -> Result<Session, LinkError> {
    zenoh::open(config).wait().map_err(|source| LinkError {
        what: "cannot open the Zenoh session".to_owned(),
        source,
    })
}

/// Whether the session is connected to any router or peer now.
pub fn is_connected(session: &Session) -> bool {
    let info = session.info();
    info.routers_zid().wait().next().is_some() || info.peers_zid().wait().next().is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_configured_endpoints_and_mode_reach_zenohs_configuration() {
        let cfg = ZenohConfig {
            mode: Some(ZenohMode::Client),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..ZenohConfig::default()
        };
        let c = zenoh_config(&cfg, None, ConnectWait::Forever).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert!(c
            .get_json("connect/endpoints")
            .unwrap()
            .contains("tcp/127.0.0.1:7447"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
    }

    #[test]
    fn a_mode_given_on_the_command_line_wins_over_the_file() {
        let cfg = ZenohConfig {
            mode: Some(ZenohMode::Peer),
            ..ZenohConfig::default()
        };
        let c = zenoh_config(&cfg, Some(ZenohMode::Client), ConnectWait::Forever).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
    }

    #[test]
    fn the_documented_tls_and_access_control_example_is_a_valid_zenoh_configuration() {
        let doc = include_str!("../../docs/off-the-vehicle.md");
        let start = doc
            .find("```json5\n")
            .expect("a json5 block in docs/off-the-vehicle.md")
            + 8;
        let len = doc[start..].find("```").expect("its end");
        let config = Config::from_json5(&doc[start..start + len]).expect("valid");
        assert_eq!(config.get_json("access_control/enabled").unwrap(), "true");
        assert!(config
            .get_json("transport/link/tls/root_ca_certificate")
            .unwrap()
            .contains("ca.pem"));
    }

    #[test]
    fn a_missing_zenoh_configuration_file_is_named_in_the_error() {
        let cfg = ZenohConfig {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..ZenohConfig::default()
        };
        let err = zenoh_config(&cfg, None, ConnectWait::Forever).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent/zenoh.json5"),
            "{err}"
        );
    }
}
