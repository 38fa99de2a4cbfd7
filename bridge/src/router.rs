//! `attitude-bridge router`: a Zenoh router for a ground station (or a test) where `zenohd` is
//! not installed: the same router, from the same crate, without its plugins.

use crate::config::ZenohConfig;
use crate::zenoh_link::{self, ConnectWait, LinkError};
use std::time::Duration;

/// Routes between the sessions that connect to `listen` until SIGINT/SIGTERM.
pub fn run(cfg: &ZenohConfig, listen: &[String]) -> Result<(), LinkError> {
    let mut c = cfg.clone();
    if !listen.is_empty() {
        c.listen = listen.to_vec();
    }
    let mut config = zenoh_link::zenoh_config(&c, None, ConnectWait::Forever)?;
    config
        .insert_json5("mode", "\"router\"")
        .map_err(|source| LinkError {
            what: "cannot set Zenoh's mode to router".to_owned(),
            source,
        })?;
    crate::signals::install();
    let session = zenoh_link::open(config)?;
    eprintln!(
        "attitude-bridge router: routing on {} (Ctrl-C to stop)",
        if c.listen.is_empty() {
            "Zenoh's default endpoint".to_owned()
        } else {
            c.listen.join(", ")
        }
    );
    while !crate::signals::stop_requested() {
        std::thread::sleep(Duration::from_millis(50));
    }
    use zenoh::Wait;
    let _ = session.close().wait();
    Ok(())
}
