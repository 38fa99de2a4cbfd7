//! The autopilot's clock on the host's: `TIMESYNC` (#111) and an offset estimator.
//!
//! MAVLink's `TIMESYNC` is a two-way exchange: the requester sends `tc1 = 0, ts1 = its time`;
//! the responder mirrors `ts1` and puts its own time in `tc1`. With the request sent at host
//! time `s` and the reply read at `r`, the autopilot's time `tc1` was taken somewhere in
//! `[s, r]`; taking the middle gives `offset = tc1 − (s + r) / 2`, wrong by half the difference
//! between the two one-way delays: at most half the round trip (RTT). So [`OffsetEstimator`]
//! trusts the exchanges with the shortest round trips:
//!
//! - it keeps the last [`WINDOW`] exchanges of one session, each as (host midpoint, offset,
//!   RTT);
//! - the skew (the autopilot's crystal against the host's: ±200 ppm is common) is a weighted
//!   least-squares slope through the [`FIT_POINTS`] with the smallest RTT in the window (the
//!   minimum-RTT selection of NTP's clock filter), believed only when the delays' noise could
//!   not have made it (its error, from half the RTTs over the points' spread in time, under
//!   [`MAX_SKEW_ERROR_PPM`] or half the slope) and within ±[`MAX_SKEW_PPM`]; else the last
//!   believed skew is kept (0 at first, kept across a reboot: the crystal is the same);
//! - the offset is `offset(t) = offset₀ + skew·(t − t₀)` through the [`RECENT_POINTS`] shortest
//!   round trips of the last [`RECENT`] exchanges, so that an error of the skew moves it
//!   little;
//! - it is synchronised from [`MIN_EXCHANGES`] exchanges on;
//! - an exchange whose RTT is over [`MAX_RTT_NS`] says nothing and is dropped;
//! - the autopilot rebooting (its time going back, or [`RESTART_AFTER`] exchanges in a row
//!   further than [`MAX_DEVIATION_NS`] from the fit, beyond their own RTT) starts the estimate
//!   over from the new exchange: the old offset would stamp everything seconds off.
//!
//! The asymmetric part of the delay cannot be seen from two-way exchanges (no estimator can);
//! [`OffsetEstimator::uncertainty_ns`] gives its bound, half the largest RTT the fit used.
//!
//! ```
//! use mavlink_wire::timesync::{Exchange, OffsetEstimator};
//! let mut est = OffsetEstimator::default();
//! // An autopilot 123.456 s ahead of the host, 200 µs each way.
//! for i in 0..10u64 {
//!     let sent_ns = 1_000_000_000 + i * 100_000_000;
//!     let remote_ns = sent_ns + 200_000 + 123_456_000_000;
//!     est.add(Exchange { sent_ns, remote_ns, received_ns: sent_ns + 400_000 });
//! }
//! assert!(est.synced());
//! assert_eq!(est.to_remote_ns(2_000_000_000), Some(125_456_000_000));
//! ```

use crate::dialect::{MavMessage, TIMESYNC_DATA};
use std::collections::VecDeque;

/// Exchanges kept per session.
pub const WINDOW: usize = 32;
/// Exchanges (the shortest round trips of the window) the skew is fitted through.
pub const FIT_POINTS: usize = 8;
/// The offset is taken from the most recent this many exchanges …
pub const RECENT: usize = 8;
/// … through the shortest round trips among them.
pub const RECENT_POINTS: usize = 3;
/// A skew whose error (from half the round trips over the points' spread in time) could be
/// larger than this is not believed, ppm.
pub const MAX_SKEW_ERROR_PPM: f64 = 20.0;
/// Exchanges before the estimate is used.
pub const MIN_EXCHANGES: usize = 5;
/// An exchange with a longer round trip is dropped (half of it is the error it could carry).
pub const MAX_RTT_NS: u64 = 200_000_000;
/// A fitted skew beyond this is not believed (taken as 0): crystals are within ±200 ppm.
pub const MAX_SKEW_PPM: f64 = 1000.0;
/// The weight of an exchange with round trip `rtt_ns` in the fits: tight ones count most.
fn weight(rtt_ns: u64) -> f64 {
    let r = (rtt_ns as f64 + 20_000.0) / 1e6;
    1.0 / (r * r)
}

