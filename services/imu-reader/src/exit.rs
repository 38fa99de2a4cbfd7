//! The exit code each of the reader's errors means ([`shared::exit`]): a refused configuration
//! is bad usage, an input it cannot work with is permanent (a supervisor does not restart a
//! service that exits with either).

use crate::mti::MtiError;
use crate::replay::ReplayError;
use crate::service::Error;
use crate::source::SourceError;
use shared::exit::{ExitStatus, INPUT, IPC, USAGE};

impl ExitStatus for Error {
    // `Source` and `Ipc` are `transparent`: the error inside is not in the chain of sources.
    fn exit_code(&self) -> Option<u8> {
        match self {
            Error::Source(source) => source.exit_code(),
            Error::Ipc(_) => Some(IPC),
            Error::Realtime(_) | Error::ClockSync(_) => None,
        }
    }
}

impl ExitStatus for SourceError {
    fn exit_code(&self) -> Option<u8> {
        match self {
            SourceError::Synthetic(_) => Some(USAGE),
            // A port that is not there is this source's input missing; on its own (outside a
            // source) an MTi error says only whether its configuration was refused.
            SourceError::Mti(MtiError::PortMissing { .. }) => Some(INPUT),
            SourceError::Mti(e) => e.exit_code(),
            SourceError::Replay(e) => e.exit_code(),
            SourceError::Mavlink(_) => None,
        }
    }
}

impl ExitStatus for MtiError {
    fn exit_code(&self) -> Option<u8> {
        matches!(self, MtiError::Config { .. }).then_some(USAGE)
    }
}

impl ExitStatus for ReplayError {
    fn exit_code(&self) -> Option<u8> {
        Some(match self {
            ReplayError::Read { .. } | ReplayError::Damaged { .. } => INPUT,
            ReplayError::NoPath | ReplayError::Bound { .. } | ReplayError::Window { .. } => USAGE,
        })
    }
}
