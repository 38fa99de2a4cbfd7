//! Streaming over a recording in bounded memory: [`BatchStream`], an iterator over the
//! [`Batch`]es of a recording (or of its parts) read on a thread of its own, and [`Join`],
//! which pairs each attitude with its sample as they stream by.
//!
//! ```
//! use recording::stream::{BatchStream, Join, Joined, MatchBy};
//! use recording::{write_session, RecorderOptions};
//! use shared::{Attitude, ImuSample};
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("s.mcap");
//! let samples: Vec<ImuSample> = (0..10).map(|seq| ImuSample { seq, ..Default::default() }).collect();
//! let attitudes: Vec<Attitude> = (5..10).map(|seq| Attitude { seq, ..Default::default() }).collect();
//! write_session(&path, &RecorderOptions::default(), &[], &samples, &attitudes)?;
//! let mut stream = BatchStream::open(&path, recording::ReadOptions::default());
//! let mut join = Join::new(MatchBy::Seq);
//! let (mut pairs, mut alone) = (0, 0);
//! let mut count = |j: Joined| match j {
//!     Joined::Pair(..) => pairs += 1,
//!     _ => alone += 1,
//! };
//! for batch in stream.by_ref() {
//!     join.push(batch.samples, batch.attitudes, &mut count);
//! }
//! join.finish(&mut count);
//! let rec = stream.finish()?;
//! assert!(rec.complete && rec.samples.is_empty());
//! assert_eq!((pairs, alone), (5, 5));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::reader::{Batch, ReadError, ReadOptions, Recording};
use shared::{Attitude, ImuSample};
use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;

/// Batches in flight between the reading thread and the consumer (each about one chunk).
const QUEUE_BATCHES: usize = 4;

/// The batches of a recording, read on a thread of its own (with its chunk decoders) while the
/// consumer works; a split recording is read part after part. Iterate, then call
/// [`BatchStream::finish`] for what describes the file (metadata, completeness, damage).
/// Dropping the stream early stops the read.
pub struct BatchStream {
    rx: Option<Receiver<Batch>>,
    handle: Option<JoinHandle<Result<Recording, ReadError>>>,
    path: PathBuf,
}

impl BatchStream {
    /// Starts reading `path` (a recording, or the configured output of a split one).
    pub fn open(path: &Path, options: ReadOptions) -> Self {
        let (tx, rx) = sync_channel::<Batch>(QUEUE_BATCHES);
        let owned = path.to_owned();
        let handle = std::thread::spawn(move || {
            crate::split::visit_recording_or_parts(&owned, options, &mut |batch| match tx
                .send(batch)
            {
                Ok(()) => ControlFlow::Continue(()),
                Err(_) => ControlFlow::Break(()),
            })
        });
        Self {
            rx: Some(rx),
            handle: Some(handle),
            path: path.to_owned(),
        }
    }

    /// Waits for the read to end (stopping it if the batches were not all taken) and returns
    /// what describes the file: its [`Recording`] without samples, attitudes or health.
    pub fn finish(mut self) -> Result<Recording, ReadError> {
        self.rx = None;
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            _ => Err(ReadError::Io {
                path: self.path.clone(),
                source: std::io::Error::other("the reading thread failed"),
            }),
        }
    }
}

impl Iterator for BatchStream {
    type Item = Batch;

    fn next(&mut self) -> Option<Batch> {
        self.rx.as_ref()?.recv().ok()
    }
}

impl Drop for BatchStream {
    fn drop(&mut self) {
        self.rx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// How an attitude is paired with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatchBy {
    /// The same `seq` (samples and attitudes of one recording).
    Seq,
    /// The same device time `t_device_ns` (samples of another file).
    DeviceTime,
}

impl MatchBy {
    fn of_sample(self, s: &ImuSample) -> u64 {
        match self {
            MatchBy::Seq => s.seq,
            MatchBy::DeviceTime => s.t_device_ns,
        }
    }
    fn of_attitude(self, a: &Attitude) -> u64 {
        match self {
            MatchBy::Seq => a.seq,
            MatchBy::DeviceTime => a.t_device_ns,
        }
    }
}

/// What [`Join`] hands on: every sample exactly once, in order, with its attitude when there
/// is one, and every attitude no sample matched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Joined {
    /// A sample and its attitude.
    Pair(ImuSample, Attitude),
    /// A sample no attitude matched.
    Sample(ImuSample),
    /// An attitude no sample matched.
    Attitude(Attitude),
}

