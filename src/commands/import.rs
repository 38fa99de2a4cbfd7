//! `attitude import`.

use super::Context;
use attitude::{import_xbus, offline};
use clap::Subcommand;
use std::path::PathBuf;

/// Make a recording (.mcap) from another format.
#[derive(Debug, clap::Args)]
pub struct Import {
    #[command(subcommand)]
    format: ImportFormat,
}

impl Import {
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        match self.format {
            ImportFormat::Xbus { file, output } => {
                import_xbus::run(&file, &output, &ctx.cfg.reader.mti)
            }
            ImportFormat::Csv { file, output } => offline::convert::import_csv(&file, &output),
        }
    }
}

/// Formats `attitude import` reads.
#[derive(Debug, Subcommand)]
pub enum ImportFormat {
    /// A raw byte dump of an MTi's serial stream, or an MT Manager .mtb log (header, then Xbus
    /// messages), decoded as the live mti source decodes.
    Xbus {
        /// The dump or .mtb file.
        file: PathBuf,
        /// The MCAP file to write.
        #[arg(short, long, value_name = "PATH")]
        output: PathBuf,
    },
    /// CSV with a header row: t_s (or t_ns), gyr_x gyr_y gyr_z (rad/s), acc_x acc_y acc_z
    /// (m/s², specific force); optional mag_x mag_y mag_z, reference q_w q_x q_y q_z (scalar
    /// first, body → world; NaN allowed); other columns are ignored. Body frame x forward,
    /// y left, z up.
    Csv {
        /// The CSV file.
        file: PathBuf,
        /// The recording to write (.mcap).
        #[arg(short, long, value_name = "FILE")]
        output: PathBuf,
    },
}
