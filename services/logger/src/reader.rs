//! Reading a recording back, linearly, so that a truncated file (a killed logger, a full disk)
//! still yields every complete chunk.
//!
//! `mcap::Summary::read` fails on a file without a footer, and Python's `make_reader` yields
//! nothing from one; this reader walks the records from the start instead, decodes every chunk
//! whose bytes are all there and whose CRC holds, and says what was lost.
//!
//! ```
//! use logger::reader::read_recording;
//! use logger::writer::{Recorder, RecorderOptions};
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
use crate::schemas::MESSAGE_ENCODING;
use crate::writer::Channel;
use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;
use shared::{Attitude, Health, ImuSample};
use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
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

struct State {
    rec: Recording,
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelInfo>,
    notes: Vec<String>,
    options: ReadOptions,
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
    let (job_tx, job_rx) = mpsc::sync_channel::<ChunkJob>(workers);
    let job_rx = Mutex::new(job_rx);
    std::thread::scope(|scope| -> Result<(), ReadError> {
        let (done_tx, done_rx) = mpsc::channel::<(u64, ChunkResult)>();
        for _ in 0..workers {
            let (job_rx, done_tx, known) = (&job_rx, done_tx.clone(), &known);
            scope.spawn(move || loop {
                let job = match job_rx.lock() {
                    Ok(rx) => rx.recv(),
                    Err(_) => return,
                };
                let Ok(job) = job else { return };
                let snapshot = known.read().map(|k| k.clone()).unwrap_or_default();
                let result = decode_chunk(&job.bytes, job.offset, &snapshot);
                if done_tx.send((job.index, result)).is_err() {
                    return;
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
                                bytes: chunk_record(data),
                            };
                            if job_tx.send(job).is_err() {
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
        order.apply_ready(&mut st, true)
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
                st.rec.samples.len(),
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
}

/// One record of a chunk.
enum Item {
    Sample(u16, ImuSample),
    Attitude(u16, Attitude),
    Health(u16, Health),
    /// A message on a channel this reader does not decode (only counted).
    Counted(u16),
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
}

impl Ordered<'_> {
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
                        None if all => match self.done_rx.recv() {
                            Ok((i, r)) => {
                                self.done.insert(i, r);
                                continue;
                            }
                            // Every worker is gone: nothing more will come.
                            Err(_) => ChunkResult {
                                items: Vec::new(),
                                damage: Some("a decoding thread failed".to_owned()),
                            },
                        },
                        None => return Ok(()),
                    };
                    self.pending.pop_front();
                    apply_chunk(st, result, self.known)?;
                }
            }
        }
        Ok(())
    }
}

/// The whole chunk record (opcode, length, body), as the chunk reader wants it.
fn chunk_record(body: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(9 + body.len());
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
    match mcap::parse_record(opcode, data) {
        Ok(record) => process_record(st, record, known),
        Err(e) => {
            st.notes.push(format!(
                "a record (opcode 0x{opcode:02x}) at byte {offset} is malformed and was skipped: {e}"
            ));
            Ok(())
        }
    }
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
                            Some(_) => Item::Counted(id),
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

/// Applies a decoded chunk to the recording, in order.
fn apply_chunk(
    st: &mut State,
    result: ChunkResult,
    known: &RwLock<BTreeMap<u16, Option<Channel>>>,
) -> Result<(), ReadError> {
    for item in result.items {
        let id = match &item {
            Item::Sample(id, _)
            | Item::Attitude(id, _)
            | Item::Health(id, _)
            | Item::Counted(id)
            | Item::Bad(id, _) => *id,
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
                match mcap::parse_record(*opcode, data) {
                    Ok(record) => process_record(st, record, known)?,
                    Err(e) => {
                        st.rec.damaged_chunks += 1;
                        st.notes.push(format!(
                            "a chunk holds a malformed record (rest of chunk skipped): {e}"
                        ));
                        return Ok(());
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
    Ok(())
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
    fn a_missing_file_is_an_io_error_naming_it() {
        let err = read_recording(Path::new("/nonexistent/x.mcap")).unwrap_err();
        assert!(matches!(err, ReadError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/x.mcap"));
    }
}
