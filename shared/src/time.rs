//! Host clocks. Device time (`t_device_ns`) never comes from here: it comes from the source, so a
//! replay is deterministic.

/// `CLOCK_MONOTONIC` in ns: the one host clock every process stamps latency with.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// `CLOCK_REALTIME` in ns since the Unix epoch (MCAP `log_time`).
pub fn realtime_ns() -> u64 {
    clock_ns(libc::CLOCK_REALTIME)
}

/// `CLOCK_REALTIME` − `CLOCK_MONOTONIC` now, ns: adds to a monotonic time to give the realtime
/// one (both clocks are slewed alike; only a step of the realtime clock changes it).
pub fn realtime_minus_monotonic_ns() -> i64 {
    // Read monotonic on both sides of realtime: their mean is the moment realtime was read.
    let before = monotonic_ns();
    let realtime = realtime_ns();
    let after = monotonic_ns();
    let monotonic = before / 2 + after / 2 + (before % 2 + after % 2) / 2;
    (i128::from(realtime) - i128::from(monotonic)).clamp(i128::from(i64::MIN), i128::from(i64::MAX))
        as i64
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute, so the error of one sleep
/// never adds to the next). Returns `false` when a signal cut the sleep short, so that the
/// caller can look at what the signal asked for.
pub fn sleep_until_monotonic_ns(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
    rc != libc::EINTR
}

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; clock_gettime cannot fail for these clocks.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a && a > 0);
    }

    #[test]
    fn sleeping_until_a_deadline_wakes_after_it() {
        let deadline = monotonic_ns() + 2_000_000;
        assert!(sleep_until_monotonic_ns(deadline));
        assert!(monotonic_ns() >= deadline);
        // A deadline in the past returns at once.
        assert!(sleep_until_monotonic_ns(deadline - 1_000_000));
    }

    #[test]
    fn realtime_clock_is_after_2020() {
        assert!(realtime_ns() > 1_577_836_800_000_000_000);
    }
}
