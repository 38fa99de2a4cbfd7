//! `attitude summary`.

use std::path::PathBuf;

/// The summary `attitude run` prints, of any recording: samples, gaps, latency, accuracy.
///
/// Streamed in bounded memory, so a recording of hours takes no more memory than one of
/// seconds (latency percentiles from a log histogram, within 0.8 %).
#[derive(Debug, clap::Args)]
pub struct Summary {
    /// The recording (.mcap), or the configured output of a split one.
    file: PathBuf,
    /// Print JSON (for scripts) instead of a table.
    #[arg(long)]
    json: bool,
    /// Accept a recording with damaged chunks (each damaged part is still reported on
    /// stderr).
    #[arg(long)]
    allow_damaged: bool,
}

impl Summary {
    pub fn run(self) -> anyhow::Result<()> {
        let (summary, rec) = attitude::summary::summarize_file(&self.file)?;
        attitude::offline::report_input(&rec, self.allow_damaged)?;
        if self.json {
            println!("{}", serde_json::to_string_pretty(&summary)?);
        } else {
            print!("{}", attitude::summary::render(&summary));
        }
        Ok(())
    }
}
