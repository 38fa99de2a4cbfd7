//! The thread pool that decodes chunks while the read loop reads on, and the in-order
//! reassembly that applies their results, and every other record, strictly in file order, so
//! that the outcome is that of a sequential read.

use super::apply::State;
use super::chunk::ChunkDecompressor;
use super::decode::{chunk_contents, decode_chunk, decode_chunk_fast, ChunkResult, Decoders};
use super::ReadError;
use mcap::records::op;
use std::collections::{BTreeMap, VecDeque};
use std::sync::{mpsc, Mutex, RwLock};

/// Threads decoding chunks at most.
const MAX_DECODE_THREADS: usize = 4;
/// Chunks in flight per decoding thread at most (queued, being decoded, or decoded and waiting
/// for an earlier chunk): the job queue's two each and the one being decoded, as many as keep
/// the workers busy while the sink works. Each costs about 2 MB (the chunk, its decoded items).
const IN_FLIGHT_PER_WORKER: usize = 3;

/// A chunk for a worker: its whole record (opcode, length, body).
struct ChunkJob {
    index: u64,
    offset: u64,
    bytes: Vec<u8>,
}

/// Runs `read` (the read loop) with decoding threads behind the [`Ordered`] it is given;
/// once it returns, waits for the chunks still being decoded and applies them.
pub(super) fn with_decoders<R>(
    known: &RwLock<Decoders>,
    st: &mut State,
    read: impl FnOnce(&mut Ordered, &mut State) -> Result<R, ReadError>,
) -> Result<R, ReadError> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, MAX_DECODE_THREADS);
    // A bounded queue; the memory in flight is bounded by `Ordered`'s chunks in flight.
    let (job_tx, job_rx) = mpsc::sync_channel::<ChunkJob>(workers * 2);
    let job_rx = Mutex::new(job_rx);
    std::thread::scope(|scope| {
        let (done_tx, done_rx) = mpsc::channel::<(u64, ChunkResult)>();
        for _ in 0..workers {
            let (job_rx, done_tx) = (&job_rx, done_tx.clone());
            scope.spawn(move || decode_chunks(job_rx, &done_tx, known));
        }
        drop(done_tx);
        let mut order = Ordered::new(job_tx, done_rx, known, workers * IN_FLIGHT_PER_WORKER);
        let outcome = read(&mut order, st);
        // No more jobs: the workers end once the queue is empty.
        order.jobs = None;
        let value = outcome?;
        order.apply_ready(st, true)?;
        st.drain_samples();
        Ok(value)
    })
}

/// A worker: decodes the chunks it takes, with the channels defined when it takes each.
fn decode_chunks(
    jobs: &Mutex<mpsc::Receiver<ChunkJob>>,
    done: &mpsc::Sender<(u64, ChunkResult)>,
    known: &RwLock<Decoders>,
) {
    let mut decompressor = ChunkDecompressor::new();
    loop {
        let job = match jobs.lock() {
            Ok(rx) => rx.recv(),
            Err(_) => return,
        };
        let Ok(job) = job else { return };
        let snapshot = known.read().map(|k| k.clone()).unwrap_or_default();
        let mut result = decode_chunk_fast(&mut decompressor, &job.bytes, &snapshot)
            .unwrap_or_else(|| decode_chunk(&job.bytes, job.offset, &snapshot));
        result.offset = job.offset;
        // (Also for a chunk the fast path took: a malformed record inside one is found later.)
        result.lost = chunk_contents(&job.bytes);
        result.spare = job.bytes;
        if done.send((job.index, result)).is_err() {
            return;
        }
    }
}

/// Records waiting to be applied, in file order.
enum Pending {
    Chunk(u64),
    Record {
        opcode: u8,
        data: Vec<u8>,
        offset: u64,
    },
}

