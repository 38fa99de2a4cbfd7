//! `attitude verify`.

use super::Context;
use attitude::offline;
use std::path::PathBuf;

/// Check that a recording's attitudes are reproduced bit for bit by re-running its filter.
///
/// Rebuilds the filter from the recorded fuser metadata (or the options given), runs it on
/// exactly the samples the live fuser saw, and compares every recorded attitude field but
/// the host times. Exit 0 when reproduced, 1 when not (the first mismatch is named). A
/// recording whose logger was killed is verified up to its last complete chunk.
#[derive(Debug, clap::Args)]
pub struct Verify {
    /// The recording (.mcap).
    file: PathBuf,
    /// Accept an input with damaged chunks: use what could be read (each damaged part is
    /// still reported on stderr). Without it a damaged input fails with exit code 1.
    #[arg(long)]
    allow_damaged: bool,
    #[command(flatten)]
    filter: fuser::service::Args,
}

impl Verify {
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        offline::verify::run(
            &self.file,
            &offline::FilterChoice::new(self.filter, &ctx.cfg, ctx.given.config),
            self.allow_damaged,
        )
    }
}
