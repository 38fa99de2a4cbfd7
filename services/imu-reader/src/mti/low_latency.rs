//! The serial port at low latency: `ASYNC_LOW_LATENCY` through `TIOCGSERIAL`/`TIOCSSERIAL`.
//!
//! A USB serial adapter holds received bytes until its buffer fills or its latency timer runs
//! out (16 ms by default on FTDI chips), so samples arrive in bursts up to 16 ms late. With
//! `ASYNC_LOW_LATENCY` the `ftdi_sio` driver sets that timer to 1 ms (and the tty layer pushes
//! bytes to the reader at once). Drivers without the ioctl (a pseudo-terminal, CDC-ACM
//! devices, some adapters) refuse it: that is said in the log and is not an error, since the
//! clock sync tracks the bursts anyway (README, "Serial latency", has the udev rule that sets
//! the FTDI timer for any program).

use std::os::fd::AsRawFd;

/// `ASYNC_LOW_LATENCY` of `<linux/tty_flags.h>` (bit 13).
const ASYNC_LOW_LATENCY: libc::c_int = 1 << 13;
/// `TIOCGSERIAL` and `TIOCSSERIAL` of `<asm-generic/ioctls.h>`.
const TIOCGSERIAL: libc::c_ulong = 0x541E;
const TIOCSSERIAL: libc::c_ulong = 0x541F;

/// `struct serial_struct` of `<linux/serial.h>`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct SerialStruct {
    kind: libc::c_int,
    line: libc::c_int,
    port: libc::c_uint,
    irq: libc::c_int,
    flags: libc::c_int,
    xmit_fifo_size: libc::c_int,
    custom_divisor: libc::c_int,
    baud_base: libc::c_int,
    close_delay: libc::c_ushort,
    io_type: libc::c_char,
    reserved_char: [libc::c_char; 1],
    hub6: libc::c_int,
    closing_wait: libc::c_ushort,
    closing_wait2: libc::c_ushort,
    iomem_base: *mut libc::c_uchar,
    iomem_reg_shift: libc::c_ushort,
    port_high: libc::c_uint,
    iomap_base: libc::c_ulong,
}

/// What asking for low latency did.
#[derive(Debug)]
pub enum LowLatency {
    /// The flag is now set.
    Set,
    /// It was set already.
    AlreadySet,
    /// The driver has no such setting (a pty, CDC-ACM) or refused it: what the OS said.
    Unsupported(std::io::Error),
}

/// Sets `ASYNC_LOW_LATENCY` on the open port `fd`.
pub fn set_low_latency(fd: &impl AsRawFd) -> LowLatency {
    let fd = fd.as_raw_fd();
    // SAFETY: an all-zero `serial_struct` is valid (a null pointer, zero numbers); the ioctls
    // read and write exactly that struct on a descriptor the caller keeps open.
    let mut serial: SerialStruct = unsafe { std::mem::zeroed() };
    if unsafe { libc::ioctl(fd, TIOCGSERIAL as _, &mut serial) } != 0 {
        return LowLatency::Unsupported(std::io::Error::last_os_error());
    }
    if serial.flags & ASYNC_LOW_LATENCY != 0 {
        return LowLatency::AlreadySet;
    }
    serial.flags |= ASYNC_LOW_LATENCY;
    // SAFETY: as above.
    if unsafe { libc::ioctl(fd, TIOCSSERIAL as _, &serial) } != 0 {
        return LowLatency::Unsupported(std::io::Error::last_os_error());
    }
    LowLatency::Set
}

/// [`set_low_latency`], and a log line that says what it did on `path`.
pub fn request_low_latency(fd: &impl AsRawFd, path: &str) -> LowLatency {
    let result = set_low_latency(fd);
    match &result {
        LowLatency::Set => tracing::info!(port = path, "serial port set to low latency"),
        LowLatency::AlreadySet => tracing::debug!(port = path, "serial port at low latency"),
        LowLatency::Unsupported(e) => tracing::info!(
            port = path,
            "the serial port's driver cannot be set to low latency ({e}): samples may arrive in \
             bursts (the clock sync tracks them); for an FTDI adapter see the README's udev rule"
        ),
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_struct_has_the_kernels_size() {
        // 72 bytes on 64-bit Linux (x86_64, aarch64), as `sizeof(struct serial_struct)`.
        if std::mem::size_of::<libc::c_ulong>() == 8 {
            assert_eq!(std::mem::size_of::<SerialStruct>(), 72);
        }
    }

    #[test]
    fn a_pseudo_terminal_cannot_be_set_to_low_latency_and_says_so_without_failing() {
        let (master, _slave) = serialport::TTYPort::pair().expect("a pty pair");
        assert!(matches!(
            request_low_latency(&master, "pty"),
            LowLatency::Unsupported(_)
        ));
    }
}
