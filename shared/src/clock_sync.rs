//! One-way clock synchronisation: when was a sample measured, on the host's clock?
//!
//! A source gives pairs (device time `d`, host arrival time `a`). The arrival is the measurement
//! plus a transport delay that is never negative and jitters (a USB serial adapter delivers in
//! bursts; a busy host reads late), while the device's crystal drifts against the host's by up
//! to a few hundred ppm. So `a = t0 + (1 + skew)·d + delay` with `delay ≥ delay_min`: every pair
//! lies on or above one line, and the line is the lower envelope of the pairs. As TICSync does
//! (Harrison & Newman, "TICSync: Knowing when things happened", ICRA 2011), [`ClockSync`] fits
//! that minimum-delay line over a sliding window and maps each device time through it.
//!
//! - Per sample only the block minimum is updated (the pair with the least delay in each
//!   250 ms block of device time, by the current skew); at each block's end the lower convex
//!   hull of the window's block minima is rebuilt and the line chosen that lies below every one
//!   of them and closest to them on average: the hull edge over their mean device time (the
//!   linear programme TICSync solves). That costs O(window / block) once per block, O(1)
//!   amortised per sample, with no allocation after construction.
//! - The smallest delay itself cannot be observed from one-way pairs: the line is the
//!   measurement time *plus* it. `constant_delay_ns` (configured per source: USB, the device's
//!   own filter delay) is subtracted.
//! - A new session (a reader restart, a device reconnect: [`ClockSync::restart`]), device time
//!   going back, a jump of more than the window, host time going back, or an arrival further
//!   than `max_residual_ns` from the fit start the fit over; so does a step in the minimum delay
//!   (a block minimum further than `step_ns` below the line, or several in a row further above
//!   it), keeping the skew. Until the window spans `converge_ns` the estimate is marked not
//!   converged.
//! - An estimate never lies after the arrival: a measurement cannot arrive before it happened.
//!
//! ```
//! use shared::clock_sync::{ClockSync, ClockSyncConfig};
//! let mut sync = ClockSync::new(ClockSyncConfig::default());
//! // A device clock 100 ppm fast, a sample every 2.5 ms, behind a 16 ms latency timer.
//! let (mut errors_ns, mut min_delay_ns) = (Vec::new(), u64::MAX);
//! for i in 0..8_000u64 {
//!     let t_ns = 1_000_000_000 + i * 2_500_000; // the true measurement time (host clock)
//!     let d_ns = (i as f64 * 2_500_000.0 * 1.000_1) as u64;
//!     let a_ns = (t_ns + 1_000_000).div_ceil(16_000_000) * 16_000_000;
//!     min_delay_ns = min_delay_ns.min(a_ns - t_ns);
//!     let estimate = sync.update(d_ns, a_ns);
//!     if i >= 4_000 {
//!         assert!(estimate.converged);
//!         errors_ns.push(estimate.t_host_measured_ns as i64 - t_ns as i64);
//!     }
//! }
//! // Once the smallest delay (which no one-way estimator can observe) is removed:
//! let worst_ns = errors_ns.iter().map(|e| (e - min_delay_ns as i64).abs()).max().unwrap();
//! assert!(worst_ns < 100_000, "{worst_ns}");
//! ```

/// The most block minima a window holds (the configuration is checked against it).
pub const MAX_BLOCKS: usize = 64;

/// How a [`ClockSync`] fits. Every value has a default that suits the sources here (an MTi at
/// 100–2000 Hz, a flight controller's IMU over MAVLink).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockSyncConfig {
    /// Device time covered by one block, of which only the least-delayed pair is kept, ns.
    /// Default 250 ms.
    pub block_ns: u64,
    /// Device time the fit looks back over, ns. Default 10 s. At most 62 blocks.
    pub window_ns: u64,
    /// The window must span this much device time (and hold 3 blocks) before the estimate is
    /// converged, ns. Default 3 s.
    pub converge_ns: u64,
    /// A fit steeper than this is not believed (not converged), ppm. Default 1000 (crystals
    /// are within ±200).
    pub max_skew_ppm: f64,
    /// An arrival further than this from the fit is another clock: start over, ns. Default 1 s.
    pub max_residual_ns: u64,
    /// A step of the minimum delay larger than this starts the fit over from the new minimum
    /// (keeping the skew), ns. Default 1 ms.
    pub step_ns: u64,
    /// How many blocks in a row must sit more than `step_ns` above the line to be a step up.
    /// Default 4 (1 s), so a stalled host is not one.
    pub step_up_blocks: usize,
    /// The unobservable constant part of the delay (the smallest transport delay), subtracted
    /// from the fitted line, ns. Default 0; set per source.
    pub constant_delay_ns: u64,
}