/// The records of the file in its order, chunks handed to the workers, applied in that order.
pub(super) struct Ordered<'a> {
    pending: VecDeque<Pending>,
    done: BTreeMap<u64, ChunkResult>,
    next_index: u64,
    /// The workers' queue; `None` once the read loop is done.
    jobs: Option<mpsc::SyncSender<ChunkJob>>,
    done_rx: mpsc::Receiver<(u64, ChunkResult)>,
    known: &'a RwLock<Decoders>,
    /// Buffers of applied chunks, for the next jobs.
    spare: Vec<Vec<u8>>,
    /// Chunks handed out and not yet applied: queued, being decoded, or decoded and waiting
    /// for an earlier one.
    in_flight: usize,
    /// At most this many chunks in flight.
    max_in_flight: usize,
}

impl<'a> Ordered<'a> {
    fn new(
        jobs: mpsc::SyncSender<ChunkJob>,
        done_rx: mpsc::Receiver<(u64, ChunkResult)>,
        known: &'a RwLock<Decoders>,
        max_in_flight: usize,
    ) -> Self {
        Self {
            pending: VecDeque::new(),
            done: BTreeMap::new(),
            next_index: 0,
            jobs: Some(jobs),
            done_rx,
            known,
            spare: Vec::new(),
            in_flight: 0,
            max_in_flight: max_in_flight.max(1),
        }
    }

    /// Hands the chunk record `body` (at `offset`) to the workers; false when the read must
    /// stop (the workers are gone, or the sink said stop).
    pub(super) fn push_chunk(
        &mut self,
        body: &[u8],
        offset: u64,
        st: &mut State,
    ) -> Result<bool, ReadError> {
        // Bounds the chunks in flight. The job queue alone does not: while a worker is held up
        // on a chunk (descheduled on a loaded machine) the others go on taking jobs, and their
        // results pile up behind it; the longer the file, the longer the longest such stall, so
        // the peak memory grew with the file (11–13 chunks in flight measured on 10 M samples,
        // and up to 57 MB against 20 MB).
        while self.in_flight >= self.max_in_flight {
            if !self.apply_one_more(st)? {
                return Ok(false);
            }
        }
        let index = self.next_index;
        self.next_index += 1;
        self.in_flight += 1;
        self.pending.push_back(Pending::Chunk(index));
        let job = ChunkJob {
            index,
            offset,
            bytes: chunk_record(body, self.spare.pop().unwrap_or_default()),
        };
        let Some(jobs) = self.jobs.take() else {
            return Ok(false);
        };
        let handed = self.hand_out(&jobs, job, st);
        self.jobs = Some(jobs);
        handed
    }

    /// Waits for the next result of a worker and applies what is then ready in file order.
    /// False when the workers are gone or the sink asked to stop.
    fn apply_one_more(&mut self, st: &mut State) -> Result<bool, ReadError> {
        match self.done_rx.recv() {
            Ok((i, r)) => {
                self.done.insert(i, r);
            }
            Err(_) => return Ok(false),
        }
        self.apply_ready(st, false)?;
        Ok(!st.stop)
    }

    /// Queues a top-level record other than a chunk, to be applied in its turn.
    pub(super) fn push_record(&mut self, opcode: u8, data: &[u8], offset: u64) {
        self.pending.push_back(Pending::Record {
            opcode,
            data: data.to_vec(),
            offset,
        });
    }

    /// Queues `job` for the workers. While the queue is full (it blocks the read loop there),
    /// applies the chunks the workers finish meanwhile (so their samples flow on instead of
    /// waiting for this thread to read the next record). False when the workers are gone.
    fn hand_out(
        &mut self,
        jobs: &mpsc::SyncSender<ChunkJob>,
        mut job: ChunkJob,
        st: &mut State,
    ) -> Result<bool, ReadError> {
        loop {
            match jobs.try_send(job) {
                Ok(()) => return Ok(true),
                Err(mpsc::TrySendError::Disconnected(_)) => return Ok(false),
                Err(mpsc::TrySendError::Full(j)) => {
                    job = j;
                    // The queue is full, so a worker is busy and a result will come.
                    if !self.apply_one_more(st)? {
                        return Ok(false);
                    }
                }
            }
        }
    }

