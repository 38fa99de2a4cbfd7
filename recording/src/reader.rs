//! Reading a recording back, linearly, so that a truncated file (a killed logger, a full disk)
//! still yields every complete chunk.
//!
//! `mcap::Summary::read` fails on a file without a footer, and Python's `make_reader` yields
//! nothing from one; this reader walks the records from the start instead, decodes every chunk
//! whose bytes are all there and whose CRC holds, and says what was lost.
//!
//! ```
//! use recording::reader::read_recording;
//! use recording::writer::{Recorder, RecorderOptions};
//! use shared::ImuSample;
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("r.mcap");
//! let mut rec = Recorder::create(&path, &RecorderOptions::default())?;
//! rec.write_imu(&ImuSample { seq: 3, ..ImuSample::default() }, 1)?;
//! rec.finish()?;
//! let r = read_recording(&path)?;
//! assert!(r.complete);
//! assert_eq!(r.samples[0].seq, 3);
//! assert_eq!(r.counts["/imu/data"], 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::cdr::{self, CdrError};
use crate::chunk::{ChunkDecompressor, ChunkRecord};
use crate::schemas::MESSAGE_ENCODING;
use crate::writer::Channel;
use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;
use shared::{Attitude, Health, ImuSample};
use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Mutex, RwLock};

/// Largest uncompressed chunk accepted, bytes (the writer's chunks are about 1 MiB).
pub const MAX_CHUNK_BYTES: usize = 256 << 20;
/// Bytes read from the file at a time.
const READ_BLOCK: usize = 1 << 20;

/// What can go wrong reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path} is not an MCAP file: {reason}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What was found.
        reason: String,
    },
    /// One of the pipeline's topics has a schema or encoding this reader does not know.
    #[error("{path}: topic {topic} has schema {schema:?} / encoding {encoding:?}, expected {expected:?} / \"cdr\"")]
    UnknownSchema {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The schema name found (or a note that the schema record is missing).
        schema: String,
        /// The channel's message encoding found.
        encoding: String,
        /// The schema name expected.
        expected: &'static str,
    },
    /// A message of a pipeline topic is not valid CDR for its schema.
    #[error("{path}: message {index} on {topic} cannot be decoded: {source}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message among that topic's messages, from 0.
        index: u64,
        /// Why.
        #[source]
        source: CdrError,
    },
}

/// Everything read back from a recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// Every sample of `/imu/sample`, in file order.
    pub samples: Vec<ImuSample>,
    /// Every attitude of `/attitude/detail`, in file order.
    pub attitudes: Vec<Attitude>,
    /// Every health report of `/diagnostics`, in file order.
    pub health: Vec<Health>,
    /// Metadata records by name (a later record of the same name replaces an earlier one).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Messages per topic (every topic, ours or not).
    pub counts: BTreeMap<String, u64>,
    /// Whether the summary and footer were reached: the file was closed properly.
    pub complete: bool,
    /// Bytes up to the end of the last record that was read whole, bytes.
    pub recovered_bytes: u64,
    /// File size, bytes.
    pub total_bytes: u64,
    /// Chunks decoded.
    pub chunks: u64,
    /// Complete chunks that could not be decoded (bad CRC, bad compression) and were skipped.
    pub damaged_chunks: u64,
    /// Messages on a channel id no channel record defined (not counted by topic).
    pub orphan_messages: u64,
    /// MCAP header profile (`ros2`).
    pub profile: String,
    /// MCAP header library (`mcap-rust/…`).
    pub library: String,
    /// What was lost and why, for people; `None` for a complete, undamaged file.
    pub note: Option<String>,
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    known: Option<Channel>,
    /// Messages read on this channel (folded into [`Recording::counts`] at the end, so that
    /// the hot loop neither allocates nor compares topic strings).
    count: u64,
}

/// Where a streamed read hands its samples: batches in file order; `Break` stops the read.
pub type SampleSink<'a> = &'a mut dyn FnMut(Vec<ImuSample>) -> ControlFlow<()>;

struct State<'s> {
    rec: Recording,
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelInfo>,
    notes: Vec<String>,
    options: ReadOptions,
    /// With a sink, the samples go there (after each chunk) instead of into the recording.
    sink: Option<SampleSink<'s>>,
    /// The sink asked to stop.
    stop: bool,
    /// Samples handed to the sink so far.
    streamed: usize,
}

impl State<'_> {
    /// Hands the samples gathered so far to the sink, if there is one.
    fn drain_samples(&mut self) {
        if let Some(sink) = self.sink.as_mut() {
            if !self.rec.samples.is_empty() {
                let batch = std::mem::take(&mut self.rec.samples);
                self.streamed += batch.len();
                if sink(batch).is_break() {
                    self.stop = true;
                }
            }
        }
    }
}

