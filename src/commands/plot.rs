//! `attitude plot`.

use attitude::offline;
use std::path::PathBuf;

/// Plot one angle over time (accelerometer only, gyro only, filter, reference) and the
/// errors over time, as a PNG: the paper's Figure 1/2 view.
#[derive(Debug, clap::Args)]
pub struct Plot {
    /// Recording (.mcap) or samples (.csv); without a recorded estimate the filter is run.
    file: PathBuf,
    /// PNG file to write.
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// The angle to plot.
    #[arg(long, value_enum, default_value = "roll")]
    angle: offline::plot::Angle,
    /// Accept an input with damaged chunks: use what could be read (each damaged part is
    /// still reported on stderr). Without it a damaged input fails with exit code 1.
    #[arg(long)]
    allow_damaged: bool,
}

impl Plot {
    pub fn run(self) -> anyhow::Result<()> {
        offline::plot::run(&self.file, &self.output, self.angle, self.allow_damaged)
    }
}
