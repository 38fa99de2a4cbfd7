//! Log set-up shared by every binary: `tracing` to stderr, filtered by `RUST_LOG` (default
//! `info`), and iceoryx2's own logger quietened to warnings.

/// Installs the global subscriber once; later calls do nothing.
pub fn init(verbose: bool) {
    init_with_default(if verbose { "debug" } else { "info" });
}

/// As [`init`], with `default` as the filter when `RUST_LOG` is not set (a binary that links
/// chatty crates quietens them here, e.g. `info,zenoh=warn`).
pub fn init_with_default(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
}