/// Reads `path` from start to end; see the module docs.
///
/// Errors only for a file that is not MCAP, a pipeline topic with a foreign schema, or a
/// message that does not decode; truncation and damaged chunks are reported in
/// [`Recording::complete`] and [`Recording::note`], with everything before them returned.
pub fn read_recording(path: &Path) -> Result<Recording, ReadError> {
    read_recording_with(path, ReadOptions::default())
}

/// What [`read_recording_with`] decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Decode `/attitude/detail` into [`Recording::attitudes`]; when false they are only
    /// counted (a tool that recomputes them reads faster). Default true.
    pub attitudes: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self { attitudes: true }
    }
}

/// As [`read_recording`], decoding what `options` asks for.
pub fn read_recording_with(path: &Path, options: ReadOptions) -> Result<Recording, ReadError> {
    read(path, options, None)
}

/// As [`read_recording_with`], but streamed: the samples go to `sink`, in batches (about one
/// chunk each) in file order, as the file is read, and the returned [`Recording`] has none;
/// everything else in it is as [`read_recording_with`] gives. When `sink` returns `Break` the
/// read stops there (the recording then covers the file up to that point).
pub fn read_recording_streamed(
    path: &Path,
    options: ReadOptions,
    sink: SampleSink<'_>,
) -> Result<Recording, ReadError> {
    read(path, options, Some(sink))
}

