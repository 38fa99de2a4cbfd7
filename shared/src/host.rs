//! This machine, as the recordings and health reports name it.

/// This machine's host name (the kernel's node name, what `gethostname` returns).
pub fn hostname() -> String {
    rustix::system::uname()
        .nodename()
        .to_string_lossy()
        .into_owned()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_host_name_is_the_kernels() {
        let kernel = std::fs::read_to_string("/proc/sys/kernel/hostname").expect("procfs");
        assert_eq!(super::hostname(), kernel.trim_end_matches('\n'));
    }
}
