//! `attitude bridge`.

/// Run the bridge service: the pipeline's topics live to Foxglove (WebSocket) and over Zenoh.
///
/// The `attitude-bridge` binary beside this one does the work (`attitude bridge --help`
/// shows its options); `run` starts it when the configuration has a `[bridge]` section.
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct Bridge {
    /// The bridge's options.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<std::ffi::OsString>,
}

impl Bridge {
    pub fn run(mut self) -> anyhow::Result<()> {
        self.args.insert(0, "bridge".into());
        // Only returns when the bridge could not be started.
        Err(attitude::bridge::exec(&self.args))
    }
}