impl Default for ClockSyncConfig {
    fn default() -> Self {
        Self {
            block_ns: 250_000_000,
            window_ns: 10_000_000_000,
            converge_ns: 3_000_000_000,
            max_skew_ppm: 1000.0,
            max_residual_ns: 1_000_000_000,
            step_ns: 1_000_000,
            step_up_blocks: 4,
            constant_delay_ns: 0,
        }
    }
}

/// A configuration value out of range: which key, and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("clock_sync.{key} = {value} is out of range: expected {expected}")]
pub struct ClockSyncConfigError {
    /// The key.
    pub key: &'static str,
    /// Its value.
    pub value: String,
    /// What is accepted.
    pub expected: &'static str,
}

impl crate::exit::ExitStatus for ClockSyncConfigError {
    fn exit_code(&self) -> Option<u8> {
        Some(crate::exit::USAGE)
    }
}

impl ClockSyncConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), ClockSyncConfigError> {
        let bad = |key, value: String, expected| {
            Err(ClockSyncConfigError {
                key,
                value,
                expected,
            })
        };
        if !(1_000_000..=10_000_000_000).contains(&self.block_ns) {
            return bad("block_ns", self.block_ns.to_string(), "1 ms to 10 s");
        }
        let blocks = self.window_ns / self.block_ns;
        if blocks < 3 || blocks > (MAX_BLOCKS - 2) as u64 {
            return bad(
                "window_ns",
                self.window_ns.to_string(),
                "3 to 62 blocks of block_ns",
            );
        }
        if self.converge_ns > self.window_ns {
            return bad(
                "converge_ns",
                self.converge_ns.to_string(),
                "at most window_ns",
            );
        }
        if !(self.max_skew_ppm.is_finite() && (1.0..=100_000.0).contains(&self.max_skew_ppm)) {
            return bad(
                "max_skew_ppm",
                self.max_skew_ppm.to_string(),
                "1 to 100000 ppm",
            );
        }
        if !(1_000_000..=3_600_000_000_000).contains(&self.max_residual_ns) {
            return bad(
                "max_residual_ns",
                self.max_residual_ns.to_string(),
                "1 ms to 1 h",
            );
        }
        if !(10_000..=self.max_residual_ns).contains(&self.step_ns) {
            return bad(
                "step_ns",
                self.step_ns.to_string(),
                "10 µs to max_residual_ns",
            );
        }
        if !(1..MAX_BLOCKS).contains(&self.step_up_blocks) {
            return bad("step_up_blocks", self.step_up_blocks.to_string(), "1 to 63");
        }
        if self.constant_delay_ns > 1_000_000_000 {
            return bad(
                "constant_delay_ns",
                self.constant_delay_ns.to_string(),
                "at most 1 s",
            );
        }
        Ok(())
    }
}

/// The estimate for one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Estimate {
    /// When the sample was measured, host clock (the clock the arrivals are on), ns.
    pub t_host_measured_ns: u64,
    /// Whether the fit has converged (the window spans `converge_ns` with a believable skew).
    pub converged: bool,
}

/// What the fit says now, for status and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClockSyncState {
    /// Device clock rate minus host clock rate, ppm (positive: the device runs fast).
    pub skew_ppm: f64,
    /// Host measurement time minus device time at the last sample, ns.
    pub offset_ns: i64,
    /// Whether the fit has converged.
    pub converged: bool,
    /// Times the fit started over (new sessions, time jumps, delay steps).
    pub restarts: u64,
    /// Device time the window spans, ns.
    pub window_span_ns: u64,
}

/// Why the fit started over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Restart {
    /// Drop everything, skew included.
    Full,
    /// The minimum delay changed: drop the points, keep the skew.
    KeepSkew,
}

/// One block's least-delayed pair, relative to the origin: `x` device ns, `y` = arrival −
/// origin − `x` (the residual against a unit-rate clock).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Point {
    x: f64,
    y: f64,
}

/// The online one-way clock-sync estimator (module docs).
#[derive(Debug, Clone)]
pub struct ClockSync {
    cfg: ClockSyncConfig,
    /// Device and host time the points are relative to.
    origin: Option<(u64, u64)>,
    last_device_ns: u64,
    last_host_ns: u64,
    /// Block minima, oldest first, as a ring.
    points: [Point; MAX_BLOCKS],
    first: usize,
    len: usize,
    /// The block being filled: its end (device ns relative to the origin) and its best pair.
    block_end_x: f64,
    block_best: Option<Point>,
    /// The line: y = offset + skew·x.
    offset: f64,
    skew: f64,
    /// Whether the line comes from a fit (else: unit rate through the lowest pair so far).
    fitted: bool,
    /// Whether the skew comes from a converged fit before a delay step: until the window spans
    /// `converge_ns` again, only the offset is fitted.
    skew_kept: bool,
    converged: bool,
    /// Consecutive closed blocks that sat more than the step threshold above the line.
    above: usize,
    /// Mean height of the window's block minima above the line, ns: how far above it a block
    /// minimum sits by jitter alone.
    scatter: f64,
    restarts: u64,
    last_estimate_ns: u64,
    /// Scratch for the lower hull of the block minima.
    hull: [Point; MAX_BLOCKS],
}