/// The fit's points must span this much host time for a skew to be fitted at all.
pub const MIN_SKEW_SPAN_NS: u64 = 500_000_000;
/// An exchange further than this from the fit (beyond half its RTT and the fit's own
/// uncertainty) is a strike; [`RESTART_AFTER`] strikes in a row are a new autopilot clock.
pub const MAX_DEVIATION_NS: u64 = 20_000_000;
/// Strikes in a row that start the estimate over.
pub const RESTART_AFTER: u32 = 3;
/// The autopilot's time going back by more than this (from one reply to the next) is a
/// reboot, at once; less is left to the strikes (a reply overtaken by a later one).
pub const MAX_BACKWARDS_NS: u64 = 100_000_000;

/// One completed exchange: our request's time, the autopilot's time in its reply, and when we
/// read the reply (host `CLOCK_MONOTONIC` ns, autopilot ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    /// When the request went (its `ts1`).
    pub sent_ns: u64,
    /// The reply's `tc1`.
    pub remote_ns: u64,
    /// When the reply was read.
    pub received_ns: u64,
}

/// What [`OffsetEstimator::add`] did with an exchange.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Taken into the window.
    Accepted,
    /// The reply was read before the request went, or the times are out of range.
    Invalid,
    /// Its round trip was longer than [`MAX_RTT_NS`].
    SlowRoundTrip,
    /// Far from the fit: a strike, dropped.
    Outlier,
    /// A new autopilot clock (a reboot): the estimate started over from this exchange.
    Restarted(Restart),
}

/// Why the estimate started over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// The autopilot's time went back.
    TimeWentBack,
    /// [`RESTART_AFTER`] exchanges in a row far from the fit.
    Deviation,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    /// The exchange's host midpoint.
    local_ns: u64,
    /// Autopilot minus host at that midpoint, ns.
    offset_ns: i64,
    rtt_ns: u64,
}

/// The fitted line: autopilot − host = `offset_ns + skew · (t − t_ref_ns)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    t_ref_ns: u64,
    offset_ns: f64,
    skew: f64,
    /// Half the largest RTT among the points: the bound of the asymmetry's error.
    uncertainty_ns: u64,
}

impl Fit {
    fn offset_at(&self, local_ns: u64) -> f64 {
        self.offset_ns + self.skew * (local_ns as f64 - self.t_ref_ns as f64)
    }
}

/// The autopilot's clock against the host's, from `TIMESYNC` exchanges (module docs).
#[derive(Debug, Clone)]
pub struct OffsetEstimator {
    points: VecDeque<Point>,
    fit: Option<Fit>,
    last_remote_ns: Option<u64>,
    strikes: u32,
    restarts: u64,
    accepted: u64,
    /// The last skew believed (0 until one is).
    prior_skew: f64,
}

impl Default for OffsetEstimator {
    fn default() -> Self {
        Self {
            points: VecDeque::with_capacity(WINDOW),
            fit: None,
            last_remote_ns: None,
            strikes: 0,
            restarts: 0,
            accepted: 0,
            prior_skew: 0.0,
        }
    }
}

impl OffsetEstimator {
    /// Takes one exchange (module docs).
    pub fn add(&mut self, e: Exchange) -> Outcome {
        let Some(rtt_ns) = e.received_ns.checked_sub(e.sent_ns) else {
            return Outcome::Invalid;
        };
        if rtt_ns > MAX_RTT_NS {
            return Outcome::SlowRoundTrip;
        }
        let local_ns = e.sent_ns + rtt_ns / 2;
        let Ok(offset_ns) = i64::try_from(i128::from(e.remote_ns) - i128::from(local_ns)) else {
            return Outcome::Invalid;
        };
        let point = Point {
            local_ns,
            offset_ns,
            rtt_ns,
        };
        let went_back = self
            .last_remote_ns
            .is_some_and(|last| e.remote_ns.saturating_add(MAX_BACKWARDS_NS) < last);
        if went_back {
            self.start_over(point, e.remote_ns);
            return Outcome::Restarted(Restart::TimeWentBack);
        }
        if let Some(fit) = self.fit {
            let deviation = (offset_ns as f64 - fit.offset_at(local_ns)).abs();
            let allowed = (rtt_ns / 2 + fit.uncertainty_ns + MAX_DEVIATION_NS) as f64;
            if deviation > allowed {
                self.strikes += 1;
                if self.strikes >= RESTART_AFTER {
                    self.start_over(point, e.remote_ns);
                    return Outcome::Restarted(Restart::Deviation);
                }
                return Outcome::Outlier;
            }
        }
        self.strikes = 0;
        self.last_remote_ns = Some(e.remote_ns);
        if self.points.len() == WINDOW {
            self.points.pop_front();
        }
        self.points.push_back(point);
        self.accepted += 1;
        self.refit();
        Outcome::Accepted
    }

