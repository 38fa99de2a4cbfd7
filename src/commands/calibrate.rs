//! `attitude calibrate`.

use attitude::offline;

/// Calibrate a sensor from a recording: the magnetometer's hard and soft iron (`mag`), the
/// accelerometer's bias, scale and misalignment and the gyro's bias (`imu`).
///
/// Prints the fit, how far the recording supports it (coverage, residual before and after)
/// and the `[fuser.calibration]` section to use; `--write FILE` puts it into a
/// configuration file, keeping the rest of it. The fuser applies it to every raw sample
/// before the filter, live and offline; the recording keeps the raw values and records
/// the calibration with the filter, so `verify` reproduces the run.
#[derive(Debug, clap::Args)]
pub struct Calibrate {
    #[command(subcommand)]
    what: offline::calibrate::What,
}

impl Calibrate {
    pub fn run(self) -> anyhow::Result<()> {
        offline::calibrate::run(&self.what)
    }
}
