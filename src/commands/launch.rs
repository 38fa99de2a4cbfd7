//! `attitude launch`.

use super::run::ServiceArgs;
use super::Context;

/// Run the pipeline on the vehicle: the three services supervised until SIGINT/SIGTERM.
///
/// A service that dies is restarted with a back-off (and given up after too many restarts
/// in a row, `[supervisor]` in the configuration); the others keep running, so the fuser
/// goes on publishing attitudes while the logger is down. A restarted logger records into
/// NAME.restartN.mcap beside the output; a restarted imu-reader starts a new session that
/// the fuser notices and starts again from. SIGTERM stops the services in the order of the
/// data (reader, fuser, logger), so no published sample is lost. The services die with
/// the supervisor, even when it is killed. Exit status 0 when stopped with every service
/// healthy, 1 when one was given up.
#[derive(Debug, clap::Args)]
pub struct Launch {
    #[command(flatten)]
    services: ServiceArgs,
}

impl Launch {
    pub fn run(self, mut ctx: Context<'_>) -> anyhow::Result<()> {
        self.services.apply(&mut ctx.cfg, ctx.given.flow)?;
        attitude::run::launch(ctx.cfg)?;
        Ok(())
    }
}
