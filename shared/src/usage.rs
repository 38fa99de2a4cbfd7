//! What this process costs the machine, for its health reports: CPU time (getrusage) and
//! resident memory (`/proc/self/statm`).

/// CPU time and memory of this process now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ProcessUsage {
    /// User plus system CPU time since the process started, ns.
    pub cpu_time_ns: u64,
    /// Resident set size, bytes (0 where `/proc` is not readable).
    pub rss_bytes: u64,
}

impl ProcessUsage {
    /// Measures this process.
    pub fn now() -> Self {
        Self {
            cpu_time_ns: cpu_time_ns(),
            rss_bytes: rss_bytes().unwrap_or(0),
        }
    }
}

fn cpu_time_ns() -> u64 {
    // SAFETY: getrusage(2) fills a zeroed struct we own; RUSAGE_SELF cannot be invalid.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut usage) != 0 {
            return 0;
        }
        usage
    };
    let ns = |t: libc::timeval| {
        (t.tv_sec.max(0) as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add((t.tv_usec.max(0) as u64).saturating_mul(1000))
    };
    ns(usage.ru_utime).saturating_add(ns(usage.ru_stime))
}

fn rss_bytes() -> Option<u64> {
    // statm: size resident shared text lib data dt, in pages.
    let text = std::fs::read_to_string("/proc/self/statm").ok()?;
    let resident: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf(3) has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(resident.saturating_mul(u64::try_from(page).ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_grows_with_work_and_memory_is_reported() {
        let before = ProcessUsage::now();
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
        }
        std::hint::black_box(x);
        let after = ProcessUsage::now();
        assert!(after.cpu_time_ns > before.cpu_time_ns);
        assert!(after.rss_bytes > 1 << 20, "{after:?}");
    }
}
