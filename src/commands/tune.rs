//! `attitude tune`.

use std::path::PathBuf;

/// Noise parameters of the IMU from a recording at rest, by Allan deviation, and the
/// filter settings that follow.
///
/// On each gyro and accelerometer axis: the white-noise density N (angle random walk,
/// rad/s/√Hz; velocity random walk, m/s²/√Hz) from the −1/2 slope read at τ = 1 s, the
/// bias instability B from the flat floor around the minimum (floor / 0.664), and the rate
/// random walk K where the curve rises again (+1/2, read at τ = 3 s). Then the `[fuser.keel]` and
/// `[fuser.mekf]` settings to paste (the worst axis of each). Record the sensor still on a
/// steady support for 30 min to 2 h; a recording that moves, or is too short for the
/// bias-instability floor, is refused with the reason.
#[derive(Debug, clap::Args)]
pub struct Tune {
    /// Recording at rest (.mcap) or samples (.csv).
    file: PathBuf,
    /// Also draw the Allan deviation curves and the fitted lines as a PNG.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// Print JSON (for scripts) instead of a table.
    #[arg(long)]
    json: bool,
}

impl Tune {
    pub fn run(self) -> anyhow::Result<()> {
        attitude::offline::tune::run(&self.file, self.plot.as_deref(), self.json)
    }
}
