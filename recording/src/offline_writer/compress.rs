//! Chunks compressed on worker threads: each chunk's records compressed with zstd in one call,
//! its CRCs computed and its message index records built there, handed back in the order the
//! chunks were given, so the file is written in order while the workers run ahead.

use super::records::{self, ChunkHeader, TooLong};
use std::collections::VecDeque;
use std::sync::mpsc::{channel, sync_channel, Receiver, Sender, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// A closed chunk, uncompressed.
#[derive(Debug, Default)]
pub(crate) struct OpenChunk {
    /// The records, as they go into the chunk.
    pub(crate) records: Vec<u8>,
    /// Per channel id, the (log time, offset in `records`) of its messages.
    pub(crate) index: Vec<Vec<(u64, u64)>>,
    /// Earliest and latest log time of its messages, if it has any.
    pub(crate) bounds: Option<(u64, u64)>,
}

impl OpenChunk {
    /// Appends a message record of `channel_id` at `log_time`: `head` (as
    /// [`records::message_head`] lays it out), then `data`.
    pub(crate) fn push_message(
        &mut self,
        channel_id: u16,
        log_time: u64,
        head: &[u8],
        data: &[u8],
    ) {
        let slot = usize::from(channel_id);
        if self.index.len() <= slot {
            self.index.resize_with(slot + 1, Vec::new);
        }
        self.index[slot].push((log_time, self.records.len() as u64));
        self.records.extend_from_slice(head);
        self.records.extend_from_slice(data);
        self.bounds = Some(match self.bounds {
            None => (log_time, log_time),
            Some((a, b)) => (a.min(log_time), b.max(log_time)),
        });
    }

    /// Empties it, keeping its buffers.
    fn clear(&mut self) {
        self.records.clear();
        self.index.iter_mut().for_each(Vec::clear);
        self.bounds = None;
    }
}

/// A chunk ready to go into the file: its record (`head` then `compressed`), then `indexes`
/// (its message index records), with what the chunk index needs.
#[derive(Debug)]
pub(crate) struct FinishedChunk {
    pub(crate) header: ChunkHeader,
    pub(crate) head: [u8; records::CHUNK_HEAD],
    pub(crate) compressed: Vec<u8>,
    pub(crate) indexes: Vec<u8>,
    /// Per channel with messages, its message index record's offset in `indexes`.
    pub(crate) index_offsets: Vec<(u16, u64)>,
    /// CRC of `head`, `compressed` and `indexes` in turn: the chunk's share of the data
    /// section's CRC.
    pub(crate) crc: crc32fast::Hasher,
    /// The emptied chunk, to be filled again.
    pub(crate) spent: OpenChunk,
}

/// Why a chunk could not be compressed.
#[derive(Debug, thiserror::Error)]
pub enum CompressError {
    /// zstd failed (or a compression thread could not be started).
    #[error("zstd failed: {0}")]
    Zstd(#[source] std::io::Error),
    /// A message index outgrew the u32 length MCAP gives it.
    #[error("a message index is too long for MCAP")]
    TooLong,
    /// A compression thread stopped (it panicked) before it handed its chunk back.
    #[error("the compression thread stopped")]
    WorkerGone,
}

impl From<TooLong> for CompressError {
    fn from(_: TooLong) -> Self {
        CompressError::TooLong
    }
}

struct Job {
    chunk: OpenChunk,
    /// A buffer for the compressed bytes, reused from an earlier chunk.
    compressed: Vec<u8>,
    reply: SyncSender<Result<FinishedChunk, CompressError>>,
}

/// Worker threads compressing chunks, with the chunks given to them in order.
pub(crate) struct CompressorPool {
    jobs: Option<Sender<Job>>,
    workers: Vec<JoinHandle<()>>,
    /// Replies of the chunks given and not yet taken, oldest first.
    pending: VecDeque<Receiver<Result<FinishedChunk, CompressError>>>,
    max_pending: usize,
    spare_compressed: Vec<Vec<u8>>,
}

impl CompressorPool {
    /// `threads` workers (at least one) compressing at zstd `level` (0 = zstd's default).
    pub(crate) fn new(threads: usize, level: i32) -> Result<Self, CompressError> {
        let (tx, rx) = channel::<Job>();
        let rx = Arc::new(Mutex::new(rx));
        let threads = threads.max(1);
        let mut workers = Vec::with_capacity(threads);
        for i in 0..threads {
            let compressor = zstd::bulk::Compressor::new(level).map_err(CompressError::Zstd)?;
            let rx = Arc::clone(&rx);
            let handle = std::thread::Builder::new()
                .name(format!("mcap-zstd-{i}"))
                .spawn(move || work(&rx, compressor))
                .map_err(CompressError::Zstd)?;
            workers.push(handle);
        }
        Ok(Self {
            jobs: Some(tx),
            workers,
            pending: VecDeque::new(),
            // Enough to keep every worker busy while the oldest chunk is written.
            max_pending: 2 * threads,
            spare_compressed: Vec::new(),
        })
    }

    /// Whether a chunk given earlier has not been taken back yet.
    pub(crate) fn has_pending(&self) -> bool {
        !self.pending.is_empty()
    }

    /// Whether so many chunks are in flight that the oldest should be taken before another is
    /// given.
    pub(crate) fn is_full(&self) -> bool {
        self.pending.len() >= self.max_pending
    }

    /// Gives a closed chunk to the workers.
    pub(crate) fn submit(&mut self, chunk: OpenChunk) -> Result<(), CompressError> {
        let (reply, rx) = sync_channel(1);
        let compressed = self.spare_compressed.pop().unwrap_or_default();
        let jobs = self.jobs.as_ref().ok_or(CompressError::WorkerGone)?;
        jobs.send(Job {
            chunk,
            compressed,
            reply,
        })
        .map_err(|_| CompressError::WorkerGone)?;
        self.pending.push_back(rx);
        Ok(())
    }

    /// The oldest chunk given and not yet taken, once it is compressed; `None` if there is
    /// none.
    pub(crate) fn next_finished(&mut self) -> Option<Result<FinishedChunk, CompressError>> {
        let rx = self.pending.pop_front()?;
        Some(rx.recv().unwrap_or(Err(CompressError::WorkerGone)))
    }

    /// Takes back a compressed-bytes buffer once its chunk is written.
    pub(crate) fn recycle(&mut self, mut compressed: Vec<u8>) {
        compressed.clear();
        self.spare_compressed.push(compressed);
    }
}

impl Drop for CompressorPool {
    fn drop(&mut self) {
        // Without a sender the workers' next receive fails and they return.
        self.jobs = None;
        self.pending.clear();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

fn work(jobs: &Mutex<Receiver<Job>>, mut compressor: zstd::bulk::Compressor<'static>) {
    loop {
        // The lock is held only while waiting for the next job, not while compressing.
        let job = match jobs.lock() {
            Ok(rx) => rx.recv(),
            Err(_) => return,
        };
        let Ok(job) = job else { return };
        let result = finish(&mut compressor, job.chunk, job.compressed);
        if job.reply.send(result).is_err() {
            return;
        }
    }
}

/// Compresses a chunk and builds its record head and message indexes.
fn finish(
    compressor: &mut zstd::bulk::Compressor<'static>,
    mut chunk: OpenChunk,
    mut compressed: Vec<u8>,
) -> Result<FinishedChunk, CompressError> {
    compressed.clear();
    compressed.reserve(zstd::compress_bound(chunk.records.len()));
    compressor
        .compress_to_buffer(&chunk.records, &mut compressed)
        .map_err(CompressError::Zstd)?;
    let (message_start_time, message_end_time) = chunk.bounds.unwrap_or((0, 0));
    let header = ChunkHeader {
        message_start_time,
        message_end_time,
        uncompressed_size: chunk.records.len() as u64,
        uncompressed_crc: crc32fast::hash(&chunk.records),
        compressed_size: compressed.len() as u64,
    };
    let head = records::chunk_head(&header);
    let mut indexes = Vec::new();
    let mut index_offsets = Vec::new();
    for (channel_id, entries) in chunk.index.iter().enumerate() {
        if entries.is_empty() {
            continue;
        }
        let Ok(channel_id) = u16::try_from(channel_id) else {
            return Err(CompressError::TooLong);
        };
        index_offsets.push((channel_id, indexes.len() as u64));
        records::message_index(&mut indexes, channel_id, entries)?;
    }
    let mut crc = crc32fast::Hasher::new();
    crc.update(&head);
    crc.update(&compressed);
    crc.update(&indexes);
    chunk.clear();
    Ok(FinishedChunk {
        header,
        head,
        compressed,
        indexes,
        index_offsets,
        crc,
        spent: chunk,
    })
}
