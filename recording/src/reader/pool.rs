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
    // A bounded queue: the memory in flight stays bounded.
    let (job_tx, job_rx) = mpsc::sync_channel::<ChunkJob>(workers * 2);
    let job_rx = Mutex::new(job_rx);
    std::thread::scope(|scope| {
        let (done_tx, done_rx) = mpsc::channel::<(u64, ChunkResult)>();
        for _ in 0..workers {
            let (job_rx, done_tx) = (&job_rx, done_tx.clone());
            scope.spawn(move || decode_chunks(job_rx, &done_tx, known));
        }
        drop(done_tx);
        let mut order = Ordered {
            pending: VecDeque::new(),
            done: BTreeMap::new(),
            next_index: 0,
            jobs: Some(job_tx),
            done_rx,
            known,
            spare: Vec::new(),
        };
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
}

impl Ordered<'_> {
    /// Hands the chunk record `body` (at `offset`) to the workers; false when the read must
    /// stop (the workers are gone, or the sink said stop).
    pub(super) fn push_chunk(
        &mut self,
        body: &[u8],
        offset: u64,
        st: &mut State,
    ) -> Result<bool, ReadError> {
        let index = self.next_index;
        self.next_index += 1;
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
                    match self.done_rx.recv() {
                        Ok((i, r)) => {
                            self.done.insert(i, r);
                        }
                        Err(_) => return Ok(false),
                    }
                    self.apply_ready(st, false)?;
                    if st.stop {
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
