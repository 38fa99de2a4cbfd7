//! `attitude fuser`.

use super::Context;
use anyhow::Context as _;

/// Run the fuser service alone: fuse every published sample into an attitude.
#[derive(Debug, clap::Args)]
pub struct Fuser {
    #[command(flatten)]
    fuser: fuser::service::Args,
    /// Wait for this many attitude subscribers before consuming samples.
    #[arg(long, value_name = "N")]
    wait_for_subscribers: Option<usize>,
}

impl Fuser {
    pub fn run(self, mut ctx: Context<'_>) -> anyhow::Result<()> {
        self.fuser.apply(&mut ctx.cfg.fuser)?;
        if let Some(n) = self.wait_for_subscribers {
            ctx.cfg.fuser.wait_for_subscribers = n;
        }
        fuser::service::run(&ctx.cfg.pipeline, &ctx.cfg.fuser).context("fuser failed")?;
        Ok(())
    }
}