/// Pairs samples with attitudes by a key that grows along the file (`seq` or device time),
/// holding at most [`Join::LIMIT`] of either waiting: the two streams of a recording are
/// interleaved, an attitude a little behind its sample, so a short wait pairs them all.
#[derive(Debug)]
pub struct Join {
    by: MatchBy,
    /// Each with its session (a restarted reader counts `seq` from 0 again): pairs are made
    /// within a session only.
    samples: VecDeque<(u32, ImuSample)>,
    attitudes: VecDeque<(u32, Attitude)>,
    sample_sessions: shared::seq::Sessions,
    attitude_sessions: shared::seq::Sessions,
}

impl Join {
    /// Samples (or attitudes) held waiting for their partner at most; beyond, the oldest goes
    /// on alone. 65 536 samples are 33 s at 2 kHz, about 10 MB.
    pub const LIMIT: usize = 1 << 16;

    /// An empty join.
    pub fn new(by: MatchBy) -> Self {
        Self {
            by,
            samples: VecDeque::new(),
            attitudes: VecDeque::new(),
            sample_sessions: shared::seq::Sessions::default(),
            attitude_sessions: shared::seq::Sessions::default(),
        }
    }

    /// Samples and attitudes waiting.
    pub fn waiting(&self) -> (usize, usize) {
        (self.samples.len(), self.attitudes.len())
    }

    /// Adds samples and attitudes (each in file order) and hands on what is settled.
    pub fn push(
        &mut self,
        samples: Vec<ImuSample>,
        attitudes: Vec<Attitude>,
        out: &mut impl FnMut(Joined),
    ) {
        let sessions = &mut self.sample_sessions;
        self.samples
            .extend(samples.into_iter().map(|s| (sessions.observe(s.seq), s)));
        let sessions = &mut self.attitude_sessions;
        self.attitudes
            .extend(attitudes.into_iter().map(|a| (sessions.observe(a.seq), a)));
        self.settle(Self::LIMIT, out);
    }

    /// Hands on everything still waiting (at the end of the file).
    pub fn finish(&mut self, out: &mut impl FnMut(Joined)) {
        self.settle(0, out);
    }

    fn settle(&mut self, limit: usize, out: &mut impl FnMut(Joined)) {
        loop {
            match (self.samples.front(), self.attitudes.front()) {
                (Some((ss, s)), Some((sa, a))) => {
                    let ks = (*ss, self.by.of_sample(s));
                    let ka = (*sa, self.by.of_attitude(a));
                    if ks == ka {
                        if let (Some((_, s)), Some((_, a))) =
                            (self.samples.pop_front(), self.attitudes.pop_front())
                        {
                            out(Joined::Pair(s, a));
                        }
                    } else if ks < ka {
                        if let Some((_, s)) = self.samples.pop_front() {
                            out(Joined::Sample(s));
                        }
                    } else if let Some((_, a)) = self.attitudes.pop_front() {
                        out(Joined::Attitude(a));
                    }
                }
                (Some(_), None) if self.samples.len() > limit => {
                    if let Some((_, s)) = self.samples.pop_front() {
                        out(Joined::Sample(s));
                    }
                }
                (None, Some(_)) if self.attitudes.len() > limit => {
                    if let Some((_, a)) = self.attitudes.pop_front() {
                        out(Joined::Attitude(a));
                    }
                }
                _ => return,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(seq: u64) -> ImuSample {
        ImuSample {
            seq,
            ..ImuSample::default()
        }
    }
    fn a(seq: u64) -> Attitude {
        Attitude {
            seq,
            ..Attitude::default()
        }
    }

    #[test]
    fn attitudes_behind_their_samples_are_paired_and_gaps_go_on_alone() {
        let mut join = Join::new(MatchBy::Seq);
        let mut got = Vec::new();
        let mut out = |j: Joined| {
            got.push(match j {
                Joined::Pair(s, a) => (Some(s.seq), Some(a.seq)),
                Joined::Sample(s) => (Some(s.seq), None),
                Joined::Attitude(a) => (None, Some(a.seq)),
            })
        };
        join.push(vec![s(0), s(1), s(2)], vec![a(0)], &mut out);
        join.push(vec![s(4)], vec![a(1), a(3), a(4)], &mut out);
        join.push(vec![], vec![a(5)], &mut out);
        join.finish(&mut out);
        assert_eq!(
            got,
            [
                (Some(0), Some(0)),
                (Some(1), Some(1)),
                (Some(2), None),
                (None, Some(3)),
                (Some(4), Some(4)),
                (None, Some(5)),
            ]
        );
    }

    #[test]
    fn a_stream_without_partners_is_held_no_longer_than_the_limit() {
        let mut join = Join::new(MatchBy::Seq);
        let mut alone = 0;
        let samples: Vec<ImuSample> = (0..(Join::LIMIT as u64 + 100)).map(s).collect();
        join.push(samples, vec![], &mut |_| alone += 1);
        assert_eq!(alone, 100);
        assert_eq!(join.waiting(), (Join::LIMIT, 0));
    }
}
