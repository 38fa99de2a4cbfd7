//! The exit codes of every `attitude` command and service, so that a script (or systemd's
//! `RestartPreventExitStatus=`) can tell failures apart. docs/on-the-vehicle.md lists them.

/// Success (`verify`: the attitudes are reproduced bit for bit).
pub const OK: u8 = 0;
/// A failure not listed below: a bad input file, a tool or service that failed, `verify`
/// finding a mismatch, a service of `run` that failed.
pub const FAILURE: u8 = 1;
/// Bad usage: the command line or the configuration (file or values) is wrong; running it
/// again unchanged fails again.
pub const USAGE: u8 = 2;
/// The IPC could not be set up or used (iceoryx2 shared memory; services of the same prefix
/// made with the other flow mode; …).
pub const IPC: u8 = 3;
/// The recording could not be written (disk full, no permission, an existing file that is
/// not to be overwritten).
pub const RECORDING: u8 = 4;
/// This input cannot be worked with: a recording to replay that is damaged, empty, a directory
/// or missing; a serial port that does not exist. Permanent: a supervisor does not restart a
/// service that exits with it (nor with [`USAGE`]).
pub const INPUT: u8 = 5;

/// An error that says which kind of failure it is: the exit code of a command that fails
/// with it. Each error type states its code here, once; [`code_of_chain`] finds it.
pub trait ExitStatus {
    /// The exit code this error means, or `None` when it does not say (then its sources, and
    /// in the end [`FAILURE`], decide).
    fn exit_code(&self) -> Option<u8>;
}

/// The exit code of a failed command: that of the first error in `chain` (outermost first)
/// that states one, as `as_status` finds it; [`FAILURE`] when none does.
pub fn code_of_chain<'a>(
    chain: impl IntoIterator<Item = &'a (dyn std::error::Error + 'static)>,
    as_status: impl Fn(&'a (dyn std::error::Error + 'static)) -> Option<&'a dyn ExitStatus>,
) -> u8 {
    chain
        .into_iter()
        .find_map(|cause| as_status(cause)?.exit_code())
        .unwrap_or(FAILURE)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Says(Option<u8>, Option<Box<Says>>);

    impl std::fmt::Display for Says {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "says {:?}", self.0)
        }
    }

    impl std::error::Error for Says {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            self.1.as_deref().map(|s| s as _)
        }
    }

    impl ExitStatus for Says {
        fn exit_code(&self) -> Option<u8> {
            self.0
        }
    }

    fn code(e: &Says) -> u8 {
        let mut chain: Vec<&(dyn std::error::Error + 'static)> = vec![e];
        while let Some(next) = chain[chain.len() - 1].source() {
            chain.push(next);
        }
        code_of_chain(chain, |c| c.downcast_ref::<Says>().map(|s| s as _))
    }

    #[test]
    fn the_outermost_error_that_states_a_code_decides() {
        let e = Says(
            None,
            Some(Box::new(Says(
                Some(IPC),
                Some(Box::new(Says(Some(USAGE), None))),
            ))),
        );
        assert_eq!(code(&e), IPC);
    }

    #[test]
    fn a_chain_that_states_no_code_is_a_failure() {
        assert_eq!(code(&Says(None, Some(Box::new(Says(None, None))))), FAILURE);
    }
}