/// Device time beyond which the origin moves up, so that f64 keeps sub-ns resolution.
const REBASE_AFTER_NS: f64 = 1e13;

impl ClockSync {
    /// An estimator with no pairs yet. `cfg` should have passed [`ClockSyncConfig::validate`];
    /// out-of-range values are clamped into range here so that nothing can panic.
    pub fn new(cfg: ClockSyncConfig) -> Self {
        let mut cfg = cfg;
        cfg.block_ns = cfg.block_ns.clamp(1_000_000, 10_000_000_000);
        let max_window = cfg.block_ns.saturating_mul((MAX_BLOCKS - 2) as u64);
        cfg.window_ns = cfg
            .window_ns
            .clamp(cfg.block_ns.saturating_mul(3), max_window);
        cfg.converge_ns = cfg.converge_ns.min(cfg.window_ns);
        if !cfg.max_skew_ppm.is_finite() || cfg.max_skew_ppm <= 0.0 {
            cfg.max_skew_ppm = ClockSyncConfig::default().max_skew_ppm;
        }
        cfg.max_residual_ns = cfg.max_residual_ns.max(1_000_000);
        cfg.step_ns = cfg.step_ns.clamp(10_000, cfg.max_residual_ns);
        cfg.step_up_blocks = cfg.step_up_blocks.clamp(1, MAX_BLOCKS - 1);
        Self {
            cfg,
            origin: None,
            last_device_ns: 0,
            last_host_ns: 0,
            points: [Point::default(); MAX_BLOCKS],
            first: 0,
            len: 0,
            block_end_x: 0.0,
            block_best: None,
            offset: 0.0,
            skew: 0.0,
            fitted: false,
            skew_kept: false,
            converged: false,
            above: 0,
            scatter: 0.0,
            restarts: 0,
            last_estimate_ns: 0,
            hull: [Point::default(); MAX_BLOCKS],
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &ClockSyncConfig {
        &self.cfg
    }

    /// A new session (a reader restart, a device reconnect): the device clock may have started
    /// anew, so forget everything.
    pub fn restart(&mut self) {
        self.start_over(Restart::Full);
    }

    fn start_over(&mut self, how: Restart) {
        if self.origin.is_some() {
            self.restarts += 1;
        }
        self.origin = None;
        self.first = 0;
        self.len = 0;
        self.block_best = None;
        self.fitted = false;
        self.converged = false;
        self.above = 0;
        self.offset = 0.0;
        if how == Restart::Full {
            self.skew = 0.0;
            self.skew_kept = false;
        }
    }

    /// The state of the fit now.
    pub fn state(&self) -> ClockSyncState {
        ClockSyncState {
            // The line's slope is host time per device time, less 1.
            skew_ppm: (1.0 / (1.0 + self.skew) - 1.0) * 1e6,
            offset_ns: (i128::from(self.last_estimate_ns) - i128::from(self.last_device_ns))
                .clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64,
            converged: self.converged,
            restarts: self.restarts,
            window_span_ns: self.span_ns() as u64,
        }
    }

    fn span_ns(&self) -> f64 {
        if self.len < 2 {
            return 0.0;
        }
        self.point(self.len - 1).x - self.point(0).x
    }

    fn point(&self, i: usize) -> Point {
        self.points[(self.first + i) % MAX_BLOCKS]
    }

    fn line(&self, x: f64) -> f64 {
        self.offset + self.skew * x
    }

    /// One pair: device time `device_ns` of a sample and the host time `host_ns` it arrived at.
    /// Returns its measurement time on the host clock.
    pub fn update(&mut self, device_ns: u64, host_ns: u64) -> Estimate {
        let reordered = device_ns < self.last_device_ns
            && self.last_device_ns - device_ns <= self.cfg.block_ns
            && host_ns >= self.last_host_ns;
        if self.fitted && reordered {
            // A sample a little older than the last one (reordered on the way): mapped through
            // the line, but nothing learnt from it.
            let (x, y) = self.relative(device_ns, host_ns);
            return self.estimate(x, y, host_ns);
        }
        if self.origin.is_some() {
            let back = device_ns < self.last_device_ns || host_ns < self.last_host_ns;
            let jump = device_ns - self.last_device_ns.min(device_ns) > self.cfg.window_ns;
            if back || jump {
                self.start_over(Restart::Full);
            }
        }
        self.last_device_ns = device_ns;
        self.last_host_ns = host_ns;
        if self.origin.is_none() {
            // The first pair of a fit: its block starts here, and until there is a fit the line
            // has the (kept) skew through the lowest pair.
            self.origin = Some((device_ns, host_ns));
            self.block_end_x = self.cfg.block_ns as f64;
            self.offset = 0.0;
        }
        let (mut x, mut y) = self.relative(device_ns, host_ns);
        if self.fitted && (y - self.line(x)).abs() > self.cfg.max_residual_ns as f64 {
            // Another clock altogether (a device reset that kept counting up, a host suspend).
            self.start_over(Restart::Full);
            self.origin = Some((device_ns, host_ns));
            self.block_end_x = self.cfg.block_ns as f64;
            (x, y) = (0.0, 0.0);
        }
        if x >= self.block_end_x {
            self.close_block(x);
            // Closing may have moved the origin.
            (x, y) = self.relative(device_ns, host_ns);
        }
        let better = match self.block_best {
            None => true,
            Some(best) => y - self.skew * x < best.y - self.skew * best.x,
        };
        if better {
            self.block_best = Some(Point { x, y });
        }
        if !self.fitted && y < self.line(x) {
            // No fit yet: the line follows the lowest pair, at the kept skew.
            self.offset = y - self.skew * x;
        }
        self.estimate(x, y, host_ns)
    }

    /// The measurement time of the pair at (`x`, `y`) that arrived at `host_ns`.
    fn estimate(&mut self, x: f64, y: f64, host_ns: u64) -> Estimate {
        let (_, a0) = self.origin.unwrap_or((0, host_ns));
        let t_ns = a0 as f64 + x + self.line(x).min(y) - self.cfg.constant_delay_ns as f64;
        let t_ns = if t_ns.is_finite() && t_ns > 0.0 {
            // At most `host_ns` by construction (rounding aside); `as` saturates anyway.
            (t_ns.round() as u64).min(host_ns)
        } else {
            0
        };
        self.last_estimate_ns = t_ns;
        Estimate {
            t_host_measured_ns: t_ns,
            converged: self.converged,
        }
    }

    /// A pair relative to the origin: device ns since it, and the arrival's residual against a
    /// unit-rate clock.
    fn relative(&self, device_ns: u64, host_ns: u64) -> (f64, f64) {
        let (d0, a0) = self.origin.unwrap_or((device_ns, host_ns));
        let x = device_ns.saturating_sub(d0) as f64;
        (x, host_ns as f64 - a0 as f64 - x)
    }

    /// The block that ends before `x` is complete: keep its best pair, drop what left the
    /// window, detect a delay step, refit.
    fn close_block(&mut self, x: f64) {
        let Some(best) = self.block_best.take() else {
            self.block_end_x = next_block_end(x, self.cfg.block_ns as f64);
            return;
        };
        self.block_end_x = next_block_end(x, self.cfg.block_ns as f64);
        if self.converged {
            // Only a converged line is trusted enough to call a departure from it a step.
            let residual = best.y - self.line(best.x);
            let step = self.cfg.step_ns as f64;
            if residual < -step {
                // The minimum delay fell: the older pairs all had more delay than this one.
                self.restart_from(best, x);
                return;
            }
            if residual > step + 4.0 * self.scatter {
                self.above += 1;
                if self.above >= self.cfg.step_up_blocks {
                    // The minimum delay rose for good, not a stall: follow it.
                    self.restart_from(best, x);
                    return;
                }
            } else {
                self.above = 0;
            }
        }
        if self.len == MAX_BLOCKS {
            self.first = (self.first + 1) % MAX_BLOCKS;
            self.len -= 1;
        }
        self.points[(self.first + self.len) % MAX_BLOCKS] = best;
        self.len += 1;
        let window = self.cfg.window_ns as f64;
        while self.len > 1 && best.x - self.point(0).x > window {
            self.first = (self.first + 1) % MAX_BLOCKS;
            self.len -= 1;
        }
        self.fit();
        if self.point(0).x > REBASE_AFTER_NS {
            self.rebase();
        }
    }

    /// Starts over from `best`, the first pair at the new minimum delay, keeping the skew.
    fn restart_from(&mut self, best: Point, x: f64) {
        let origin = self.origin;
        let skew_known = self.converged || self.skew_kept;
        self.start_over(Restart::KeepSkew);
        self.origin = origin;
        self.points[0] = best;
        self.len = 1;
        self.offset = best.y - self.skew * best.x;
        self.block_end_x = next_block_end(x, self.cfg.block_ns as f64);
        self.skew_kept = skew_known;
        self.fitted = skew_known;
        self.converged = skew_known;
    }

    /// The line below every block minimum with the least mean distance to them: the lower hull's
    /// edge over their mean device time.
    fn fit(&mut self) {
        if self.skew_kept && self.span_ns() < self.cfg.converge_ns as f64 {
            // The skew of the fit before the step, and the line through the lowest point.
            let skew = self.skew;
            self.offset = (0..self.len)
                .map(|i| self.point(i))
                .map(|p| p.y - skew * p.x)
                .fold(f64::INFINITY, f64::min);
            return;
        }
        self.skew_kept = false;
        if self.len < 2 {
            if self.len == 1 {
                let p = self.point(0);
                self.offset = p.y - self.skew * p.x;
            }
            return;
        }
        let mut n = 0usize;
        let mut mean_x = 0.0;
        for i in 0..self.len {
            let p = self.point(i);
            mean_x += p.x;
            while n >= 2 && cross(self.hull[n - 2], self.hull[n - 1], p) <= 0.0 {
                n -= 1;
            }
            self.hull[n] = p;
            n += 1;
        }
        mean_x /= self.len as f64;
        let mut edge = (self.hull[0], self.hull[n - 1]);
        for w in self.hull[..n].windows(2) {
            if w[1].x >= mean_x {
                edge = (w[0], w[1]);
                break;
            }
        }
        let (p, q) = edge;
        let dx = q.x - p.x;
        if dx <= 0.0 {
            return;
        }
        let skew = (q.y - p.y) / dx;
        let max_skew = self.cfg.max_skew_ppm * 1e-6;
        let spans = self.len >= 3 && self.span_ns() >= self.cfg.converge_ns as f64;
        self.converged = spans && skew.abs() <= max_skew;
        // A short window's slope is mostly jitter: keep it within what a crystal does, through
        // the edge's middle.
        let skew = if spans {
            skew
        } else {
            skew.clamp(-max_skew, max_skew)
        };
        let mid = Point {
            x: (p.x + q.x) / 2.0,
            y: (p.y + q.y) / 2.0,
        };
        self.skew = skew;
        self.offset = mid.y - skew * mid.x;
        // Below every point still (a clamped slope may cross one).
        let lowest = (0..self.len)
            .map(|i| self.point(i))
            .map(|p| p.y - self.line(p.x))
            .fold(f64::INFINITY, f64::min);
        if lowest < 0.0 {
            self.offset += lowest;
        }
        self.scatter = (0..self.len)
            .map(|i| self.point(i))
            .map(|p| p.y - self.line(p.x))
            .sum::<f64>()
            / self.len as f64;
        self.fitted = true;
    }

    /// Moves the origin up to the oldest point, so that relative times stay small.
    fn rebase(&mut self) {
        let Some((d0, a0)) = self.origin else {
            return;
        };
        let shift = self.point(0).x.floor();
        let shift_ns = shift as u64;
        self.origin = Some((d0.saturating_add(shift_ns), a0.saturating_add(shift_ns)));
        for i in 0..self.len {
            let k = (self.first + i) % MAX_BLOCKS;
            self.points[k].x -= shift;
        }
        self.block_end_x -= shift;
        self.offset += self.skew * shift;
    }
}

fn next_block_end(x: f64, block: f64) -> f64 {
    ((x / block).floor() + 1.0) * block
}

/// > 0 when `o → a → b` turns left (counter-clockwise).
fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Generated (device time, arrival) pairs with a known truth, for the tests here and for the
/// benchmark figures (`attitude`'s `clock_sync` bench prints them for BENCHMARKS.md).
pub mod simulate {
    /// How the transport delays a sample, on top of the constant minimum delay.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub enum DelayPattern {
        /// An FTDI adapter's latency timer: bytes wait for the next tick of a `period_ns` timer
        /// (16 ms by default), plus up to `jitter_ns` of host scheduling.
        LatencyTimer {
            /// Timer period, ns.
            period_ns: u64,
            /// Extra uniform delay, ns.
            jitter_ns: u64,
        },
        /// A uniform delay of 0 to `max_ns`, delivered in order (a late sample holds up the
        /// ones behind it: bursts).
        UniformInOrder {
            /// Largest delay, ns.
            max_ns: u64,
        },
        /// Exponential delays of mean `mean_ns`, and every `stall_every`-th sample a stall of
        /// `stall_ns` (a host busy elsewhere), in order.
        HeavyTail {
            /// Mean of the exponential part, ns.
            mean_ns: u64,
            /// A stall this often, samples.
            stall_every: u64,
            /// Its length, ns.
            stall_ns: u64,
        },
    }

    /// One generated pair and its truth.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Pair {
        /// Device time, ns.
        pub device_ns: u64,
        /// Arrival, host ns.
        pub host_ns: u64,
        /// True measurement time, host ns.
        pub true_ns: u64,
    }

