//! `attitude logger`.

use super::Context;
use anyhow::Context as _;

/// Run the logger service alone: record every topic to MCAP until SIGINT/SIGTERM.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "A remote vehicle over Zenoh: attitude logger --source zenoh --vehicle NAME -o flight.mcap \
                  [--connect tcp/HOST:7447] (runs attitude-bridge; see attitude-bridge logger --help)"
)]
pub struct Logger {
    #[command(flatten)]
    logger: logger::service::Args,
}

impl Logger {
    pub fn run(self, mut ctx: Context<'_>) -> anyhow::Result<()> {
        self.logger.apply(&mut ctx.cfg.logger);
        logger::service::run(&ctx.cfg.pipeline, &ctx.cfg.logger).context("logger failed")?;
        Ok(())
    }
}