fn read(
    path: &Path,
    options: ReadOptions,
    sink: Option<SampleSink<'_>>,
) -> Result<Recording, ReadError> {
    let io = |source| ReadError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let total_bytes = file.metadata().map_err(io)?.len();
    let mut st = State {
        rec: Recording {
            path: path.to_owned(),
            total_bytes,
            ..Recording::default()
        },
        schemas: BTreeMap::new(),
        channels: BTreeMap::new(),
        notes: Vec::new(),
        options,
        sink,
        stop: false,
        streamed: 0,
    };
    let mut magic = [0u8; 8];
    let mut got = 0;
    while got < magic.len() {
        match read_some(&mut file, &mut magic[got..]).map_err(io)? {
            0 => break,
            n => got += n,
        }
    }
    if got < magic.len() || magic != *mcap::MAGIC {
        let reason = if got == 0 {
            "it is empty".to_owned()
        } else if got < magic.len() && magic[..got] == mcap::MAGIC[..got] {
            format!("it is only {got} bytes long, a cut-off MCAP magic")
        } else {
            "it does not start with the MCAP magic".to_owned()
        };
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
            reason,
        });
    }
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    st.rec.recovered_bytes = magic.len() as u64;
    let limit = usize::try_from(total_bytes).unwrap_or(usize::MAX).max(64);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit),
    );
    let mut offset: u64 = mcap::MAGIC.len() as u64;
    let mut footer = false;
    let mut stopped: Option<McapError> = None;
    // Chunks are decompressed and decoded by worker threads while this thread reads on; their
    // results, and every other record, are applied strictly in file order, so the outcome is
    // that of a sequential read.
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, MAX_DECODE_THREADS);
    let known = RwLock::new(BTreeMap::new());
    let (job_tx, job_rx) = mpsc::sync_channel::<ChunkJob>(workers * 2);
    let job_rx = Mutex::new(job_rx);
    std::thread::scope(|scope| -> Result<(), ReadError> {
        let (done_tx, done_rx) = mpsc::channel::<(u64, ChunkResult)>();
        for _ in 0..workers {
            let (job_rx, done_tx, known) = (&job_rx, done_tx.clone(), &known);
            scope.spawn(move || {
                let mut decompressor = ChunkDecompressor::new();
                loop {
                    let job = match job_rx.lock() {
                        Ok(rx) => rx.recv(),
                        Err(_) => return,
                    };
                    let Ok(job) = job else { return };
                    let snapshot = known.read().map(|k| k.clone()).unwrap_or_default();
                    let mut result = decode_chunk_fast(&mut decompressor, &job.bytes, &snapshot)
                        .unwrap_or_else(|| decode_chunk(&job.bytes, job.offset, &snapshot));
                    result.spare = job.bytes;
                    if done_tx.send((job.index, result)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(done_tx);
        let mut order = Ordered {
            pending: VecDeque::new(),
            done: BTreeMap::new(),
            next_index: 0,
            done_rx,
            known: &known,
            spare: Vec::new(),
        };
        let outcome = (|| {
            while let Some(event) = reader.next_event() {
                match event {
                    Ok(LinearReadEvent::ReadRequest(need)) => {
                        let buf = reader.insert(need.clamp(1, READ_BLOCK));
                        let n = read_some(&mut file, buf).map_err(io)?;
                        reader.notify_read(n);
                    }
                    Ok(LinearReadEvent::Record { opcode, data }) => {
                        let len = data.len() as u64;
                        if opcode == op::FOOTER {
                            footer = true;
                        }
                        if opcode == op::CHUNK {
                            let index = order.next_index;
                            order.next_index += 1;
                            order.pending.push_back(Pending::Chunk(index));
                            // A full queue blocks here until a worker takes a job: the memory
                            // in flight stays bounded.
                            let job = ChunkJob {
                                index,
                                offset,
                                bytes: chunk_record(data, order.spare.pop().unwrap_or_default()),
                            };
                            if !order.hand_out(&job_tx, job, &mut st)? {
                                break;
                            }
                        } else if opcode != op::MESSAGE_INDEX {
                            // Message indexes are not needed for a linear read: not even parsed.
                            order.pending.push_back(Pending::Record {
                                opcode,
                                data: data.to_vec(),
                                offset,
                            });
                        }
                        order.apply_ready(&mut st, false)?;
                        offset += 1 + 8 + len;
                        st.rec.recovered_bytes = offset;
                        if st.stop {
                            break;
                        }
                    }
                    Err(e) => {
                        stopped = Some(e);
                        break;
                    }
                }
            }
            Ok(())
        })();
        drop(job_tx);
        outcome?;
        order.apply_ready(&mut st, true)?;
        st.drain_samples();
        Ok(())
    })?;
    match stopped {
        None if footer => {
            st.rec.complete = true;
            st.rec.recovered_bytes = offset + mcap::MAGIC.len() as u64;
        }
        None => st.notes.push("the file ends without a footer".to_owned()),
        Some(e) => {
            let what = describe_tail(&mut file, offset, total_bytes);
            match e {
                McapError::UnexpectedEof if offset == total_bytes => st.notes.push(
                    "the file ends after a complete record but without summary and footer: \
                     the recording was not closed (crash or kill?); no closed chunk was lost"
                        .to_owned(),
                ),
                McapError::UnexpectedEof
                | McapError::RecordTooLarge { .. }
                | McapError::ChunkTooLarge(_) => st.notes.push(format!(
                    "the file is truncated: it ends inside {what}; the recording was not closed \
                     (crash, kill or full disk?) and everything after byte {offset} is lost"
                )),
                other => st.notes.push(format!(
                    "reading stopped at byte {offset} ({what}): {other}; everything after it is lost"
                )),
            }
        }
    }
    if !st.rec.complete && st.notes.is_empty() {
        st.notes.push("the file is incomplete".to_owned());
    }
    if st.rec.complete && st.rec.recovered_bytes < total_bytes {
        st.notes.push(format!(
            "{} bytes after the end magic were ignored",
            total_bytes - st.rec.recovered_bytes
        ));
    }
    for info in st.channels.values().filter(|c| c.count > 0) {
        *st.rec.counts.entry(info.topic.clone()).or_insert(0) += info.count;
    }
    if !st.notes.is_empty() {
        let mut note = st.notes.join("; ");
        if !st.rec.complete {
            note.push_str(&format!(
                ". Recovered {} of {} bytes: {} chunk(s), {} samples, {} attitudes, {} health reports",
                st.rec.recovered_bytes,
                total_bytes,
                st.rec.chunks,
                st.rec.samples.len() + st.streamed,
                // Counted, not decoded, when the attitudes were not asked for.
                st.rec
                    .counts
                    .get(Channel::AttitudeDetail.topic())
                    .copied()
                    .unwrap_or(0),
                st.rec.health.len()
            ));
        }
        st.rec.note = Some(note);
    }
    Ok(st.rec)
}

/// The metadata records of `path` by name (a later record replaces an earlier one), found
/// without decompressing anything: a walk over the top-level records that skips every other
/// record by its length. It stops at the footer or where the file is cut off, and skips a
/// malformed metadata record, as [`read_recording`] does; metadata inside a chunk (which the
/// pipeline never writes) is not seen. For a tool that must know a recording's configuration
/// before it streams the samples ([`read_recording_streamed`]).
pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, BTreeMap<String, String>>, ReadError> {
    use std::os::unix::fs::FileExt;
    let io = |source| ReadError::Io {
        path: path.to_owned(),
        source,
    };
    let file = File::open(path).map_err(io)?;
    let total = file.metadata().map_err(io)?.len();
    let mut magic = [0u8; 8];
    if file.read_exact_at(&mut magic, 0).is_err() || magic != *mcap::MAGIC {
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
            reason: "it does not start with the MCAP magic".to_owned(),
        });
    }
    let mut metadata = BTreeMap::new();
    let mut offset = mcap::MAGIC.len() as u64;
    let mut head = [0u8; 9];
    while offset + 9 <= total && file.read_exact_at(&mut head, offset).is_ok() {
        let opcode = head[0];
        let mut len = [0u8; 8];
        len.copy_from_slice(&head[1..]);
        let len = u64::from_le_bytes(len);
        let Some(end) = (offset + 9).checked_add(len).filter(|&end| end <= total) else {
            break; // cut off here
        };
        if opcode == op::FOOTER {
            break;
        }
        if opcode == op::METADATA {
            let mut body = vec![
                0u8;
                usize::try_from(len)
                    .unwrap_or(usize::MAX)
                    .min(MAX_CHUNK_BYTES)
            ];
            if body.len() as u64 == len && file.read_exact_at(&mut body, offset + 9).is_ok() {
                if let Ok(Record::Metadata(m)) = parse_record_checked(op::METADATA, &body) {
                    metadata.insert(m.name, m.metadata);
                }
            }
        }
        offset = end;
    }
    Ok(metadata)
}

fn read_some(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match file.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            other => return other,
        }
    }
}

