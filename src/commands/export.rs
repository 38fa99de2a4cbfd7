//! `attitude export`.

use attitude::offline;
use std::path::PathBuf;

/// Write a recording's samples, and its estimates where recorded, as CSV (one row per
/// sample; the file can be fused or imported again), or as an MCAP recording with every
/// channel at full rate (the `ros` profile: /imu/data as sensor_msgs/Imu, /attitude,
/// /attitude/pose, /imu/reference, …) from a compact one.
#[derive(Debug, clap::Args)]
pub struct Export {
    /// The recording (.mcap).
    file: PathBuf,
    /// File to write: .csv, or .mcap for every channel at full rate.
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// Accept an input with damaged chunks: use what could be read (each damaged part is
    /// still reported on stderr). Without it a damaged input fails with exit code 1.
    #[arg(long)]
    allow_damaged: bool,
}

impl Export {
    pub fn run(self) -> anyhow::Result<()> {
        offline::convert::export(&self.file, &self.output, self.allow_damaged)
    }
}