    fn start_over(&mut self, point: Point, remote_ns: u64) {
        self.points.clear();
        self.points.push_back(point);
        self.fit = None;
        self.strikes = 0;
        self.restarts += 1;
        self.last_remote_ns = Some(remote_ns);
        self.refit();
    }

    /// Forgets everything (a new link, a new autopilot), counting it as a restart if there was
    /// anything to forget.
    pub fn restart(&mut self) {
        if !self.points.is_empty() {
            self.restarts += 1;
        }
        self.points.clear();
        self.fit = None;
        self.strikes = 0;
        self.last_remote_ns = None;
    }

    fn refit(&mut self) {
        let n = self.points.len();
        if n == 0 {
            self.fit = None;
            return;
        }
        // The skew: a weighted least-squares line through the FIT_POINTS shortest round trips
        // of the window (tight exchanges weigh more), believed only when the delays' noise
        // cannot have made it (its standard error under MAX_SKEW_ERROR_PPM; else the last
        // known skew, kept across a restart: the crystal is the same).
        let mut order = [0usize; WINDOW];
        for (i, slot) in order.iter_mut().enumerate().take(n) {
            *slot = i;
        }
        order[..n].sort_unstable_by_key(|&i| self.points[i].rtt_ns);
        let skew = self
            .fit_skew(&order[..n.min(FIT_POINTS)])
            .unwrap_or(self.prior_skew);
        self.prior_skew = skew;
        // The offset: through the shortest round trips of the most recent RECENT exchanges,
        // brought to a common time by the skew: the skew's error then moves it little.
        let recent_from = n.saturating_sub(RECENT);
        let mut recent = [0usize; WINDOW];
        let m = n - recent_from;
        for (slot, i) in recent.iter_mut().zip(recent_from..n) {
            *slot = i;
        }
        recent[..m].sort_unstable_by_key(|&i| self.points[i].rtt_ns);
        let chosen = &recent[..m.min(RECENT_POINTS)];
        let t_ref_ns = self.points[n - 1].local_ns;
        let base = self.points[chosen[0]].offset_ns;
        let (mut sw, mut swy) = (0.0, 0.0);
        for &i in chosen {
            let p = self.points[i];
            let w = weight(p.rtt_ns);
            let at_ref = (p.offset_ns - base) as f64 + skew * (t_ref_ns as f64 - p.local_ns as f64);
            sw += w;
            swy += w * at_ref;
        }
        let max_rtt = chosen
            .iter()
            .map(|&i| self.points[i].rtt_ns)
            .max()
            .unwrap_or(0);
        self.fit = Some(Fit {
            t_ref_ns,
            offset_ns: base as f64 + swy / sw,
            skew,
            uncertainty_ns: max_rtt / 2,
        });
    }

