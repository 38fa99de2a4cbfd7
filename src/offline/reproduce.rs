//! Re-running the recorded filter beside a recording's attitudes: what `verify` checks and what
//! `export` fills a compact recording's attitudes in with.
//!
//! Fed the samples the live fuser saw, in its order, the filter reproduces every attitude bit
//! for bit (host times aside). A recorded detail is compared in every field; a recorded
//! estimate (`/attitude/estimate`, no internal state: [`recording::estimate`]) in every field it
//! holds, and then completed with the recomputed gyro bias, covariance and vibration: what an
//! `/attitude/detail` of it would have held. After the first difference the filter's history
//! no longer matches the recording's, so it stops.

use fuser::compare::{first_difference, FieldDifference};
use fuser::filter::Filter;
use recording::estimate::{has_detail, with_detail_of};
use shared::{Attitude, ImuSample};

/// The recorded filter, stepped once per recorded attitude.
pub struct Reproducer {
    filter: Box<dyn Filter>,
    /// The first difference, after which nothing is reproduced.
    diverged: Option<(u64, FieldDifference)>,
}

/// One recorded attitude, reproduced.
pub struct Reproduced {
    /// The recorded attitude, its internal state filled in if it had none.
    pub attitude: Attitude,
    /// Whether it was recorded with its internal state (and so compared in full).
    pub in_full: bool,
}

impl Reproducer {
    /// A reproducer running `filter` (a fresh one, built from the recording's configuration).
    pub fn new(filter: Box<dyn Filter>) -> Self {
        Self {
            filter,
            diverged: None,
        }
    }

    /// Steps the filter on `sample`, the sample of `recorded`, and compares. `None` once the
    /// filter has diverged from the recording (see [`Reproducer::divergence`]).
    pub fn step(&mut self, sample: &ImuSample, recorded: &Attitude) -> Option<Reproduced> {
        if self.diverged.is_some() {
            return None;
        }
        let recomputed = self.filter.step(sample);
        let in_full = has_detail(recorded);
        // An estimate holds no internal state to compare: the recomputed one stands in.
        let attitude = if in_full {
            *recorded
        } else {
            with_detail_of(recorded, &recomputed)
        };
        match first_difference(&attitude, &recomputed) {
            Some(d) => {
                self.diverged = Some((recorded.seq, d));
                None
            }
            None => Some(Reproduced { attitude, in_full }),
        }
    }

    /// The seq and field of the first attitude the filter did not reproduce, if any.
    pub fn divergence(&self) -> Option<&(u64, FieldDifference)> {
        self.diverged.as_ref()
    }
}