    /// A small deterministic generator (xorshift), so that the tests need no RNG crate here.
    #[derive(Debug, Clone)]
    pub struct Rng(u64);

    impl Rng {
        /// Seeded (0 is made 1).
        pub fn new(seed: u64) -> Self {
            Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
        }
        /// Uniform in [0, 1).
        pub fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// `n` samples every `period_ns` of host time from `start_ns`, on a device clock that runs
    /// `skew_ppm` fast and started at `device_start_ns`, arriving `min_delay_ns` plus `pattern`
    /// late; from sample `step_at` on the minimum delay changes by `step_ns`.
    #[allow(clippy::too_many_arguments)]
    pub fn pairs(
        n: usize,
        period_ns: u64,
        start_ns: u64,
        device_start_ns: u64,
        skew_ppm: f64,
        min_delay_ns: u64,
        pattern: DelayPattern,
        step: Option<(usize, i64)>,
        seed: u64,
    ) -> Vec<Pair> {
        let mut rng = Rng::new(seed);
        let mut out = Vec::with_capacity(n);
        let mut last_arrival = 0u64;
        for i in 0..n {
            let true_ns = start_ns + i as u64 * period_ns;
            let elapsed = (true_ns - start_ns) as f64;
            let device_ns = device_start_ns + (elapsed * (1.0 + skew_ppm * 1e-6)).round() as u64;
            let step_ns = match step {
                Some((at, s)) if i >= at => s,
                _ => 0,
            };
            let base = (true_ns as i64 + min_delay_ns as i64 + step_ns) as u64;
            let arrival = match pattern {
                DelayPattern::LatencyTimer {
                    period_ns,
                    jitter_ns,
                } => {
                    base.div_ceil(period_ns) * period_ns + (rng.uniform() * jitter_ns as f64) as u64
                }
                DelayPattern::UniformInOrder { max_ns } => {
                    base + (rng.uniform() * max_ns as f64) as u64
                }
                DelayPattern::HeavyTail {
                    mean_ns,
                    stall_every,
                    stall_ns,
                } => {
                    let exp = -(1.0 - rng.uniform()).ln() * mean_ns as f64;
                    let stall = if stall_every > 0 && (i as u64).is_multiple_of(stall_every) {
                        stall_ns
                    } else {
                        0
                    };
                    base + exp as u64 + stall
                }
            };
            let host_ns = arrival.max(last_arrival);
            last_arrival = host_ns;
            out.push(Pair {
                device_ns,
                host_ns,
                true_ns,
            });
        }
        out
    }