/// Names the record that starts at `offset` (for the note of a truncated file).
fn describe_tail(file: &mut File, offset: u64, total: u64) -> String {
    let mut head = [0u8; 9 + 16];
    let got = file
        .seek(SeekFrom::Start(offset))
        .and_then(|_| {
            let mut n = 0;
            while n < head.len() {
                match file.read(&mut head[n..])? {
                    0 => break,
                    k => n += k,
                }
            }
            Ok(n)
        })
        .unwrap_or(0);
    if got < 9 {
        return format!("a record header at byte {offset}");
    }
    let opcode = head[0];
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&head[1..9]);
    let len = u64::from_le_bytes(len_bytes);
    let have = total.saturating_sub(offset + 9);
    let kind = match opcode {
        op::CHUNK => "a chunk",
        op::MESSAGE_INDEX => "a message index",
        op::METADATA => "a metadata record",
        op::DATA_END | op::STATISTICS | op::SCHEMA | op::CHANNEL => "the summary",
        op::CHUNK_INDEX | op::METADATA_INDEX | op::SUMMARY_OFFSET => "the summary",
        op::FOOTER => "the footer",
        _ => "a record",
    };
    if len == u64::MAX {
        // The writer patches a chunk's length when it closes the chunk.
        return format!("{kind} at byte {offset} that was never closed ({have} bytes written)");
    }
    let mut s = format!(
        "{kind} (opcode 0x{opcode:02x}) at byte {offset}, {have} of its {len} bytes present"
    );
    if opcode == op::CHUNK && got >= 25 {
        let mut t = [0u8; 8];
        t.copy_from_slice(&head[9..17]);
        let start = u64::from_le_bytes(t);
        t.copy_from_slice(&head[17..25]);
        let end = u64::from_le_bytes(t);
        s.push_str(&format!(
            ", whose messages (log time {start}–{end} ns) are lost"
        ));
    }
    s
}

/// Threads decoding chunks at most.
const MAX_DECODE_THREADS: usize = 4;

/// A chunk for a worker: its whole record (opcode, length, body).
struct ChunkJob {
    index: u64,
    offset: u64,
    bytes: Vec<u8>,
}

/// What a worker made of one chunk, in the chunk's order.
#[derive(Default)]
struct ChunkResult {
    items: Vec<Item>,
    /// Why the rest of the chunk (or all of it) was skipped, if it was.
    damage: Option<String>,
    /// The job's buffer, handed back for the next chunk (no fresh allocation per chunk).
    spare: Vec<u8>,
}

/// One record of a chunk.
enum Item {
    Sample(u16, ImuSample),
    Attitude(u16, Attitude),
    Health(u16, Health),
    /// Messages on a channel this reader does not decode (only counted): channel, how many.
    Counted(u16, u64),
    /// A message on a channel the worker did not know yet: decoded when applied.
    Raw(u16, Vec<u8>),
    /// A message that did not decode.
    Bad(u16, CdrError),
    /// A schema, channel, metadata or other record inside the chunk.
    Record(u8, Vec<u8>),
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

struct Ordered<'a> {
    pending: VecDeque<Pending>,
    done: BTreeMap<u64, ChunkResult>,
    next_index: u64,
    done_rx: mpsc::Receiver<(u64, ChunkResult)>,
    known: &'a RwLock<BTreeMap<u16, Option<Channel>>>,
    /// Buffers of applied chunks, for the next jobs.
    spare: Vec<Vec<u8>>,
}