    /// The weighted least-squares slope of offset against time through `chosen`, if it is
    /// well enough determined (module docs) and plausible.
    fn fit_skew(&self, chosen: &[usize]) -> Option<f64> {
        if chosen.len() < 3 {
            return None;
        }
        let (lo, hi) = chosen.iter().fold((u64::MAX, 0), |(lo, hi), &i| {
            let t = self.points[i].local_ns;
            (lo.min(t), hi.max(t))
        });
        if hi - lo < MIN_SKEW_SPAN_NS {
            return None;
        }
        let p0 = self.points[chosen[0]];
        let x = |i: usize| (self.points[i].local_ns as f64 - p0.local_ns as f64) / 1e9;
        let y = |i: usize| (self.points[i].offset_ns - p0.offset_ns) as f64;
        let w = |i: usize| weight(self.points[i].rtt_ns);
        let sw: f64 = chosen.iter().map(|&i| w(i)).sum();
        let mx = chosen.iter().map(|&i| w(i) * x(i)).sum::<f64>() / sw;
        let my = chosen.iter().map(|&i| w(i) * y(i)).sum::<f64>() / sw;
        let sxx: f64 = chosen.iter().map(|&i| w(i) * (x(i) - mx).powi(2)).sum();
        let sxy: f64 = chosen
            .iter()
            .map(|&i| w(i) * (x(i) - mx) * (y(i) - my))
            .sum();
        if sxx <= 0.0 {
            return None;
        }
        // ns per s = ppb; as a fraction: / 1e9.
        let slope = sxy / sxx / 1e9;
        // Each point may be off by up to half its round trip: the slope's error from that, in
        // the weighted spread of the points' times.
        let half_rtt = chosen
            .iter()
            .map(|&i| self.points[i].rtt_ns)
            .max()
            .unwrap_or(0) as f64
            / 2.0;
        // Taken as uniform within ±half the round trip: a standard deviation of half/√3.
        let mean_w = sw / chosen.len() as f64;
        let error = half_rtt / 3f64.sqrt() / (sxx / mean_w).sqrt() / 1e9;
        // Believed when small, or when the slope stands out of its error (two of them): else
        // the noise alone could have made it, and the last skew (or none) is better.
        let believed = error * 1e6 <= MAX_SKEW_ERROR_PPM || slope.abs() >= 2.0 * error;
        (believed && slope.abs() * 1e6 <= MAX_SKEW_PPM).then_some(slope)
    }

    /// Whether the estimate is used: [`MIN_EXCHANGES`] exchanges of this autopilot clock.
    pub fn synced(&self) -> bool {
        self.fit.is_some() && self.points.len() >= MIN_EXCHANGES
    }

    /// Host time `local_ns` on the autopilot's clock, once [`Self::synced`].
    pub fn to_remote_ns(&self, local_ns: u64) -> Option<u64> {
        if !self.synced() {
            return None;
        }
        let fit = self.fit?;
        let remote = local_ns as f64 + fit.offset_at(local_ns);
        (remote.is_finite() && remote >= 0.0 && remote < u64::MAX as f64)
            .then(|| remote.round() as u64)
    }

    /// Autopilot minus host now (at `local_ns`), ns, when there is a fit.
    pub fn offset_ns(&self, local_ns: u64) -> Option<i64> {
        self.fit.map(|f| f.offset_at(local_ns).round() as i64)
    }

    /// The autopilot's clock rate minus the host's, in parts per billion.
    pub fn skew_ppb(&self) -> Option<i64> {
        self.fit.map(|f| (f.skew * 1e9).round() as i64)
    }

    /// Half the largest round trip the fit went through: the most the unseen asymmetry of the
    /// delays can put the estimate off by, ns.
    pub fn uncertainty_ns(&self) -> Option<u64> {
        self.fit.map(|f| f.uncertainty_ns)
    }

    /// The window's round trips, p50 and p99 (nearest rank), ns.
    pub fn rtt_percentiles_ns(&self) -> (u64, u64) {
        let mut rtts = [0u64; WINDOW];
        let n = self.points.len();
        for (slot, p) in rtts.iter_mut().zip(&self.points) {
            *slot = p.rtt_ns;
        }
        let rtts = &mut rtts[..n];
        if rtts.is_empty() {
            return (0, 0);
        }
        rtts.sort_unstable();
        let rank = |p: f64| rtts[((p * n as f64).ceil() as usize).clamp(1, n) - 1];
        (rank(0.5), rank(0.99))
    }

    /// Times the estimate started over (reboots seen, new links).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Exchanges taken, in all sessions.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }
}