    /// Errors of the estimate against the truth plus the smallest delay among the pairs from
    /// `from` on (the line a one-way estimator can reach; no estimator can observe that
    /// constant), ns, for those pairs; the same for the arrival time itself; and whether every
    /// one of them was marked converged.
    pub fn errors(
        sync: &mut super::ClockSync,
        pairs: &[Pair],
        from: usize,
    ) -> (Vec<f64>, Vec<f64>, bool) {
        let min_delay_ns = pairs
            .iter()
            .skip(from)
            .map(|p| p.host_ns.saturating_sub(p.true_ns))
            .min()
            .unwrap_or(0);
        let mut est = Vec::new();
        let mut arr = Vec::new();
        let mut all_converged = true;
        for (i, p) in pairs.iter().enumerate() {
            let e = sync.update(p.device_ns, p.host_ns);
            if i >= from {
                all_converged &= e.converged;
                let truth = (p.true_ns + min_delay_ns) as f64;
                est.push(e.t_host_measured_ns as f64 - truth);
                arr.push(p.host_ns as f64 - truth);
            }
        }
        (est, arr, all_converged)
    }

    /// Root mean square.
    pub fn rms(v: &[f64]) -> f64 {
        if v.is_empty() {
            return 0.0;
        }
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    /// The `p`-th percentile (0–100) of |v|, nearest rank.
    pub fn abs_percentile(v: &[f64], p: f64) -> f64 {
        let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
        a.sort_by(f64::total_cmp);
        if a.is_empty() {
            return 0.0;
        }
        let rank = ((p / 100.0) * a.len() as f64).ceil() as usize;
        a[rank.clamp(1, a.len()) - 1]
    }
}

#[cfg(test)]
mod tests {
    use super::simulate::*;
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;
    const FTDI: DelayPattern = DelayPattern::LatencyTimer {
        period_ns: 16 * MS,
        jitter_ns: 50_000,
    };

