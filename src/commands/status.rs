//! `attitude status`.

use super::Context;

/// Show what a running pipeline is doing: each process up or down, pid, rate, gaps,
/// latency, CPU, memory, queue depth and filter health.
///
/// Reads the health reports every process publishes about once a second (what the logger
/// records as /diagnostics) and iceoryx2's list of nodes, for the pipeline of --prefix
/// (and the same iceoryx2 root), however it was started: `run`, systemd or by hand. A
/// process is `up` while it reports, `stale` when its node lives but it has not reported
/// for 3 s (stopped, hung), `stopped` after a clean exit, `down` when it was killed or is
/// not there. It only watches: it creates no service, claims nothing, removes nothing.
#[derive(Debug, clap::Args)]
pub struct Status {
    /// Print the state once as JSON and exit, after listening for reports 2.2 × --interval
    /// (two reports of each process, for its rate, with the default 1 s).
    #[arg(long)]
    json: bool,
    /// Redraw period of the live view, s.
    #[arg(long, value_name = "S", default_value_t = 1.0, value_parser = parse_interval)]
    interval: f64,
}

impl Status {
    pub fn run(self, ctx: Context<'_>) -> anyhow::Result<()> {
        attitude::status::run(
            &ctx.cfg.pipeline,
            attitude::status::Request {
                json: self.json,
                interval: std::time::Duration::from_secs_f64(self.interval),
            },
        )?;
        Ok(())
    }
}

/// A redraw period: 0.1 to 60 s.
fn parse_interval(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.1..=60.0).contains(&v) => Ok(v),
        _ => Err(format!("{text:?} is not a period of 0.1 to 60 s")),
    }
}