impl Ordered<'_> {
    /// Queues `job` for the workers. While the queue is full, applies the chunks the workers
    /// finish meanwhile (so their samples flow on instead of waiting for this thread to read
    /// the next record). False when the workers are gone.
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
    fn apply_ready(&mut self, st: &mut State, all: bool) -> Result<(), ReadError> {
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
                        apply_record(st, opcode, &data, offset, self.known)?;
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
                    let spare = apply_chunk(st, result, self.known)?;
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

fn apply_record(
    st: &mut State,
    opcode: u8,
    data: &[u8],
    offset: u64,
    known: &RwLock<BTreeMap<u16, Option<Channel>>>,
) -> Result<(), ReadError> {
    match parse_record_checked(opcode, data) {
        Ok(record) => process_record(st, record, known),
        Err(e) => {
            st.notes.push(format!(
                "a record (opcode 0x{opcode:02x}) at byte {offset} is malformed and was skipped: {e}"
            ));
            Ok(())
        }
    }
}

/// What a decoding thread does with a message of a channel.
#[derive(Clone, Copy)]
enum Decode {
    /// The channel was not defined when the chunk was handed out: decoded when applied.
    Unknown,
    /// Only counted.
    Count,
    Sample,
    Attitude,
    Health,
}

/// [`decode_chunk`]'s fast path (see [`crate::chunk`]): the same items, with the messages of
/// channels only counted gathered into one count per channel between the chunk's other records.
/// `None` when the chunk is not one the fast path accepts: [`decode_chunk`] then decodes it.
fn decode_chunk_fast(
    decompressor: &mut ChunkDecompressor,
    bytes: &[u8],
    known: &BTreeMap<u16, Option<Channel>>,
) -> Option<ChunkResult> {
    let records = decompressor.records(bytes, MAX_CHUNK_BYTES)?;
    let table_len = known
        .keys()
        .next_back()
        .map_or(0, |&id| usize::from(id) + 1);
    let mut table = vec![Decode::Unknown; table_len];
    for (&id, channel) in known {
        table[usize::from(id)] = match channel {
            Some(Channel::ImuSample) => Decode::Sample,
            Some(Channel::AttitudeDetail) => Decode::Attitude,
            Some(Channel::Diagnostics) => Decode::Health,
            _ => Decode::Count,
        };
    }
    let mut out = ChunkResult::default();
    // A pipeline recording has six or seven messages per sample, one of them decoded.
    out.items.reserve(records.len() / 4 + 8);
    // Messages counted since the last other record, per channel id.
    let mut counts: Vec<u64> = vec![0; table_len];
    let flush_counts = |counts: &mut Vec<u64>, items: &mut Vec<Item>| {
        for (id, n) in counts.iter_mut().enumerate() {
            if *n > 0 {
                // `id` indexes a table built from u16 ids.
                items.push(Item::Counted(id as u16, *n));
                *n = 0;
            }
        }
    };
    for record in records {
        match record {
            ChunkRecord::Message {
                channel_id: id,
                data,
            } => {
                let how = table
                    .get(usize::from(id))
                    .copied()
                    .unwrap_or(Decode::Unknown);
                let item = match how {
                    Decode::Count => {
                        counts[usize::from(id)] += 1;
                        continue;
                    }
                    Decode::Unknown => Item::Raw(id, data.to_vec()),
                    Decode::Sample => match cdr::decode_imu_sample(data) {
                        Ok(s) => Item::Sample(id, s),
                        Err(e) => Item::Bad(id, e),
                    },
                    Decode::Attitude => match cdr::decode_attitude_detail(data) {
                        Ok(a) => Item::Attitude(id, a),
                        Err(e) => Item::Bad(id, e),
                    },
                    Decode::Health => match cdr::decode_health(data) {
                        Ok(h) => Item::Health(id, h),
                        Err(e) => Item::Bad(id, e),
                    },
                };
                out.items.push(item);
            }
            ChunkRecord::Other { opcode, body } => {
                flush_counts(&mut counts, &mut out.items);
                out.items.push(Item::Record(opcode, body.to_vec()));
            }
        }
    }
    flush_counts(&mut counts, &mut out.items);
    Some(out)
}

/// Decodes one chunk (a worker's job): checks its CRC before yielding any of its records,
/// bounds every length by [`MAX_CHUNK_BYTES`], and decodes the messages of the channels in
/// `known` (the channels defined before this chunk).
fn decode_chunk(bytes: &[u8], offset: u64, known: &BTreeMap<u16, Option<Channel>>) -> ChunkResult {
    let mut out = ChunkResult::default();
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_CHUNK_BYTES),
    );
    let mut fed = false;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(_)) => {
                if fed {
                    reader.notify_read(0);
                } else {
                    reader.insert(bytes.len()).copy_from_slice(bytes);
                    reader.notify_read(bytes.len());
                    fed = true;
                }
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                if opcode != op::MESSAGE {
                    out.items.push(Item::Record(opcode, data.to_vec()));
                    continue;
                }
                match mcap::parse_record(opcode, data) {
                    Ok(Record::Message { header, data }) => {
                        let id = header.channel_id;
                        out.items.push(match known.get(&id) {
                            None => Item::Raw(id, data.into_owned()),
                            Some(Some(Channel::ImuSample)) => match cdr::decode_imu_sample(&data) {
                                Ok(s) => Item::Sample(id, s),
                                Err(e) => Item::Bad(id, e),
                            },
                            Some(Some(Channel::AttitudeDetail)) => {
                                match cdr::decode_attitude_detail(&data) {
                                    Ok(a) => Item::Attitude(id, a),
                                    Err(e) => Item::Bad(id, e),
                                }
                            }
                            Some(Some(Channel::Diagnostics)) => match cdr::decode_health(&data) {
                                Ok(h) => Item::Health(id, h),
                                Err(e) => Item::Bad(id, e),
                            },
                            Some(_) => Item::Counted(id, 1),
                        });
                    }
                    Ok(_) => {}
                    Err(e) => {
                        out.damage = Some(format!(
                            "the chunk at byte {offset} holds a malformed record (rest of chunk skipped): {e}"
                        ));
                        return out;
                    }
                }
            }
            Err(e) => {
                out.damage = Some(format!(
                    "the chunk at byte {offset} is damaged and was skipped: {e}"
                ));
                return out;
            }
        }
    }
    out
}