    fn sync() -> ClockSync {
        ClockSync::new(ClockSyncConfig::default())
    }

    /// 400 Hz for `seconds`.
    fn at_400hz(seconds: usize, skew_ppm: f64, pattern: DelayPattern) -> Vec<Pair> {
        pairs(
            seconds * 400,
            2_500_000,
            5_000_000_000,
            123_456_789,
            skew_ppm,
            800_000,
            pattern,
            None,
            7,
        )
    }

    #[test]
    fn the_default_configuration_is_valid() {
        assert_eq!(ClockSyncConfig::default().validate(), Ok(()));
        let bad = ClockSyncConfig {
            window_ns: 100 * 250_000_000,
            ..ClockSyncConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "window_ns");
    }

    #[test]
    fn a_latency_timer_of_16_ms_is_followed_within_100_us_rms_at_plus_and_minus_skew() {
        for skew in [100.0, -150.0, 200.0, -200.0, 0.0] {
            let p = at_400hz(30, skew, FTDI);
            let mut s = sync();
            let (est, arr, converged) = errors(&mut s, &p, 10 * 400);
            assert!(converged, "{skew} ppm");
            let (rms_est, p99_est) = (rms(&est), abs_percentile(&est, 99.0));
            assert!(rms_est < 100_000.0, "{skew} ppm: {rms_est} ns RMS");
            assert!(p99_est < 250_000.0, "{skew} ppm: {p99_est} ns p99");
            // The arrival alone is milliseconds off.
            assert!(rms(&arr) > 3_000_000.0, "{}", rms(&arr));
            assert!((s.state().skew_ppm - skew).abs() < 20.0, "{:?}", s.state());
        }
    }

