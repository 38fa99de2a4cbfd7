//! `attitude run`.

use super::Context;
use attitude::config;
use attitude::run;
use std::path::PathBuf;

/// Run the whole pipeline (three processes), record it, and print a summary.
///
/// One-shot: it ends when its source does (10 s of synthetic IMU by default). A service
/// that dies meanwhile is restarted (see `launch`); the summary names every restart.
#[derive(Debug, clap::Args)]
pub struct Run {
    #[command(flatten)]
    services: ServiceArgs,
    /// Also write the summary as JSON to this file.
    #[arg(long, value_name = "PATH")]
    summary_json: Option<PathBuf>,
}

impl Run {
    pub fn run(self, mut ctx: Context<'_>) -> anyhow::Result<()> {
        self.services.apply(&mut ctx.cfg, ctx.given.flow)?;
        run::run(ctx.cfg, self.summary_json.as_deref())?;
        Ok(())
    }
}

/// The options of every service, for the commands that start the whole pipeline.
#[derive(Debug, clap::Args)]
pub struct ServiceArgs {
    #[command(flatten)]
    reader: imu_reader::service::Args,
    #[command(flatten)]
    fuser: fuser::service::Args,
    #[command(flatten)]
    logger: logger::service::Args,
    #[command(flatten)]
    mavlink: attitude_mavlink::service::Args,
}

impl ServiceArgs {
    /// Applies the command line over the configuration file (`flow_given`: whether `--flow`
    /// was given).
    pub fn apply(&self, cfg: &mut config::FileConfig, flow_given: bool) -> anyhow::Result<()> {
        self.reader.apply(&mut cfg.reader);
        run::match_paper_noise_to_profile(cfg, &self.fuser);
        self.fuser.apply(&mut cfg.fuser)?;
        self.logger.apply(&mut cfg.logger);
        self.mavlink.apply(&mut cfg.mavlink);
        if !flow_given && !cfg.reader.paced() {
            // An unpaced source fills any queue in milliseconds: only back-pressure keeps
            // every sample, and that is what a user replaying at max speed wants.
            cfg.pipeline.flow = shared::FlowMode::AsFastAsPossible;
        }
        Ok(())
    }
}