/// Applies a decoded chunk to the recording, in order; gives back the chunk's buffer.
fn apply_chunk(
    st: &mut State,
    result: ChunkResult,
    known: &RwLock<BTreeMap<u16, Option<Channel>>>,
) -> Result<Vec<u8>, ReadError> {
    st.rec.samples.reserve(result.items.len());
    for item in result.items {
        let id = match &item {
            Item::Sample(id, _)
            | Item::Attitude(id, _)
            | Item::Health(id, _)
            | Item::Bad(id, _) => *id,
            Item::Counted(id, n) => {
                match st.channels.get_mut(id) {
                    Some(info) => info.count += n,
                    None => st.rec.orphan_messages += n,
                }
                continue;
            }
            Item::Raw(id, data) => {
                let header = mcap::records::MessageHeader {
                    channel_id: *id,
                    sequence: 0,
                    log_time: 0,
                    publish_time: 0,
                };
                let data = std::borrow::Cow::Borrowed(data.as_slice());
                process_record(st, Record::Message { header, data }, known)?;
                continue;
            }
            Item::Record(opcode, data) => {
                match parse_record_checked(*opcode, data) {
                    Ok(record) => process_record(st, record, known)?,
                    Err(e) => {
                        st.rec.damaged_chunks += 1;
                        st.notes.push(format!(
                            "a chunk holds a malformed record (rest of chunk skipped): {e}"
                        ));
                        return Ok(result.spare);
                    }
                }
                continue;
            }
        };
        let Some(info) = st.channels.get_mut(&id) else {
            st.rec.orphan_messages += 1;
            continue;
        };
        let index = info.count;
        info.count += 1;
        match item {
            Item::Sample(_, s) => st.rec.samples.push(s),
            Item::Attitude(_, a) => st.rec.attitudes.push(a),
            Item::Health(_, h) => st.rec.health.push(h),
            Item::Bad(_, source) => {
                return Err(ReadError::Decode {
                    path: st.rec.path.clone(),
                    topic: info.topic.clone(),
                    index,
                    source,
                })
            }
            _ => {}
        }
    }
    match result.damage {
        Some(note) => {
            st.rec.damaged_chunks += 1;
            st.notes.push(note);
        }
        None => st.rec.chunks += 1,
    }
    Ok(result.spare)
}