    #[test]
    fn uniform_and_heavy_tailed_delays_in_bursts_are_followed_too() {
        for pattern in [
            DelayPattern::UniformInOrder { max_ns: 4 * MS },
            DelayPattern::HeavyTail {
                mean_ns: 2 * MS,
                stall_every: 997,
                stall_ns: 40 * MS,
            },
        ] {
            let p = at_400hz(30, 100.0, pattern);
            let (est, _, converged) = errors(&mut sync(), &p, 10 * 400);
            assert!(converged, "{pattern:?}");
            assert!(rms(&est) < 100_000.0, "{pattern:?}: {}", rms(&est));
            assert!(abs_percentile(&est, 99.0) < 250_000.0, "{pattern:?}");
        }
    }

    #[test]
    fn the_estimate_is_never_after_the_arrival_and_converges_only_after_the_converge_span() {
        let p = at_400hz(12, 100.0, FTDI);
        let mut s = sync();
        for (i, x) in p.iter().enumerate() {
            let e = s.update(x.device_ns, x.host_ns);
            assert!(e.t_host_measured_ns <= x.host_ns);
            if i < 400 * 2 {
                assert!(!e.converged, "converged at sample {i}");
            }
            if i > 400 * 4 {
                assert!(e.converged, "not converged at sample {i}");
            }
        }
    }

    #[test]
    fn the_configured_constant_delay_is_subtracted() {
        let p = at_400hz(20, 50.0, FTDI);
        let mut plain = sync();
        let mut offset = ClockSync::new(ClockSyncConfig {
            constant_delay_ns: 800_000,
            ..ClockSyncConfig::default()
        });
        for x in &p {
            let a = plain.update(x.device_ns, x.host_ns).t_host_measured_ns;
            let b = offset.update(x.device_ns, x.host_ns).t_host_measured_ns;
            assert_eq!(a - b, 800_000);
        }
    }

    #[test]
    fn a_step_down_in_the_delay_is_followed_within_a_block_keeping_the_skew() {
        let mut p = pairs(
            40 * 400,
            2_500_000,
            5_000_000_000,
            0,
            120.0,
            4 * MS,
            FTDI,
            Some((20 * 400, -3 * MS as i64)),
            3,
        );
        let mut s = sync();
        let (before, _, _) = errors(&mut s, &p[..20 * 400], 10 * 400);
        assert!(rms(&before) < 100_000.0);
        // After the step the reachable line is 3 ms lower.
        let rest = p.split_off(20 * 400);
        let (after, _, converged) = errors(&mut s, &rest, 200);
        assert!(converged, "the kept skew keeps it converged");
        assert!(rms(&after) < 100_000.0, "{}", rms(&after));
        assert!((s.state().skew_ppm - 120.0).abs() < 20.0);
    }

    #[test]
    fn a_step_up_in_the_delay_is_followed_after_a_second_without_tilting_the_skew() {
        let mut p = pairs(
            40 * 400,
            2_500_000,
            5_000_000_000,
            0,
            -80.0,
            MS,
            FTDI,
            Some((20 * 400, 3 * MS as i64)),
            5,
        );
        let mut s = sync();
        errors(&mut s, &p[..20 * 400], 0);
        let rest = p.split_off(20 * 400);
        let min_delay = rest.iter().map(|x| x.host_ns - x.true_ns).min().unwrap();
        let mut max_skew_error = 0.0f64;
        let mut after = Vec::new();
        for (i, x) in rest.iter().enumerate() {
            let e = s.update(x.device_ns, x.host_ns);
            max_skew_error = max_skew_error.max((s.state().skew_ppm + 80.0).abs());
            if i >= 2 * 400 {
                after.push(e.t_host_measured_ns as f64 - (x.true_ns + min_delay) as f64);
            }
        }
        assert!(max_skew_error < 30.0, "{max_skew_error} ppm");
        assert!(rms(&after) < 100_000.0, "{}", rms(&after));
    }

