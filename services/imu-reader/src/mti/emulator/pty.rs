//! The pseudo-terminal the emulated device talks through: the device end of a pty pair,
//! behind a symlink that is moved atomically to each new pty (after a hang-up).

use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long a read of the host's bytes waits: the device thread's loop period.
pub(super) const POLL: Duration = Duration::from_millis(2);
/// The loop period when the delivery has a timer to keep.
pub(super) const FINE_POLL: Duration = Duration::from_micros(200);

/// One pty pair: the master the device talks through, and a slave kept open so the pty lives
/// (and buffers) while no host has it open.
pub(super) struct Pty {
    master: TTYPort,
    _slave: std::fs::File,
}

impl Pty {
    /// Reads what the host sent (waits at most [`POLL`]).
    pub(super) fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.master.read(buf)
    }

    /// How long a read waits from now on.
    pub(super) fn set_poll(&mut self, poll: Duration) {
        let _ = self.master.set_timeout(poll);
    }

    /// Writes all of `data` to the host.
    pub(super) fn write_all(&mut self, mut data: &[u8]) -> std::io::Result<()> {
        while !data.is_empty() {
            let n = self.master.write(data)?;
            if n == 0 {
                return Err(std::io::ErrorKind::WriteZero.into());
            }
            data = data.get(n..).unwrap_or(&[]);
        }
        Ok(())
    }

    /// A fresh pty pair, with `link` pointing at its device end.
    pub(super) fn open(link: &Path) -> std::io::Result<Self> {
        let (master, slave, target) = open_pty()?;
        let mut master = master;
        master.set_timeout(POLL).map_err(std::io::Error::from)?;
        // Point the link at the new pty atomically (a reader never sees a half-made link).
        let tmp = link.with_extension("new");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&target, &tmp)?;
        std::fs::rename(&tmp, link)?;
        Ok(Self {
            master,
            _slave: slave,
        })
    }
}

/// A pty pair whose descriptors are close-on-exec from the start, so that processes a test
/// spawns (the reader under test) never inherit the device end: a hang-up must really hang up.
/// (`serialport::TTYPort::pair` leaves both inheritable.)
fn open_pty() -> std::io::Result<(TTYPort, std::fs::File, PathBuf)> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::FromRawFd;
    let last = std::io::Error::last_os_error;
    // SAFETY: plain libc calls on a descriptor this function owns until it is handed to
    // `TTYPort` (which closes it); `name` is a valid buffer of the given length.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC);
        if fd < 0 {
            return Err(last());
        }
        let master = TTYPort::from_raw_fd(fd);
        if libc::grantpt(fd) != 0 || libc::unlockpt(fd) != 0 {
            return Err(last());
        }
        let mut name = [0 as libc::c_char; 128];
        if libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) != 0 {
            return Err(last());
        }
        let path = PathBuf::from(
            std::ffi::CStr::from_ptr(name.as_ptr())
                .to_string_lossy()
                .into_owned(),
        );
        let slave = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY)
            .open(&path)?;
        let sfd = std::os::unix::io::AsRawFd::as_raw_fd(&slave);
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(sfd, &mut t) != 0 {
            return Err(last());
        }
        libc::cfmakeraw(&mut t);
        if libc::tcsetattr(sfd, libc::TCSANOW, &t) != 0 {
            return Err(last());
        }
        Ok((master, slave, path))
    }
}
