//! Device time: SampleTimeFine (10 kHz ticks) unwrapped into nanoseconds, and PacketCounter
//! jumps turned into lost-sample counts.
//!
//! ```
//! use imu_reader::mti::time::{CounterTracker, StfUnwrapper, STF_MODULUS_DAY};
//! let mut t = StfUnwrapper::new(STF_MODULUS_DAY);
//! assert_eq!(t.unwrap_ns(STF_MODULUS_DAY as u32 - 100), (STF_MODULUS_DAY - 100) * 100_000);
//! assert_eq!(t.unwrap_ns(0), STF_MODULUS_DAY * 100_000); // wrapped after one day
//! let mut c = CounterTracker::default();
//! assert_eq!(c.lost_before(65535), 0);
//! assert_eq!(c.lost_before(2), 2); // 0 and 1 were missed
//! ```

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// SampleTimeFine ticks per second.
pub const STF_HZ: u64 = 10_000;
/// Nanoseconds per SampleTimeFine tick.
pub const NS_PER_TICK: u64 = 1_000_000_000 / STF_HZ;
/// SampleTimeFine modulus of the MTi-1 and 600-series: 2³² ticks (about 4.97 days).
pub const STF_MODULUS_U32: u64 = 1 << 32;
/// SampleTimeFine modulus of the MTi-10/100-series: one day, 864 000 000 ticks.
pub const STF_MODULUS_DAY: u64 = 864_000_000;

/// Where SampleTimeFine wraps (`[reader.mti] sample_time_wrap`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum StfWrap {
    /// By product code: one day on the MTi-10/100 series (MTi-10…300, MTi-G-7xx), 2³² otherwise.
    #[default]
    Auto,
    /// At 2³² ticks.
    U32,
    /// After one day (864 000 000 ticks).
    Day,
}

impl StfWrap {
    /// The modulus in ticks for a device with `product_code` (None: unknown, e.g. listening only).
    pub fn modulus(self, product_code: Option<&str>) -> u64 {
        match self {
            StfWrap::U32 => STF_MODULUS_U32,
            StfWrap::Day => STF_MODULUS_DAY,
            StfWrap::Auto => match product_code.map(model_number) {
                Some(Some(n)) if is_mkiv_10_100_series(n) => STF_MODULUS_DAY,
                _ => STF_MODULUS_U32,
            },
        }
    }
}

/// The model number of a product code: `MTi-30-2A8G4` → 30, `MTi-G-710-2A8G4` → 710,
/// `MTi-680G` → 680.
pub fn model_number(product_code: &str) -> Option<u32> {
    let rest = product_code.trim().strip_prefix("MTi-")?;
    let rest = rest.strip_prefix("G-").unwrap_or(rest);
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

/// MTi-10, -20, -30, -100, -200, -300 and the MTi-G-700/710: the MkIV 10/100 series.
fn is_mkiv_10_100_series(model: u32) -> bool {
    matches!(model, 10 | 20 | 30 | 100 | 200 | 300 | 700 | 710)
}

/// Whether a model gives its own orientation: the IMU-only models (MTi-1, -10, -100, -610)
/// do not (xbus.md §6).
pub fn model_has_orientation(product_code: &str) -> bool {
    !matches!(model_number(product_code), Some(1 | 10 | 100 | 610))
}

impl FromStr for StfWrap {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(StfWrap::Auto),
            "u32" => Ok(StfWrap::U32),
            "day" => Ok(StfWrap::Day),
            other => Err(format!(
                "unknown sample_time_wrap {other:?}: expected auto, u32 or day"
            )),
        }
    }
}

impl fmt::Display for StfWrap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StfWrap::Auto => "auto",
            StfWrap::U32 => "u32",
            StfWrap::Day => "day",
        })
    }
}

impl TryFrom<String> for StfWrap {
    type Error = String;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<StfWrap> for String {
    fn from(w: StfWrap) -> Self {
        w.to_string()
    }
}

/// Unwraps SampleTimeFine into a monotonic tick count.
///
/// A step back by more than half the modulus is a wrap; a small step back (GNSS messages carry a
/// SampleTimeFine older than the inertial message before them) is kept as it is, and a step
/// forward by more than half the modulus right after a wrap is such an older message from before
/// the wrap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StfUnwrapper {
    modulus: u64,
    last: Option<u64>,
    wraps: u64,
}

impl StfUnwrapper {
    /// An unwrapper for a counter that wraps at `modulus` ticks.
    pub fn new(modulus: u64) -> Self {
        Self {
            modulus: modulus.max(2),
            last: None,
            wraps: 0,
        }
    }

    /// The modulus in ticks.
    pub fn modulus(&self) -> u64 {
        self.modulus
    }

    /// Unwrapped ticks of a raw SampleTimeFine value.
    pub fn unwrap_ticks(&mut self, raw: u32) -> u64 {
        let raw = u64::from(raw) % self.modulus;
        let half = self.modulus / 2;
        let Some(last) = self.last else {
            self.last = Some(raw);
            return raw;
        };
        if raw < last && last - raw > half {
            self.wraps += 1;
        } else if raw > last && raw - last > half && self.wraps > 0 {
            // An older message from before the last wrap: do not move `last`.
            return (self.wraps - 1) * self.modulus + raw;
        }
        self.last = Some(raw);
        self.wraps * self.modulus + raw
    }