/// Requests in flight whose replies are still taken (older ones are forgotten).
const IN_FLIGHT: usize = 8;
/// Requests go this often for the first [`FAST_EXCHANGES`] exchanges of an autopilot clock
/// (then at the configured period): synchronised within half a second, and a first skew.
const FAST_PERIOD_NS: u64 = 100_000_000;
const FAST_EXCHANGES: usize = 20;
/// The autopilot's component id (`MAV_COMP_ID_AUTOPILOT1`): whose replies are taken.
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// What a `TIMESYNC` frame asked of us.
#[derive(Debug, Clone, PartialEq)]
pub enum Handled {
    /// Not ours to take (another component's exchange, a stranger, an unknown `ts1`).
    Ignored,
    /// A request: send this reply (a `TIMESYNC`).
    Reply(TIMESYNC_DATA),
    /// A reply to one of our requests, taken into the estimate.
    Took(Outcome),
}

/// `TIMESYNC` with the autopilot, sans I/O: our requests, the answers to its requests, and
/// the [`OffsetEstimator`] of its clock.
#[derive(Debug, Clone)]
pub struct TimeSync {
    system_id: u8,
    component_id: u8,
    period_ns: u64,
    next_request_ns: u64,
    in_flight: [Option<u64>; IN_FLIGHT],
    next_slot: usize,
    estimator: OffsetEstimator,
    /// Requests of others we answered.
    pub answered: u64,
    /// Replies not taken (not to us, unknown `ts1`, not from the autopilot).
    pub ignored: u64,
}

impl TimeSync {
    /// Our ids (`system_id` is the vehicle's: the autopilot's too), and the request period
    /// once synchronised.
    pub fn new(system_id: u8, component_id: u8, period_ns: u64) -> Self {
        Self {
            system_id,
            component_id,
            period_ns,
            next_request_ns: 0,
            in_flight: [None; IN_FLIGHT],
            next_slot: 0,
            estimator: OffsetEstimator::default(),
            answered: 0,
            ignored: 0,
        }
    }

    /// The estimate of the autopilot's clock.
    pub fn estimator(&self) -> &OffsetEstimator {
        &self.estimator
    }

