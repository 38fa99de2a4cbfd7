//! The exit code each of the fuser's errors means ([`shared::exit`]).

use crate::filter::FilterError;
use crate::service::Error;
use shared::exit::{ExitStatus, IPC, USAGE};

impl ExitStatus for Error {
    // `Config` and `Ipc` are `transparent`: the error inside is not in the chain of sources.
    fn exit_code(&self) -> Option<u8> {
        match self {
            Error::Config(_) => Some(USAGE),
            Error::Ipc(_) => Some(IPC),
            Error::Realtime(_) => None,
        }
    }
}

/// A filter configuration the filter refuses is bad usage.
impl ExitStatus for FilterError {
    fn exit_code(&self) -> Option<u8> {
        Some(USAGE)
    }
}