    /// Applies every pending record whose turn has come; with `all`, waits for the workers
    /// until nothing is pending.
    pub(super) fn apply_ready(&mut self, st: &mut State, all: bool) -> Result<(), ReadError> {
        while let Ok((i, r)) = self.done_rx.try_recv() {
            self.done.insert(i, r);
        }
        while let Some(front) = self.pending.front() {
            match front {
                Pending::Record { .. } => {
                    if let Some(Pending::Record {
                        opcode,
                        data,
                        offset,
                    }) = self.pending.pop_front()
                    {
                        st.apply_record(opcode, &data, offset, self.known)?;
                    }
                }
                Pending::Chunk(index) => {
                    let index = *index;
                    let result = match self.done.remove(&index) {
                        Some(r) => r,
                        None if all && st.stop => return Ok(()),
                        None if all => match self.done_rx.recv() {
                            Ok((i, r)) => {
                                self.done.insert(i, r);
                                continue;
                            }
                            // Every worker is gone: nothing more will come.
                            Err(_) => ChunkResult {
                                damage: Some("a decoding thread failed".to_owned()),
                                ..ChunkResult::default()
                            },
                        },
                        None => return Ok(()),
                    };
                    self.pending.pop_front();
                    self.in_flight -= 1;
                    let spare = st.apply_chunk(result, self.known)?;
                    if self.spare.len() < MAX_DECODE_THREADS * 2 {
                        self.spare.push(spare);
                    }
                    st.drain_samples();
                    if st.stop {
                        return Ok(());
                    }
                }
            }
        }
        Ok(())
    }
}

/// The whole chunk record (opcode, length, body), as the chunk reader wants it, in `bytes`
/// (a buffer to reuse).
fn chunk_record(body: &[u8], mut bytes: Vec<u8>) -> Vec<u8> {
    bytes.clear();
    bytes.reserve(9 + body.len());
    bytes.push(op::CHUNK);
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(body);
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reader::{ReadOptions, Recording};
    use std::time::Duration;

    /// A worker held up on the first chunk: meanwhile the read loop hands out no more chunks
    /// than the bound, instead of letting the other results pile up behind that one.
    #[test]
    fn a_held_up_chunk_stops_the_handing_out_at_the_bound() {
        const BOUND: usize = 3;
        const CHUNKS: u64 = 20;
        let known = RwLock::new(Decoders::new());
        let (job_tx, job_rx) = mpsc::sync_channel::<ChunkJob>(CHUNKS as usize);
        let (done_tx, done_rx) = mpsc::channel();
        // Decodes every chunk at once but the first, which it holds until no job has come for
        // a while (a descheduled worker); counts the jobs it took meanwhile.
        let worker = std::thread::spawn(move || {
            let finish = |job: ChunkJob| {
                let result = ChunkResult {
                    offset: job.offset,
                    spare: job.bytes,
                    ..ChunkResult::default()
                };
                let _ = done_tx.send((job.index, result));
            };
            let (mut held, mut taken_while_held) = (None, 0);
            loop {
                match job_rx.recv_timeout(Duration::from_millis(200)) {
                    Ok(job) if job.index == 0 => held = Some(job),
                    Ok(job) => {
                        taken_while_held += usize::from(held.is_some());
                        finish(job);
                    }
                    Err(e) => {
                        if let Some(job) = held.take() {
                            finish(job);
                        }
                        if e == mpsc::RecvTimeoutError::Disconnected {
                            return taken_while_held;
                        }
                    }
                }
            }
        });
        let mut st = State::new(Recording::default(), ReadOptions::default(), None);
        let mut order = Ordered::new(job_tx, done_rx, &known, BOUND);
        for i in 0..CHUNKS {
            assert!(order.push_chunk(b"chunk", i * 100, &mut st).unwrap());
        }
        order.jobs = None;
        order.apply_ready(&mut st, true).unwrap();
        let taken_while_held = worker.join().unwrap();
        assert_eq!(taken_while_held, BOUND - 1);
        assert_eq!(st.rec.chunks, CHUNKS);
        assert_eq!(order.in_flight, 0);
    }
}