    /// Unwrapped time of a raw SampleTimeFine value, ns.
    pub fn unwrap_ns(&mut self, raw: u32) -> u64 {
        self.unwrap_ticks(raw).saturating_mul(NS_PER_TICK)
    }
}

/// Counts the messages a PacketCounter (u16, +1 per message, wraps at 65536) says were missed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CounterTracker {
    last: Option<u16>,
    /// Messages that repeated the previous counter (not counted as lost).
    pub repeats: u64,
}

impl CounterTracker {
    /// Messages missed between the previous counter and `counter`.
    pub fn lost_before(&mut self, counter: u16) -> u64 {
        let lost = match self.last {
            None => 0,
            Some(last) => match counter.wrapping_sub(last) {
                0 => {
                    self.repeats += 1;
                    0
                }
                d => u64::from(d - 1),
            },
        };
        self.last = Some(counter);
        lost
    }

    /// Forget the previous counter (after the device was reconfigured: it did not measure while
    /// in config mode, and may restart its counter).
    pub fn forget(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn one_day_devices_are_recognised_by_product_code() {
        assert_eq!(StfWrap::Auto.modulus(Some("MTi-30-2A8G4")), STF_MODULUS_DAY);
        assert_eq!(
            StfWrap::Auto.modulus(Some("MTi-G-710-2A8G4")),
            STF_MODULUS_DAY
        );
        assert_eq!(
            StfWrap::Auto.modulus(Some("MTi-630-8A1G6")),
            STF_MODULUS_U32
        );
        assert_eq!(StfWrap::Auto.modulus(Some("MTi-3-8A7G6")), STF_MODULUS_U32);
        assert_eq!(StfWrap::Auto.modulus(None), STF_MODULUS_U32);
        assert_eq!(StfWrap::Day.modulus(Some("MTi-630")), STF_MODULUS_DAY);
        assert!(!model_has_orientation("MTi-100-2A8G4"));
        assert!(model_has_orientation("MTi-300-2A8G4"));
        assert_eq!("day".parse::<StfWrap>(), Ok(StfWrap::Day));
        assert!("week".parse::<StfWrap>().unwrap_err().contains("auto"));
    }

    #[test]
    fn wraps_at_two_to_the_32_are_unwrapped() {
        let mut t = StfUnwrapper::new(STF_MODULUS_U32);
        assert_eq!(t.unwrap_ticks(u32::MAX - 24), u64::from(u32::MAX) - 24);
        assert_eq!(t.unwrap_ticks(0), 1 << 32);
        assert_eq!(t.unwrap_ticks(25), (1 << 32) + 25);
    }

    #[test]
    fn an_older_gnss_time_stamp_is_not_a_wrap() {
        let mut t = StfUnwrapper::new(STF_MODULUS_DAY);
        assert_eq!(t.unwrap_ticks(50_000), 50_000);
        assert_eq!(t.unwrap_ticks(49_500), 49_500);
        assert_eq!(t.unwrap_ticks(50_100), 50_100);
    }

    #[test]
    fn an_older_time_stamp_from_before_a_wrap_stays_before_it() {
        let m = STF_MODULUS_DAY;
        let mut t = StfUnwrapper::new(m);
        t.unwrap_ticks((m - 10) as u32);
        assert_eq!(t.unwrap_ticks(5), m + 5);
        assert_eq!(t.unwrap_ticks((m - 400) as u32), m - 400);
        assert_eq!(t.unwrap_ticks(10), m + 10);
    }

    #[test]
    fn counter_jumps_count_the_missed_messages_across_the_wrap() {
        let mut c = CounterTracker::default();
        assert_eq!(c.lost_before(10), 0);
        assert_eq!(c.lost_before(11), 0);
        assert_eq!(c.lost_before(15), 3);
        assert_eq!(c.lost_before(15), 0);
        assert_eq!(c.repeats, 1);
        c.forget();
        assert_eq!(c.lost_before(3), 0);
    }

    proptest! {
        #[test]
        fn unwrapped_time_advances_by_exactly_the_steps_taken(
            start in 0u64..STF_MODULUS_DAY,
            steps in proptest::collection::vec(1u64..5_000_000, 1..200),
            day in any::<bool>(),
        ) {
            let m = if day { STF_MODULUS_DAY } else { STF_MODULUS_U32 };
            let start = start % m;
            let mut t = StfUnwrapper::new(m);
            let mut truth = start;
            prop_assert_eq!(t.unwrap_ticks(start as u32), start);
            for s in steps {
                truth += s;
                prop_assert_eq!(t.unwrap_ticks((truth % m) as u32), truth);
            }
        }

        #[test]
        fn counter_loss_equals_the_skipped_count(start in any::<u16>(), skips in proptest::collection::vec(0u16..1000, 1..100)) {
            let mut c = CounterTracker::default();
            let mut pc = start;
            c.lost_before(pc);
            for s in skips {
                pc = pc.wrapping_add(s + 1);
                prop_assert_eq!(c.lost_before(pc), u64::from(s));
            }
        }
    }
}
