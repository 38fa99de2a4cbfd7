//! `attitude eval`.

use attitude::offline;
use std::path::PathBuf;

/// Accuracy of an estimate against the reference orientation.
///
/// Inclination error (angle between the true and the estimated vertical), roll, pitch and
/// yaw errors (yaw only where the filter has a heading reference), RMSE and maximum, over
/// the file and per window of time, next to the accelerometer-only and gyro-only solutions.
#[derive(Debug, clap::Args)]
pub struct Eval {
    /// File with the estimate (.mcap or .csv).
    file: PathBuf,
    /// Take the reference from this file's samples instead (.mcap or .csv), matched by
    /// device time.
    #[arg(long, value_name = "FILE2")]
    against: Option<PathBuf>,
    /// Print JSON (for scripts) instead of a table.
    #[arg(long)]
    json: bool,
    /// Window length of the errors over time, s.
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = offline::eval::parse_window)]
    window: f64,
    /// Accept an input with damaged chunks: use what could be read (each damaged part is
    /// still reported on stderr). Without it a damaged input fails with exit code 1.
    #[arg(long)]
    allow_damaged: bool,
}

impl Eval {
    pub fn run(self) -> anyhow::Result<()> {
        offline::eval::run(
            &self.file,
            self.against.as_deref(),
            self.json,
            self.window,
            self.allow_damaged,
        )
    }
}
