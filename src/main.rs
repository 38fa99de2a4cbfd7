//! `attitude`: the attitude-estimation pipeline in one binary: `run` starts the whole pipeline;
//! `imu-reader`, `fuser`, `logger` and `mavlink` run one service each (for systemd, or by
//! hand); `fuse`,
//! `verify`, `eval`, `plot`, `tune`, `calibrate`, `import` and `export` work on recordings
//! offline; `bench`
//! measures the filters' speed; `synth` writes synthetic data sets to files; `config` prints
//! the documented configuration or checks a file.
//!
//! Each command is in `commands/`; here the command line is parsed and a failure turned into
//! its exit code.

mod commands;

use clap::Parser;
use commands::{Cli, Context, Given};
use shared::exit::ExitStatus;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    if let Some(forward) = attitude::bridge::forwarded_args(&args) {
        // Only returns when the bridge could not be started.
        let e = attitude::bridge::exec(&forward);
        eprintln!("error: {e:#}");
        return ExitCode::from(shared::exit::FAILURE);
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(shared::exit::USAGE)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    if !cli.command.is_service() {
        tune_malloc_for_streaming();
    }
    shared::logging::init(cli.verbose);
    let cfg = match cli.common.load() {
        Ok(cfg) => cfg,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(shared::exit::USAGE);
        }
    };
    let ctx = Context {
        cfg,
        given: Given {
            flow: cli.common.flow.is_some(),
            config: cli.common.config.is_some(),
        },
        common: &cli.common,
    };
    match cli.command.run(ctx) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// Tunes glibc's malloc for the tools, whose threads (the reader, its chunk decoders, the
/// writer) allocate and free chunk-sized buffers all the time: at most two arenas (by default
/// each thread's arena keeps its own high-water mark) and a fixed mmap threshold of 256 KiB
/// (by default it rises after the first large free, and chunk buffers then fragment the heap).
/// Without both the peak RSS grew with the length of the file though nothing the tool keeps
/// does: `verify` of 4 M samples 81 MB against 28 MB, `plot` 34 MB against 26 MB (measured).
/// The services are left alone: their hot paths allocate nothing.
fn tune_malloc_for_streaming() {
    // SAFETY: mallopt only sets tunables of the allocator; called before any other thread.
    #[cfg(target_env = "gnu")]
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 10);
    }
}

/// The exit code of a failed command (see [`shared::exit`]): from the first error in the
/// chain that states one ([`ExitStatus`]); [`shared::exit::FAILURE`] otherwise.
fn exit_code(e: &anyhow::Error) -> u8 {
    shared::exit::code_of_chain(e.chain(), as_exit_status)
}

/// The error as the [`ExitStatus`] its type implements: every error type of the crates this
/// binary runs that states an exit code is listed here, and only here (anyhow's chain can
/// only be asked one type at a time).
fn as_exit_status<'a>(cause: &'a (dyn std::error::Error + 'static)) -> Option<&'a dyn ExitStatus> {
    macro_rules! first_of {
        ($($type:ty),+ $(,)?) => {
            $(
                if let Some(e) = cause.downcast_ref::<$type>() {
                    return Some(e);
                }
            )+
        };
    }
    first_of!(
        attitude::supervisor::SessionFailed,
        attitude::run::UnusableInput,
        attitude::offline::UnknownFormat,
        imu_reader::service::Error,
        imu_reader::source::SourceError,
        imu_reader::mti::MtiError,
        imu_reader::replay::ReplayError,
        synthetic::GeneratorError,
        fuser::service::Error,
        fuser::filter::FilterError,
        logger::Error,
        attitude_mavlink::service::Error,
        recording::WriteError,
        shared::config::ConfigError,
        shared::realtime::RealtimeError,
        shared::clock_sync::ClockSyncConfigError,
        shared::ipc::IpcError,
    );
    None
}
