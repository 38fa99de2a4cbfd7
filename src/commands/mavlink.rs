//! `attitude mavlink`.

use super::Context;
use anyhow::Context as _;

/// Send the fused attitude as MAVLink until SIGINT/SIGTERM: ATTITUDE_QUATERNION and
/// ATTITUDE at --mavlink-rate (default 50 Hz), a HEARTBEAT every second, ODOMETRY if asked.
///
/// To a ground station (udpout:127.0.0.1:14550 for QGroundControl on this machine) or a
/// flight controller (serial:/dev/ttyAMA0:921600 on its TELEM2). Body FRD, world NED, as
/// MAVLink defines them. A message the link cannot take at once is dropped and counted
/// (`overruns` on /diagnostics), never waited for.
#[derive(Debug, clap::Args)]
pub struct Mavlink {
    /// Where to send (udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT,
    /// serial:DEVICE:BAUD); or --mavlink URL, or [mavlink] url in the configuration.
    url: Option<mavlink_wire::url::LinkUrl>,
    #[command(flatten)]
    mavlink: attitude_mavlink::service::Args,
}

impl Mavlink {
    pub fn run(self, mut ctx: Context<'_>) -> anyhow::Result<()> {
        self.mavlink.apply(&mut ctx.cfg.mavlink);
        if let Some(url) = self.url {
            ctx.cfg.mavlink.url = Some(url);
        }
        ctx.cfg.mavlink.validate()?;
        attitude_mavlink::service::run(&ctx.cfg.pipeline, &ctx.cfg.mavlink)
            .context("mavlink failed")?;
        Ok(())
    }
}
