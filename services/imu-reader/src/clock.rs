//! Every sample's measurement time on the host's clock: the reader's use of
//! [`shared::clock_sync::ClockSync`] on the pairs (device time, arrival time) of its source, and
//! what it reports of the fit.
//!
//! The configured constant delay (`[reader.clock_sync] constant_delay_ns`) is the part of the
//! transport delay no one-way estimator can observe: what the fastest sample still took from
//! its measurement to the reader. It depends on the source:
//!
//! - `mti`: the device's output latency (Xsens gives about 1–2 ms from sampling to the start of
//!   the message for the calibrated inertial data of the MTi-1/600 series; measure yours) plus
//!   the message's time on the wire (bytes × 10 / baud: 2 ms for 230 bytes at 115200 baud),
//!   plus an adapter with `ASYNC_LOW_LATENCY` (about 1 ms for FTDI; up to 16 ms without it,
//!   which the fit then tracks as delay jitter, but whose minimum it cannot see).
//! - `mavlink`: the autopilot's time from sampling to sending (its IMU loop) plus the link.
//! - `synthetic` (real time) and `replay`: the reader's own wake-up latency, tens of µs: 0.
//!
//! The default is 0: the estimate is then the minimum-delay line itself.

use shared::clock_sync::{ClockSync, ClockSyncConfig};
use shared::latency::LatencyWindow;
use shared::{ClockSyncReport, Health, ImuSample, SampleFlags};

/// The reader's clock sync: stamps each sample's measurement time and keeps the jitter of the
/// report interval.
#[derive(Debug)]
pub struct SampleClock {
    sync: ClockSync,
    /// Arrival minus estimated measurement time of the samples of the report interval.
    delays: LatencyWindow,
    /// The source's session when the last sample came.
    session: Option<u64>,
}

impl SampleClock {
    /// A clock sync with `cfg` (checked by [`ClockSyncConfig::validate`] beforehand).
    pub fn new(cfg: ClockSyncConfig) -> Self {
        Self {
            sync: ClockSync::new(cfg),
            delays: LatencyWindow::new(),
            session: None,
        }
    }

    /// Sets `sample.t_host_measured_ns` from its device and arrival times (`t_device_ns`,
    /// `t_host_ns`), and [`SampleFlags::TIME_UNSYNCED`] while the fit has not converged.
    /// `session` changes when the source started a new session (a device reconnect): the fit
    /// starts over.
    pub fn stamp(&mut self, sample: &mut ImuSample, session: u64) {
        if self.session.is_some_and(|s| s != session) {
            self.sync.restart();
        }
        self.session = Some(session);
        let estimate = self.sync.update(sample.t_device_ns, sample.t_host_ns);
        sample.t_host_measured_ns = estimate.t_host_measured_ns;
        sample
            .flags
            .set(SampleFlags::TIME_UNSYNCED, !estimate.converged);
        self.delays
            .record(sample.t_host_ns.saturating_sub(estimate.t_host_measured_ns));
    }

    /// Writes the fit's state and the interval's jitter into `health`, and starts a new
    /// interval.
    pub fn report(&mut self, health: &mut Health) {
        let state = self.sync.state();
        let jitter = self.delays.take_summary();
        health.clock_sync = if state.converged {
            ClockSyncReport::CONVERGED
        } else {
            ClockSyncReport::CONVERGING
        };
        // Within ±1e12 ppb for any slope a fit can have; `as` saturates beyond.
        health.clock_skew_ppb = (state.skew_ppm * 1000.0).round() as i64;
        health.clock_offset_ns = state.offset_ns;
        health.clock_jitter_p50_ns = jitter.p50_ns;
        health.clock_jitter_p99_ns = jitter.p99_ns;
        health.clock_restarts = state.restarts;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_marked_until_the_fit_converges_and_a_new_session_starts_it_over() {
        let mut clock = SampleClock::new(ClockSyncConfig::default());
        let mut health = Health::new(shared::ProcessRole::ImuReader);
        let mut last = ImuSample::default();
        // 5 s at 400 Hz, a device clock 100 ppm fast, 1 ms late.
        for i in 0..2000u64 {
            let mut s = ImuSample {
                t_device_ns: i * 2_500_250,
                t_host_ns: 1_000_000_000 + i * 2_500_000 + 1_000_000,
                ..ImuSample::default()
            };
            clock.stamp(&mut s, 0);
            assert!(s.t_host_measured_ns <= s.t_host_ns);
            if i == 10 {
                assert!(s.has(SampleFlags::TIME_UNSYNCED));
            }
            last = s;
        }
        assert!(!last.has(SampleFlags::TIME_UNSYNCED));
        assert!(last.t_host_ns - last.t_host_measured_ns < 1000);
        clock.report(&mut health);
        assert_eq!(health.clock_sync, ClockSyncReport::CONVERGED);
        assert!((health.clock_skew_ppb - 100_000).abs() < 100, "{health:?}");
        assert_eq!(health.clock_jitter_p99_ns, 0);
        let mut s = ImuSample {
            t_device_ns: 2001 * 2_500_250,
            t_host_ns: 1_000_000_000 + 2001 * 2_500_000 + 1_000_000,
            ..ImuSample::default()
        };
        clock.stamp(&mut s, 1);
        assert!(s.has(SampleFlags::TIME_UNSYNCED));
        clock.report(&mut health);
        assert_eq!(
            (health.clock_sync, health.clock_restarts),
            (ClockSyncReport::CONVERGING, 1)
        );
    }
}
