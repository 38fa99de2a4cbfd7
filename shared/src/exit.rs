//! The exit codes of every `attitude` command and service, so that a script (or systemd's
//! `RestartPreventExitStatus=`) can tell failures apart. The README lists them.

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