fn process_record(
    st: &mut State,
    record: Record<'_>,
    known: &RwLock<BTreeMap<u16, Option<Channel>>>,
) -> Result<(), ReadError> {
    match record {
        Record::Header(h) => {
            st.rec.profile = h.profile;
            st.rec.library = h.library;
        }
        Record::Schema { header, .. } => {
            st.schemas.insert(header.id, header.name);
        }
        Record::Channel(c) => {
            let known_channel = Channel::from_topic(&c.topic);
            if let Some(channel) = known_channel {
                let expected = channel.schema().name();
                let schema = st
                    .schemas
                    .get(&c.schema_id)
                    .cloned()
                    .unwrap_or_else(|| format!("<no schema record with id {}>", c.schema_id));
                if schema != expected || c.message_encoding != MESSAGE_ENCODING {
                    return Err(ReadError::UnknownSchema {
                        path: st.rec.path.clone(),
                        topic: c.topic,
                        schema,
                        encoding: c.message_encoding,
                        expected,
                    });
                }
            }
            // What the decoding threads decode: not the attitudes when they are not wanted.
            let decoded =
                known_channel.filter(|ch| st.options.attitudes || *ch != Channel::AttitudeDetail);
            if let Ok(mut k) = known.write() {
                k.insert(c.id, decoded);
            }
            let count = st.channels.get(&c.id).map_or(0, |old| old.count);
            st.channels.insert(
                c.id,
                ChannelInfo {
                    topic: c.topic,
                    known: known_channel,
                    count,
                },
            );
        }
        Record::Message { header, data } => {
            let Some(info) = st.channels.get_mut(&header.channel_id) else {
                st.rec.orphan_messages += 1;
                return Ok(());
            };
            let index = info.count;
            info.count += 1;
            let info = &*info;
            let decode_err = |source| ReadError::Decode {
                path: st.rec.path.clone(),
                topic: info.topic.clone(),
                index,
                source,
            };
            match info.known {
                Some(Channel::ImuSample) => {
                    let s = cdr::decode_imu_sample(&data).map_err(decode_err)?;
                    st.rec.samples.push(s);
                }
                Some(Channel::AttitudeDetail) if st.options.attitudes => {
                    let a = cdr::decode_attitude_detail(&data).map_err(decode_err)?;
                    st.rec.attitudes.push(a);
                }
                Some(Channel::Diagnostics) => {
                    let h = cdr::decode_health(&data).map_err(decode_err)?;
                    st.rec.health.push(h);
                }
                _ => {}
            }
        }
        Record::Metadata(m) => {
            st.rec.metadata.insert(m.name, m.metadata);
        }
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_is_not_mcap_and_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("junk.bin");
        std::fs::write(&path, b"this is certainly not an mcap file").unwrap();
        let err = read_recording(&path).unwrap_err();
        assert!(matches!(err, ReadError::NotMcap { .. }), "{err}");
        assert!(err.to_string().contains("junk.bin"), "{err}");
        std::fs::write(&path, b"").unwrap();
        assert!(matches!(
            read_recording(&path),
            Err(ReadError::NotMcap { .. })
        ));
    }

    #[test]
    fn attitudes_not_asked_for_are_counted_but_not_decoded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mcap");
        let samples: Vec<ImuSample> = (0..50)
            .map(|seq| ImuSample {
                seq,
                ..ImuSample::default()
            })
            .collect();
        let attitudes: Vec<Attitude> = (0..50)
            .map(|seq| Attitude {
                seq,
                ..Attitude::default()
            })
            .collect();
        let options = crate::RecorderOptions {
            sync_each_chunk: false,
            chunk_size_bytes: 2048, // many chunks, decoded by several threads
            ..crate::RecorderOptions::default()
        };
        crate::write_session(&path, &options, &[], &samples, &attitudes).unwrap();
        let all = read_recording(&path).unwrap();
        assert_eq!((all.samples, all.attitudes), (samples.clone(), attitudes));
        assert!(all.chunks > 5, "{}", all.chunks);
        let lean = read_recording_with(&path, ReadOptions { attitudes: false }).unwrap();
        assert_eq!(lean.samples, samples);
        assert!(lean.attitudes.is_empty());
        assert_eq!(lean.counts["/attitude/detail"], 50);
        assert_eq!(lean.counts, all.counts);
    }

    #[test]
    fn a_streamed_read_hands_over_the_samples_of_a_full_read_and_stops_when_asked() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        let samples: Vec<ImuSample> = (0..300)
            .map(|seq| ImuSample {
                seq,
                t_device_ns: seq * 1_000_000,
                ..ImuSample::default()
            })
            .collect();
        let options = crate::RecorderOptions {
            sync_each_chunk: false,
            chunk_size_bytes: 4096,
            ..crate::RecorderOptions::default()
        };
        let meta = [("m", [("k".to_owned(), "v".to_owned())].into())];
        crate::write_session(&path, &options, &meta, &samples, &[]).unwrap();
        // Cut inside the last third: a truncated recording.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        for p in [&path, &cut] {
            let full = read_recording_with(p, ReadOptions { attitudes: false }).unwrap();
            let mut got = Vec::new();
            let mut batches = 0;
            let streamed = read_recording_streamed(p, ReadOptions { attitudes: false }, &mut |b| {
                batches += 1;
                got.extend(b);
                ControlFlow::Continue(())
            })
            .unwrap();
            assert_eq!(got, full.samples);
            assert!(batches > 3, "{batches}");
            assert_eq!(
                Recording {
                    samples: full.samples.clone(),
                    ..streamed
                },
                full
            );
            assert_eq!(read_metadata(p).unwrap(), full.metadata);
        }
        // Break after the first batch: the read stops, early.
        let mut got = 0;
        let early = read_recording_streamed(&path, ReadOptions::default(), &mut |b| {
            got += b.len();
            ControlFlow::Break(())
        })
        .unwrap();
        assert!(
            got > 0 && got < samples.len() && early.chunks < 10,
            "{got} {}",
            early.chunks
        );
    }

    #[test]
    fn a_missing_file_is_an_io_error_naming_it() {
        let err = read_recording(Path::new("/nonexistent/x.mcap")).unwrap_err();
        assert!(matches!(err, ReadError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/x.mcap"));
    }
}

/// `mcap::parse_record`, after checking that every length prefix inside the record fits in
/// it. The mcap crate reserves a string's or map's stated length before reading it, so a
/// damaged prefix (up to 4 GiB) would make it allocate that much: on a small companion
/// computer, an abort on a bad file. Found by the `read_mcap` fuzz target.
fn parse_record_checked(opcode: u8, data: &[u8]) -> Result<Record<'_>, String> {
    check_length_prefixes(opcode, data)?;
    mcap::parse_record(opcode, data).map_err(|e| e.to_string())
}

