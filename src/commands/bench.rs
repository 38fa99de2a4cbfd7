//! `attitude bench`.

/// Each filter's in-memory throughput on one thread (samples/s, ns per step, share of a
/// core at 2 kHz).
///
/// On a standard motion made once in memory by the synthetic source (1 kHz, several
/// sinusoids, rotor vibration, noise, gyro bias); each filter built and stepped as the
/// fuser does; one warm-up pass, then the median of the timed passes.
#[derive(Debug, clap::Args)]
pub struct Bench {
    /// The filter to measure (repeat for several); default: every filter.
    #[arg(long = "filter", value_enum, value_name = "NAME")]
    filters: Vec<fuser::filter::FilterKind>,
    /// Samples per pass.
    #[arg(long, value_name = "N", default_value_t = 1_000_000)]
    samples: usize,
    /// Timed passes per filter (the median is reported).
    #[arg(long, value_name = "R", default_value_t = 5)]
    repeats: usize,
    /// Print JSON (for scripts) instead of a table.
    #[arg(long)]
    json: bool,
}

impl Bench {
    pub fn run(self) -> anyhow::Result<()> {
        attitude::offline::bench::run(&self.filters, self.samples, self.repeats, self.json)
    }
}
