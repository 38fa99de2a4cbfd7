//! Gap accounting by sequence number: a jump in `seq` is a gap, and the samples it skipped are
//! counted, never hidden.
//!
//! ```
//! use shared::seq::SeqTracker;
//! let mut t = SeqTracker::default();
//! for s in [0, 1, 2, 5, 6] { t.observe(s); }
//! assert_eq!((t.gaps(), t.lost()), (1, 2));
//! ```

/// Numbers the sessions of a stream of sequence numbers: a new session starts where `seq` goes
/// back (a restarted reader counts from 0 again), as the fuser's harness decides. A recording
/// with several sessions holds each `seq` more than once; `(session, seq)` names one sample.
///
/// ```
/// use shared::seq::Sessions;
/// let mut s = Sessions::default();
/// let keys: Vec<_> = [0, 1, 2, 0, 1].iter().map(|&q| s.key(q)).collect();
/// assert_eq!(keys, [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]);
/// ```
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sessions {
    last: Option<u64>,
    current: u32,
}

impl Sessions {
    /// The session `seq` belongs to (0 for the first).
    pub fn observe(&mut self, seq: u64) -> u32 {
        if self.last.is_some_and(|last| seq < last) {
            self.current += 1;
        }
        self.last = Some(seq);
        self.current
    }

    /// `(session, seq)`: the key of this sample among all of the stream's.
    pub fn key(&mut self, seq: u64) -> (u32, u64) {
        (self.observe(seq), seq)
    }
}

/// Counts gaps and lost samples in a stream of sequence numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<u64>,
    received: u64,
    gaps: u64,
    lost: u64,
    out_of_order: u64,
}

/// What one observed sequence number meant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first sequence number, or the one after the last.
    InOrder,
    /// `lost` numbers were skipped before this one.
    Gap { lost: u64 },
    /// Not after the last one (a restarted source, a duplicate): counted, and tracking restarts
    /// from it.
    OutOfOrder,
}

impl SeqTracker {
    /// Accounts for `seq` and says what it meant.
    pub fn observe(&mut self, seq: u64) -> SeqEvent {
        self.received += 1;
        let event = match self.last {
            None => SeqEvent::InOrder,
            Some(last) if seq == last.wrapping_add(1) => SeqEvent::InOrder,
            Some(last) if seq > last => {
                let lost = seq - last - 1;
                self.gaps += 1;
                self.lost += lost;
                SeqEvent::Gap { lost }
            }
            Some(_) => {
                self.out_of_order += 1;
                SeqEvent::OutOfOrder
            }
        };
        self.last = Some(seq);
        event
    }

    /// Sequence numbers observed.
    pub fn received(&self) -> u64 {
        self.received
    }
    /// Jumps forward in `seq`.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }
    /// Sequence numbers skipped by those jumps.
    pub fn lost(&self) -> u64 {
        self.lost
    }
    /// Sequence numbers that were not after the previous one.
    pub fn out_of_order(&self) -> u64 {
        self.out_of_order
    }
    /// The last sequence number observed.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn contiguous_stream_has_no_gaps() {
        let mut t = SeqTracker::default();
        for s in 10..1000 {
            assert_eq!(t.observe(s), SeqEvent::InOrder);
        }
        assert_eq!((t.gaps(), t.lost(), t.received()), (0, 0, 990));
    }

    #[test]
    fn a_restart_from_zero_is_out_of_order_not_a_huge_loss() {
        let mut t = SeqTracker::default();
        t.observe(100);
        assert_eq!(t.observe(0), SeqEvent::OutOfOrder);
        assert_eq!(t.observe(1), SeqEvent::InOrder);
        assert_eq!(t.lost(), 0);
    }

    proptest! {
        #[test]
        fn lost_counts_exactly_the_dropped_numbers(keep in proptest::collection::vec(any::<bool>(), 1..500)) {
            let kept: Vec<u64> = keep.iter().enumerate().filter(|(_, k)| **k).map(|(i, _)| i as u64).collect();
            prop_assume!(!kept.is_empty());
            let mut t = SeqTracker::default();
            for &s in &kept { t.observe(s); }
            let span = kept[kept.len() - 1] - kept[0] + 1;
            prop_assert_eq!(t.lost(), span - kept.len() as u64);
        }
    }
}
