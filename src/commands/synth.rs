//! `attitude synth`.

use super::Context;
use attitude::offline;
use std::path::PathBuf;

/// Write synthetic data to files, without IPC: the hard set, or one profile.
///
/// `--set hard --out-dir DIR` writes every scenario of the hard set (flips, yaw-spins,
/// tumble, rotor-vibration, dash, banked-turn, impacts, bias-drift, mag-turns,
/// mag-disturbed, vibration-start, long-hover, long-turns) at 100, 400 and 1000 Hz as DIR/{scenario}_{rate}hz.csv, and
/// DIR/manifest.json listing them. `--profile NAME -o FILE.csv|FILE.mcap` writes one. The
/// CSV has the columns fuse/eval read (seq, t_ns, t_s, gyr_*, acc_*, mag_* when present,
/// q_* = the truth) and true_bias_x/y/z (rad/s), true_acc_bias_x/y/z (m/s²), which they
/// ignore. The same seed writes the same bytes.
#[derive(Debug, clap::Args)]
pub struct Synth {
    /// A whole set.
    #[arg(long, value_enum, conflicts_with = "profile")]
    set: Option<offline::synth::Set>,
    /// One profile (scenario) instead of a set; `static` is the noise recording for
    /// `attitude tune` (1 h at 100 Hz unless --duration/--rate say otherwise).
    #[arg(long, value_enum)]
    profile: Option<synthetic::Profile>,
    /// Sample rate(s), Hz, comma-separated or repeated (default: 100,400,1000 for a set,
    /// the profile's own for one profile).
    #[arg(long = "rate", value_name = "HZ", value_delimiter = ',')]
    rates: Vec<f64>,
    /// Noise seed (default 1, or the configuration's).
    #[arg(long)]
    seed: Option<u64>,
    /// Length of every file, s (default: each scenario's own).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Directory to write the files and manifest.json into.
    #[arg(long, value_name = "DIR", conflicts_with = "output")]
    out_dir: Option<PathBuf>,
    /// One file to write (.csv or .mcap): one profile at one rate.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    #[command(flatten)]
    noise: offline::synth::NoiseArgs,
}

impl Synth {
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        offline::synth::run(
            &offline::synth::Request {
                set: self.set,
                profile: self.profile,
                rates_hz: self.rates,
                seed: self.seed,
                duration_s: self.duration,
                out_dir: self.out_dir,
                output: self.output,
                noise: self.noise,
            },
            &ctx.cfg.reader.synthetic,
        )
    }
}