    /// The request to send now, if one is due; `now_ns` (host monotonic) is its `ts1` and
    /// must be taken right before it goes.
    pub fn request_due(&mut self, now_ns: u64) -> Option<MavMessage> {
        if now_ns < self.next_request_ns {
            return None;
        }
        let period = if self.estimator.points.len() >= FAST_EXCHANGES {
            self.period_ns
        } else {
            FAST_PERIOD_NS.min(self.period_ns)
        };
        self.next_request_ns = now_ns.saturating_add(period);
        self.in_flight[self.next_slot] = Some(now_ns);
        self.next_slot = (self.next_slot + 1) % IN_FLIGHT;
        Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: i64::try_from(now_ns).unwrap_or(i64::MAX),
            target_system: self.system_id,
            target_component: AUTOPILOT_COMPONENT,
        }))
    }

    /// A `TIMESYNC` from `system_id`/`component_id`, read at host time `read_ns`.
    pub fn on_timesync(
        &mut self,
        system_id: u8,
        component_id: u8,
        m: &TIMESYNC_DATA,
        read_ns: u64,
    ) -> Handled {
        if m.tc1 == 0 {
            // A request, broadcast or to us: the reply carries our time (host monotonic), the
            // requester's ts1 mirrored, and the requester as its target.
            let to_us = (m.target_system == 0 || m.target_system == self.system_id)
                && (m.target_component == 0 || m.target_component == self.component_id);
            if !to_us {
                return Handled::Ignored;
            }
            self.answered += 1;
            return Handled::Reply(TIMESYNC_DATA {
                tc1: i64::try_from(read_ns).unwrap_or(i64::MAX),
                ts1: m.ts1,
                target_system: system_id,
                target_component: component_id,
            });
        }
        // A reply: ours only if it answers our request (to us, or from a sender that predates
        // the target fields: 0/0), comes from the autopilot and mirrors a ts1 we sent.
        let to_us = (m.target_system == self.system_id && m.target_component == self.component_id)
            || (m.target_system == 0 && m.target_component == 0);
        let from_autopilot = system_id == self.system_id && component_id == AUTOPILOT_COMPONENT;
        let sent = u64::try_from(m.ts1).ok();
        let slot = sent.and_then(|ts| self.in_flight.iter().position(|s| *s == Some(ts)));
        let (true, true, Some(slot), Some(sent_ns), Ok(remote_ns)) =
            (to_us, from_autopilot, slot, sent, u64::try_from(m.tc1))
        else {
            self.ignored += 1;
            return Handled::Ignored;
        };
        self.in_flight[slot] = None;
        Handled::Took(self.estimator.add(Exchange {
            sent_ns,
            remote_ns,
            received_ns: read_ns,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic uniform in [0, 1) (xorshift).
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// An autopilot clock: `offset_ns + (1 + ppm·1e-6)·host` from host time 0.
    #[derive(Clone, Copy)]
    struct Clock {
        offset_ns: f64,
        ppm: f64,
    }
    impl Clock {
        fn at(&self, host_ns: u64) -> u64 {
            (self.offset_ns + host_ns as f64 * (1.0 + self.ppm * 1e-6)) as u64
        }
    }

    /// One exchange sent at `sent_ns` with these one-way delays.
    fn exchange(clock: Clock, sent_ns: u64, fwd_ns: u64, back_ns: u64) -> Exchange {
        Exchange {
            sent_ns,
            remote_ns: clock.at(sent_ns + fwd_ns),
            received_ns: sent_ns + fwd_ns + back_ns,
        }
    }

    fn error_ns(est: &OffsetEstimator, clock: Clock, host_ns: u64) -> f64 {
        est.to_remote_ns(host_ns).expect("synced") as f64 - clock.at(host_ns) as f64
    }

    /// Runs 60 exchanges against `clock` (10 Hz for 3 s, then 1 Hz) with one-way delays
    /// uniform in `min_ns..max_ns` and a 40 ms stall in 10 % of them; gives the estimator and
    /// the worst error, and that error over the stated uncertainty, from exchange
    /// `settled_from` on (for a sample measured 30 ms before the latest exchange, and one at
    /// it).
    fn jittery(
        clock: Clock,
        min_ns: f64,
        max_ns: f64,
        settled_from: usize,
    ) -> (OffsetEstimator, f64, f64) {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let mut est = OffsetEstimator::default();
        let mut t = 1_000_000_000u64;
        let (mut worst, mut worst_over_bound) = (0f64, f64::MIN);
        for i in 0..60 {
            let mut delay = || {
                let d = min_ns + rng.uniform() * (max_ns - min_ns);
                let stall = if rng.uniform() < 0.1 { 40e6 } else { 0.0 };
                (d + stall) as u64
            };
            let (fwd, back) = (delay(), delay());
            let outcome = est.add(exchange(clock, t, fwd, back));
            assert!(
                matches!(outcome, Outcome::Accepted | Outcome::Outlier),
                "{i}: {outcome:?}"
            );
            if i >= settled_from {
                for at in [t - 30_000_000, t] {
                    let e = error_ns(&est, clock, at).abs();
                    worst = worst.max(e);
                    worst_over_bound =
                        worst_over_bound.max(e - est.uncertainty_ns().unwrap() as f64);
                }
            }
            t += if i < 30 { 100_000_000 } else { 1_000_000_000 };
        }
        (est, worst, worst_over_bound)
    }

    #[test]
    fn offset_and_skew_are_found_through_jittery_delays() {
        // 123.456 s ahead and 50 ppm fast; a serial link's delays (0.1 to 0.6 ms each way, a
        // 40 ms stall now and then).
        let clock = Clock {
            offset_ns: 123.456e9,
            ppm: 50.0,
        };
        // 3 s of exchanges cannot tell 50 ppm from this noise: the skew is not believed yet,
        // and the error is a few hundred µs …
        let (_, worst, _) = jittery(clock, 100_000.0, 600_000.0, 30);
        assert!(worst < 500_000.0, "worst error {worst} ns");
        // … but from 10 s on it is.
        let (est, worst, _) = jittery(clock, 100_000.0, 600_000.0, 40);
        assert!(worst < 100_000.0, "worst error {worst} ns");
        let skew_ppm = est.skew_ppb().unwrap() as f64 / 1e3;
        assert!((skew_ppm - 50.0).abs() < 10.0, "{skew_ppm} ppm");
        let (p50, p99) = est.rtt_percentiles_ns();
        assert!(p50 > 200_000 && p99 >= p50, "{p50} {p99}");
        assert_eq!(est.restarts(), 0);
    }

    #[test]
    fn with_very_noisy_delays_the_error_stays_within_the_stated_uncertainty() {
        // 0.1 to 5 ms each way: the skew cannot be told from the noise in a minute, and is not
        // believed; the error is then what the round trips allow, and never more.
        let clock = Clock {
            offset_ns: 42e9,
            ppm: -30.0,
        };
        let (est, worst, over) = jittery(clock, 100_000.0, 5_000_000.0, 30);
        assert!(
            over < 100_000.0,
            "{over} ns beyond the bound (worst {worst} ns)"
        );
        assert!(worst < 2_500_000.0, "{worst}");
        assert_eq!(est.restarts(), 0);
    }

    #[test]
    fn an_asymmetric_delay_is_half_its_difference_off_and_within_the_stated_bound() {
        // 3 ms out, 1 ms back, always: no two-way exchange can tell; the estimate is 1 ms ahead,
        // and says it may be up to 2 ms off (half the round trip).
        let clock = Clock {
            offset_ns: -5e9,
            ppm: -20.0,
        };
        let mut est = OffsetEstimator::default();
        for i in 0..20u64 {
            est.add(exchange(
                clock,
                10_000_000_000 + i * 100_000_000,
                3_000_000,
                1_000_000,
            ));
        }
        let t = 12_000_000_000;
        let err = error_ns(&est, clock, t);
        assert!((err - 1_000_000.0).abs() < 30_000.0, "{err}");
        assert_eq!(est.uncertainty_ns(), Some(2_000_000));
        // The shortest round trips win: a few fast exchanges (0.2 ms each way) put it right.
        for i in 0..8u64 {
            est.add(exchange(
                clock,
                12_100_000_000 + i * 100_000_000,
                200_000,
                200_000,
            ));
        }
        let err = error_ns(&est, clock, 13_000_000_000);
        assert!(err.abs() < 30_000.0, "{err}");
        assert_eq!(est.uncertainty_ns(), Some(200_000));
    }

    #[test]
    fn a_reboot_starts_the_estimate_over_on_the_new_clock() {
        let before = Clock {
            offset_ns: 600e9,
            ppm: 30.0,
        };
        let mut est = OffsetEstimator::default();
        let mut t = 1_000_000_000u64;
        for _ in 0..20 {
            est.add(exchange(before, t, 300_000, 300_000));
            t += 100_000_000;
        }
        assert!(est.synced());
        // The autopilot reboots: its clock starts again near 0 (host time t).
        let after = Clock {
            offset_ns: -(t as f64),
            ppm: 30.0,
        };
        t += 2_000_000_000;
        assert_eq!(
            est.add(exchange(after, t, 300_000, 300_000)),
            Outcome::Restarted(Restart::TimeWentBack)
        );
        assert!(!est.synced(), "one exchange of the new clock is not enough");
        assert_eq!(est.to_remote_ns(t), None);
        for _ in 1..MIN_EXCHANGES {
            t += 100_000_000;
            est.add(exchange(after, t, 300_000, 300_000));
        }
        assert!(est.synced());
        let err = error_ns(&est, after, t);
        assert!(err.abs() < 20_000.0, "{err}");
        assert_eq!(est.restarts(), 1);
    }

    #[test]
    fn a_clock_set_forward_is_a_restart_after_three_strikes_and_one_outlier_is_not() {
        let clock = Clock {
            offset_ns: 1e9,
            ppm: 0.0,
        };
        let mut est = OffsetEstimator::default();
        let mut t = 1_000_000_000u64;
        for _ in 0..10 {
            est.add(exchange(clock, t, 100_000, 100_000));
            t += 100_000_000;
        }
        // One reply 500 ms late on the autopilot's side (its stamp taken late): dropped.
        let odd = Exchange {
            sent_ns: t,
            remote_ns: clock.at(t) + 500_000_000,
            received_ns: t + 200_000,
        };
        assert_eq!(est.add(odd), Outcome::Outlier);
        t += 100_000_000;
        assert_eq!(
            est.add(exchange(clock, t, 100_000, 100_000)),
            Outcome::Accepted
        );
        // The clock set 5 s forward: three strikes, then the new clock.
        let forward = Clock {
            offset_ns: 6e9,
            ppm: 0.0,
        };
        let outcomes: Vec<Outcome> = (0..3)
            .map(|_| {
                t += 100_000_000;
                est.add(exchange(forward, t, 100_000, 100_000))
            })
            .collect();
        assert_eq!(
            outcomes,
            [
                Outcome::Outlier,
                Outcome::Outlier,
                Outcome::Restarted(Restart::Deviation)
            ]
        );
        assert_eq!(est.restarts(), 1);
    }

    #[test]
    fn slow_and_impossible_exchanges_are_dropped() {
        let mut est = OffsetEstimator::default();
        let bad = Exchange {
            sent_ns: 10,
            remote_ns: 5,
            received_ns: 9,
        };
        assert_eq!(est.add(bad), Outcome::Invalid);
        let slow = Exchange {
            sent_ns: 0,
            remote_ns: 5,
            received_ns: MAX_RTT_NS + 1,
        };
        assert_eq!(est.add(slow), Outcome::SlowRoundTrip);
        let huge = Exchange {
            sent_ns: 0,
            remote_ns: u64::MAX,
            received_ns: 1,
        };
        assert_eq!(est.add(huge), Outcome::Invalid);
        assert_eq!(est.accepted(), 0);
    }

    fn reply(m: &MavMessage) -> TIMESYNC_DATA {
        let MavMessage::TIMESYNC(t) = m else {
            panic!("not TIMESYNC: {m:?}")
        };
        t.clone()
    }

    #[test]
    fn requests_are_answered_with_our_time_and_only_replies_to_ours_are_taken() {
        let mut ts = TimeSync::new(1, 191, 1_000_000_000);
        // The autopilot's request: our time in tc1, its ts1 mirrored, it as the target.
        let request = TIMESYNC_DATA {
            tc1: 0,
            ts1: 42,
            target_system: 0,
            target_component: 0,
        };
        let Handled::Reply(r) = ts.on_timesync(1, 1, &request, 5_000) else {
            panic!()
        };
        assert_eq!(
            (r.tc1, r.ts1, r.target_system, r.target_component),
            (5_000, 42, 1, 1)
        );
        // A request to another component is not ours.
        let other = TIMESYNC_DATA {
            target_component: 100,
            target_system: 1,
            ..request.clone()
        };
        assert_eq!(ts.on_timesync(1, 1, &other, 5_000), Handled::Ignored);

        // Our request, and replies: from a camera, to another component, with a ts1 we never
        // sent: ignored; the autopilot's: taken.
        let ours = reply(&ts.request_due(1_000_000).expect("the first request is due"));
        assert_eq!(
            (ours.tc1, ours.ts1, ours.target_component),
            (0, 1_000_000, 1)
        );
        assert!(ts.request_due(1_000_001).is_none());
        let answer = TIMESYNC_DATA {
            tc1: 9_000_000,
            ts1: ours.ts1,
            target_system: 1,
            target_component: 191,
        };
        assert_eq!(ts.on_timesync(1, 100, &answer, 1_400_000), Handled::Ignored);
        let elsewhere = TIMESYNC_DATA {
            target_component: 195,
            ..answer.clone()
        };
        assert_eq!(
            ts.on_timesync(1, 1, &elsewhere, 1_400_000),
            Handled::Ignored
        );
        let unknown = TIMESYNC_DATA {
            ts1: 777,
            ..answer.clone()
        };
        assert_eq!(ts.on_timesync(1, 1, &unknown, 1_400_000), Handled::Ignored);
        assert_eq!(
            ts.on_timesync(1, 1, &answer, 1_400_000),
            Handled::Took(Outcome::Accepted)
        );
        // The same reply again (a replay, a duplicate datagram) is no longer in flight.
        assert_eq!(ts.on_timesync(1, 1, &answer, 1_500_000), Handled::Ignored);
        assert_eq!((ts.answered, ts.ignored), (1, 4));
        assert_eq!(
            ts.estimator().offset_ns(1_200_000),
            Some(9_000_000 - 1_200_000)
        );
    }
}
