//! Per-topic rate limits for a radio link, by the messages' own time stamps.
//!
//! Messages are let through on a grid of the period: at a steady input above the limit the
//! output is exactly the limit (1 kHz in, 50 Hz out = every 20th sample), whatever the
//! jitter of the process that forwards them. A message up to a tenth of a period early
//! counts as on time, so an input at about the limit (health reports "about once a second"
//! with a 1 Hz limit) is not halved by jitter. After a pause longer than a period the grid
//! starts again from the next message.
//!
//! ```
//! use attitude_bridge::ratelimit::RateLimiter;
//! let mut limit = RateLimiter::new(Some(20_000_000)); // 50 Hz
//! let sent: Vec<u64> = (0..10_000u64) // 10 s at 1 kHz
//!     .map(|i| i * 1_000_000)
//!     .filter(|&t| limit.admit(t))
//!     .collect();
//! let rate = (sent.len() - 1) as f64 / ((sent[sent.len() - 1] - sent[0]) as f64 * 1e-9);
//! assert!((rate - 50.0).abs() < 0.1, "{rate}");
//! ```

/// One topic group's limiter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RateLimiter {
    period_ns: Option<u64>,
    next_due_ns: Option<u64>,
}

impl RateLimiter {
    /// At most one message per `period_ns` (`None`: every message).
    pub fn new(period_ns: Option<u64>) -> Self {
        Self {
            period_ns: period_ns.filter(|&p| p > 0),
            next_due_ns: None,
        }
    }

    /// Whether the message stamped `t_ns` goes out.
    pub fn admit(&mut self, t_ns: u64) -> bool {
        let Some(period) = self.period_ns else {
            return true;
        };
        let early = period / 10;
        match self.next_due_ns {
            // Time far behind the grid: a restarted source. Start again.
            Some(due) if t_ns.saturating_add(10 * period) < due => {
                self.next_due_ns = Some(t_ns + period);
                true
            }
            Some(due) if t_ns.saturating_add(early) < due => false,
            Some(due) => {
                // On the grid, unless the input paused for longer than a period.
                let next = due + period;
                self.next_due_ns = Some(if t_ns >= next { t_ns + period } else { next });
                true
            }
            None => {
                self.next_due_ns = Some(t_ns + period);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_a_limit_every_message_goes() {
        let mut l = RateLimiter::new(None);
        assert!((0..100).all(|i| l.admit(i)));
    }

    #[test]
    fn ten_hz_from_a_jittery_kilohertz_input_is_exactly_ten_per_second() {
        let mut l = RateLimiter::new(Some(100_000_000));
        let mut sent = Vec::new();
        for i in 0..10_000u64 {
            let t = i * 1_000_000 + (i * 7919 % 400) * 1_000; // up to 0.4 ms of jitter
            if l.admit(t) {
                sent.push(t);
            }
        }
        // On the grid: 0, then one per 100 ms (each up to 10 ms early), to the end.
        assert!(sent.len() == 100 || sent.len() == 101, "{}", sent.len());
        let mean = (sent[sent.len() - 1] - sent[0]) as f64 / (sent.len() - 1) as f64;
        assert!((mean - 100e6).abs() < 0.2e6, "mean interval {mean} ns");
        assert!(sent.windows(2).all(|w| w[1] - w[0] >= 89_000_000));
    }

    #[test]
    fn reports_about_once_a_period_all_pass_a_limit_of_that_period() {
        let mut l = RateLimiter::new(Some(1_000_000_000));
        let times = [
            0u64,
            999_000_000,
            2_001_000_000,
            2_998_000_000,
            4_000_000_000,
        ];
        assert!(times.iter().all(|&t| l.admit(t)));
    }

    #[test]
    fn a_pause_restarts_the_grid_instead_of_bursting() {
        let mut l = RateLimiter::new(Some(20_000_000));
        assert!(l.admit(0));
        assert!(l.admit(20_000_000));
        // 1 s of silence, then 1 kHz again: one message, then one per 20 ms.
        assert!(l.admit(1_020_000_000));
        assert!(!l.admit(1_021_000_000));
        assert!(!l.admit(1_030_000_000));
        assert!(l.admit(1_040_000_000));
    }

    #[test]
    fn time_going_far_back_starts_again() {
        let mut l = RateLimiter::new(Some(20_000_000));
        assert!(l.admit(10_000_000_000));
        assert!(l.admit(0));
        assert!(!l.admit(1_000_000));
    }
}
