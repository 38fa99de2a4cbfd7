//! `attitude imu-reader`.

use super::Context;
use anyhow::Context as _;

/// Run the imu-reader service alone: read a source and publish its samples.
#[derive(Debug, clap::Args)]
pub struct ImuReader {
    #[command(flatten)]
    reader: imu_reader::service::Args,
    /// Wait for this many sample subscribers before the first sample.
    #[arg(long, value_name = "N")]
    wait_for_subscribers: Option<usize>,
}

impl ImuReader {
    pub fn run(self, mut ctx: Context<'_>) -> anyhow::Result<()> {
        self.reader.apply(&mut ctx.cfg.reader);
        if let Some(n) = self.wait_for_subscribers {
            ctx.cfg.reader.wait_for_subscribers = n;
        }
        imu_reader::service::run(&ctx.cfg.pipeline, &ctx.cfg.reader)
            .context("imu-reader failed")?;
        Ok(())
    }
}
