//! Log set-up shared by every binary: `tracing` to stderr, filtered by `RUST_LOG` (default
//! `info`), and iceoryx2's own logger quietened to warnings and sent through `tracing` too.
//!
//! Colour (ANSI escape codes) only when stderr is a terminal and `NO_COLOR` is not set
//! (<https://no-color.org>: any non-empty value): a log that goes to a file, a pipe or the
//! journal (`attitude launch 2>log`, systemd) is read by machines and by `grep`, which escape
//! codes get in the way of.

use std::io::IsTerminal;

/// Installs the global subscriber once; later calls do nothing.
pub fn init(verbose: bool) {
    init_with_default(if verbose { "debug" } else { "info" });
}

/// As [`init`], with `default` as the filter when `RUST_LOG` is not set (a binary that links
/// chatty crates quietens them here, e.g. `info,zenoh=warn`).
pub fn init_with_default(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let colour = colour_wanted(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    );
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour)
        .with_target(false)
        .try_init();
    // iceoryx2's default logger writes its own colour codes whatever stderr is: its messages go
    // through `tracing` instead, formatted (and coloured or not) as ours.
    iceoryx2::prelude::set_logger(&IOX2_TO_TRACING);
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
}

/// Whether to colour: stderr is a terminal and `NO_COLOR` is unset or empty.
fn colour_wanted(stderr_is_terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    stderr_is_terminal && no_color.is_none_or(|v| v.is_empty())
}

/// iceoryx2's log records as `tracing` events.
struct Iox2ToTracing;

static IOX2_TO_TRACING: Iox2ToTracing = Iox2ToTracing;

impl iceoryx2_log::Log for Iox2ToTracing {
    fn log(
        &self,
        level: iceoryx2_log::LogLevel,
        origin: std::fmt::Arguments,
        message: std::fmt::Arguments,
    ) {
        use iceoryx2_log::LogLevel;
        match level {
            LogLevel::Trace => tracing::trace!("iceoryx2: {origin}: {message}"),
            LogLevel::Debug => tracing::debug!("iceoryx2: {origin}: {message}"),
            LogLevel::Info => tracing::info!("iceoryx2: {origin}: {message}"),
            LogLevel::Warn => tracing::warn!("iceoryx2: {origin}: {message}"),
            LogLevel::Error | LogLevel::Fatal => {
                tracing::error!("iceoryx2: {origin}: {message}")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::colour_wanted;
    use std::ffi::OsStr;

    #[test]
    fn colour_only_on_a_terminal_and_never_with_no_color_set() {
        assert!(colour_wanted(true, None));
        assert!(colour_wanted(true, Some(OsStr::new(""))));
        assert!(!colour_wanted(true, Some(OsStr::new("1"))));
        assert!(!colour_wanted(false, None));
        assert!(!colour_wanted(false, Some(OsStr::new("1"))));
    }
}
