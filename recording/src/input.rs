//! [`open_input`]: an input file opened only if it is a regular file.
//!
//! A FIFO, a device or a socket given as a recording would make a tool wait for ever (opening a
//! FIFO blocks until a writer comes; a read then cannot seek) or read something that is no
//! file. Every reader opens its input here: without blocking, and then refuses anything but a
//! regular file (a symbolic link to one is one), saying what it is.
//!
//! ```
//! let dir = tempfile::tempdir()?;
//! let err = recording::input::open_input(dir.path()).unwrap_err();
//! assert!(err.to_string().contains("a directory, not a regular file"), "{err}");
//! # Ok::<(), std::io::Error>(())
//! ```

use std::fs::{File, OpenOptions};
use std::io;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// Opens `path` for reading if it is a regular file; else an `InvalidInput` error naming what
/// it is.
pub fn open_input(path: &Path) -> io::Result<File> {
    // O_NONBLOCK: opening a FIFO without a writer returns at once instead of waiting; a regular
    // file ignores the flag.
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    let kind = file.metadata()?.file_type();
    if kind.is_file() {
        return Ok(file);
    }
    let what = if kind.is_dir() {
        "a directory"
    } else if kind.is_fifo() {
        "a FIFO (named pipe)"
    } else if kind.is_char_device() || kind.is_block_device() {
        "a device"
    } else if kind.is_socket() {
        "a socket"
    } else {
        "not a file"
    };
    Err(io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("it is {what}, not a regular file (the tools read recordings from files)"),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fifo_is_refused_at_once_without_a_writer() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("f.mcap");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let err = open_input(&fifo).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("FIFO"), "{err}");
        let file = dir.path().join("r.mcap");
        std::fs::write(&file, b"x").unwrap();
        assert!(open_input(&file).is_ok());
    }
}
