//! `attitude fuse`.

use super::Context;
use attitude::offline;
use std::path::PathBuf;

/// Run the filter over a file offline (no IPC, as fast as the machine goes).
///
/// The same filter code as the live fuser, so the same bits. INPUT and OUTPUT are MCAP or
/// CSV, by extension. The filter is the one the input's metadata records (else the
/// defaults), with the options given on top. An MCAP output is a complete recording
/// (samples, reference, attitudes, metadata saying how it was made) that `verify` and
/// `eval` accept; a CSV output has one estimate per row (seq, t_ns, t_s, q_w … q_z,
/// roll/pitch/yaw in degrees, gyro bias, status).
#[derive(Debug, clap::Args)]
pub struct Fuse {
    /// Recording (.mcap) or samples (.csv) to fuse.
    input: PathBuf,
    /// File to write (.mcap or .csv).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// Read everything, then filter, then write, instead of overlapping the three (slower;
    /// the reference the default is measured and tested against).
    #[arg(long)]
    phased: bool,
    /// Accept an input with damaged chunks: use what could be read (each damaged part is
    /// still reported on stderr). Without it a damaged input fails with exit code 1.
    #[arg(long)]
    allow_damaged: bool,
    #[command(flatten)]
    filter: fuser::service::Args,
}

impl Fuse {
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        let mode = if self.phased {
            offline::fuse::Mode::Phased
        } else {
            offline::fuse::Mode::Streamed
        };
        offline::fuse::run(
            &self.input,
            &self.output,
            &offline::FilterChoice::new(self.filter, &ctx.cfg, ctx.given.config),
            mode,
            self.allow_damaged,
        )
    }
}