/// The length-prefixed fields of each record type (MCAP spec), checked against what is left.
fn check_length_prefixes(opcode: u8, data: &[u8]) -> Result<(), String> {
    let mut fields = Prefixes { rest: data };
    let ok = match opcode {
        op::HEADER => fields.string() && fields.string(),
        op::SCHEMA => fields.skip(2) && fields.string() && fields.string() && fields.bytes32(),
        op::CHANNEL => fields.skip(4) && fields.string() && fields.string() && fields.string_map(),
        op::CHUNK => fields.skip(28) && fields.string() && fields.bytes64(),
        op::MESSAGE_INDEX => fields.skip(2) && fields.bytes32(),
        op::CHUNK_INDEX => fields.skip(32) && fields.bytes32() && fields.skip(8) && fields.string(),
        op::ATTACHMENT => fields.skip(16) && fields.string() && fields.string() && fields.bytes64(),
        op::ATTACHMENT_INDEX => fields.skip(40) && fields.string() && fields.string(),
        op::STATISTICS => fields.skip(42) && fields.bytes32(),
        op::METADATA => fields.string() && fields.string_map(),
        op::METADATA_INDEX => fields.skip(16) && fields.string(),
        _ => true,
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "a length inside the record (opcode 0x{opcode:02x}, {} bytes) runs past its end",
            data.len()
        ))
    }
}

/// A cursor over a record's fields that only checks lengths.
struct Prefixes<'a> {
    rest: &'a [u8],
}

impl Prefixes<'_> {
    fn skip(&mut self, n: usize) -> bool {
        match self.rest.get(n..) {
            Some(rest) => {
                self.rest = rest;
                true
            }
            None => false,
        }
    }

    fn prefixed(&mut self, width: usize) -> Option<&[u8]> {
        let (len, rest) = (self.rest.get(..width)?, self.rest.get(width..)?);
        let mut le = [0u8; 8];
        le[..width].copy_from_slice(len);
        let len = usize::try_from(u64::from_le_bytes(le)).ok()?;
        let (body, rest) = (rest.get(..len)?, rest.get(len..)?);
        self.rest = rest;
        Some(body)
    }

    fn string(&mut self) -> bool {
        self.prefixed(4).is_some()
    }

    fn bytes32(&mut self) -> bool {
        self.prefixed(4).is_some()
    }

    fn bytes64(&mut self) -> bool {
        self.prefixed(8).is_some()
    }

    /// A map<string, string>: its byte length, then key and value strings that tile it.
    fn string_map(&mut self) -> bool {
        let Some(body) = self.prefixed(4) else {
            return false;
        };
        let mut entries = Prefixes { rest: body };
        while !entries.rest.is_empty() {
            if !(entries.string() && entries.string()) {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod length_prefix_tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut out = (s.len() as u32).to_le_bytes().to_vec();
        out.extend_from_slice(s.as_bytes());
        out
    }

    fn metadata_record(name: &str, entries: &[(&str, &str)]) -> Vec<u8> {
        let mut map = Vec::new();
        for (k, v) in entries {
            map.extend(string(k));
            map.extend(string(v));
        }
        let mut out = string(name);
        out.extend((map.len() as u32).to_le_bytes());
        out.extend(map);
        out
    }

    #[test]
    fn a_well_formed_record_parses_as_before() {
        let data = metadata_record("session", &[("prefix", "quad"), ("flow", "live")]);
        match parse_record_checked(op::METADATA, &data) {
            Ok(Record::Metadata(m)) => {
                assert_eq!(m.name, "session");
                assert_eq!(m.metadata["prefix"], "quad");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_length_past_the_end_is_refused_before_anything_is_allocated() {
        let mut data = metadata_record("session", &[("prefix", "quad")]);
        // The first string of the map claims 2.8 GB, as the fuzzer's case did.
        let at = 4 + "session".len() + 4;
        data[at..at + 4].copy_from_slice(&2_808_345_826u32.to_le_bytes());
        let err = parse_record_checked(op::METADATA, &data).unwrap_err();
        assert!(err.contains("runs past its end"), "{err}");
        // Every cut of a good record is refused or parsed, never more.
        let good = metadata_record("m", &[("a", "b")]);
        for n in 0..good.len() {
            let _ = parse_record_checked(op::METADATA, &good[..n]);
        }
    }

    #[test]
    fn the_writer_s_own_summary_records_pass_the_check() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut rec =
            crate::writer::Recorder::create(&path, &crate::writer::RecorderOptions::default())
                .unwrap();
        rec.write_imu(&shared::ImuSample::default(), 1).unwrap();
        rec.write_metadata("session", [("k".to_owned(), "v".to_owned())].into())
            .unwrap();
        rec.finish().unwrap();
        let r = read_recording(&path).unwrap();
        assert!(r.complete, "{:?}", r.note);
        assert!(r.note.is_none(), "{:?}", r.note);
        assert_eq!(r.metadata["session"]["k"], "v");
    }
}