    #[test]
    fn a_new_session_and_time_going_back_start_the_fit_over() {
        let p = at_400hz(10, 100.0, FTDI);
        let mut s = sync();
        for x in &p {
            s.update(x.device_ns, x.host_ns);
        }
        assert!(s.state().converged);
        s.restart();
        assert!(!s.state().converged);
        assert_eq!(s.state().restarts, 1);
        // A device whose clock restarted at 0, on the same host clock later on.
        let later = pairs(
            4000,
            2_500_000,
            20_000_000_000,
            0,
            -150.0,
            800_000,
            FTDI,
            None,
            9,
        );
        let mut s2 = s.clone();
        let first = s2.update(later[0].device_ns, later[0].host_ns);
        assert!(!first.converged);
        assert_eq!(s2.state().restarts, 1, "a restart() needs no second one");
        let mut s3 = sync();
        for x in &p {
            s3.update(x.device_ns, x.host_ns);
        }
        s3.update(later[0].device_ns, later[0].host_ns);
        assert_eq!(s3.state().restarts, 1, "device time went back");
        let (est, _, converged) = errors(&mut s3, &later, 3000);
        assert!(converged);
        assert!(rms(&est) < 100_000.0);
    }

    #[test]
    fn a_slightly_older_sample_is_mapped_without_starting_over() {
        let p = at_400hz(10, 100.0, FTDI);
        let mut s = sync();
        for x in &p {
            s.update(x.device_ns, x.host_ns);
        }
        let last = p[p.len() - 1];
        let older = p[p.len() - 3];
        let e = s.update(older.device_ns, last.host_ns);
        assert!(e.converged);
        assert_eq!(s.state().restarts, 0);
        assert!(e.t_host_measured_ns < last.host_ns);
    }

    #[test]
    fn a_huge_jump_forward_starts_over_instead_of_fitting_it() {
        let mut s = sync();
        for x in at_400hz(10, 0.0, FTDI) {
            s.update(x.device_ns, x.host_ns);
        }
        let e = s.update(u64::MAX / 2, u64::MAX / 2 + 5);
        assert!(!e.converged);
        assert_eq!(s.state().restarts, 1);
        let e = s.update(u64::MAX, u64::MAX - 1);
        assert!(e.t_host_measured_ns < u64::MAX);
    }

    #[test]
    fn hours_of_samples_keep_their_precision_through_rebasing() {
        // 6 h at 10 Hz: relative times would reach 2e13 ns without rebasing.
        let p = pairs(
            6 * 3600 * 10,
            100_000_000,
            1_000_000_000,
            10_000,
            60.0,
            500_000,
            FTDI,
            None,
            11,
        );
        let (est, _, converged) = errors(&mut sync(), &p, p.len() - 36_000);
        assert!(converged);
        assert!(rms(&est) < 100_000.0, "{}", rms(&est));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        #[test]
        fn any_skew_rate_and_burst_pattern_is_followed_within_the_issue_bounds(
            skew in -200.0f64..200.0,
            rate_hz in prop::sample::select(vec![100u64, 200, 400, 1000, 2000]),
            timer_ms in 1u64..17,
            min_delay_us in 0u64..2000,
            seed in any::<u64>(),
            device_start in 0u64..(1 << 50),
        ) {
            let period = 1_000_000_000 / rate_hz;
            let n = (20 * rate_hz) as usize;
            let p = pairs(n, period, 3_000_000_000, device_start, skew, min_delay_us * 1000,
                DelayPattern::LatencyTimer { period_ns: timer_ms * MS, jitter_ns: 50_000 },
                None, seed);
            let (est, _, converged) = errors(&mut sync(), &p, n / 2);
            prop_assert!(converged);
            prop_assert!(rms(&est) < 100_000.0, "{} ns RMS", rms(&est));
            prop_assert!(abs_percentile(&est, 99.0) < 250_000.0);
        }

        #[test]
        fn absurd_pairs_never_panic_and_never_estimate_after_the_arrival(
            pairs in proptest::collection::vec((any::<u64>(), any::<u64>()), 1..300),
            small in any::<bool>(),
        ) {
            let mut s = ClockSync::new(ClockSyncConfig { constant_delay_ns: 1000, ..ClockSyncConfig::default() });
            for (d, a) in pairs {
                let (d, a) = if small { (d % 100_000_000_000, a % 100_000_000_000) } else { (d, a) };
                let e = s.update(d, a);
                prop_assert!(e.t_host_measured_ns <= a);
                let st = s.state();
                prop_assert!(st.skew_ppm.is_finite());
            }
        }

        #[test]
        fn out_of_range_configurations_are_clamped_not_panicking(
            block in any::<u64>(), window in any::<u64>(), converge in any::<u64>(),
            skew in any::<f64>(), residual in any::<u64>(), step in any::<u64>(), up in any::<usize>(),
        ) {
            let mut s = ClockSync::new(ClockSyncConfig {
                block_ns: block, window_ns: window, converge_ns: converge, max_skew_ppm: skew,
                max_residual_ns: residual, step_ns: step, step_up_blocks: up, constant_delay_ns: 0,
            });
            for i in 0..2000u64 {
                let e = s.update(i * 5_000_000, i * 5_000_000 + (i % 7) * 1_000_000);
                prop_assert!(e.t_host_measured_ns <= i * 5_000_000 + (i % 7) * 1_000_000);
            }
        }
    }
}
