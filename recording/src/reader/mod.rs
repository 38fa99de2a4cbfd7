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
//! assert_eq!(r.counts["/imu/sample"], 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The parts, by job: the read loop (here), `pool` (the threads that decode chunks while
//! the loop reads on, and the in-order reassembly of their results), `decode` (the two chunk
//! decoders and the one channel → CDR dispatch), `chunk` (the fast walk through a chunk),
//! `apply` (what each record does to the [`Recording`]), `ending` (how a read ends, for
//! people), `metadata` ([`read_metadata`]: the metadata without the messages) and
//! `length_prefix` (the guard on length prefixes before the `mcap` crate parses a record).

mod apply;
mod chunk;
mod decode;
mod ending;
mod length_prefix;
mod metadata;
mod pool;

pub use metadata::read_metadata;

use crate::cdr::CdrError;
use apply::State;
use decode::Decoders;
use ending::Walk;
use mcap::records::op;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use shared::{Attitude, Health, ImuSample};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::RwLock;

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
    /// Every attitude, in file order: one per `/attitude/estimate` or `/attitude/detail`
    /// (the detail where both were recorded; [`crate::estimate`] says what an attitude known
    /// only by its estimate holds).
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
    /// Every damaged or skipped part of the file, with its byte offset and what was lost: a
    /// chunk whose CRC or compression fails, a malformed record, a read that stopped before
    /// the end of a file that was closed (its end magic is there). A file merely cut off (a
    /// killed logger) has no entry here: that is in [`Recording::complete`] and the note.
    pub damage: Vec<Damage>,
}

impl Recording {
    /// How many attitudes the file holds (read or only counted): its estimates, or, in a file
    /// without estimates (written before they existed, or with explicit topics), its details.
    pub fn attitude_count(&self) -> u64 {
        let count = |c: crate::Channel| self.counts.get(c.topic()).copied().unwrap_or(0);
        count(crate::Channel::AttitudeEstimate).max(count(crate::Channel::AttitudeDetail))
    }
}

/// One damaged or skipped part of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The file.
    pub path: PathBuf,
    /// Where the damaged record starts, bytes from the start of the file.
    pub offset: u64,
    /// What is wrong and what was lost, for people.
    pub what: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: damaged at byte {}: {}",
            self.path.display(),
            self.offset,
            self.what
        )
    }
}

/// The messages of about one chunk, each kind in file order, as a streamed read hands them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// Samples of `/imu/sample`.
    pub samples: Vec<ImuSample>,
    /// Attitudes of `/attitude/detail` (none when [`ReadOptions::attitudes`] is off).
    pub attitudes: Vec<Attitude>,
    /// Health reports of `/diagnostics`.
    pub health: Vec<Health>,
}

impl Batch {
    /// Whether it holds no message.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty() && self.attitudes.is_empty() && self.health.is_empty()
    }
}

/// Where a visiting read hands its messages: a batch per chunk, in file order; `Break` stops
/// the read.
pub type BatchSink<'a> = &'a mut dyn FnMut(Batch) -> ControlFlow<()>;

/// Where a streamed read hands its samples: batches in file order; `Break` stops the read.
pub type SampleSink<'a> = &'a mut dyn FnMut(Vec<ImuSample>) -> ControlFlow<()>;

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
    let (mut attitudes, mut health) = (Vec::new(), Vec::new());
    let mut rec = read(
        path,
        options,
        Some(&mut |batch: Batch| {
            attitudes.extend(batch.attitudes);
            health.extend(batch.health);
            if batch.samples.is_empty() {
                ControlFlow::Continue(())
            } else {
                sink(batch.samples)
            }
        }),
    )?;
    rec.attitudes = attitudes;
    rec.health = health;
    Ok(rec)
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> ReadError + '_ {
    move |source| ReadError::Io {
        path: path.to_owned(),
        source,
    }
}

/// The streaming read every tool builds on: every message of the file goes to `sink`, a
/// [`Batch`] per chunk, in file order, as the file is read, so memory stays bounded however
/// long the recording. The returned [`Recording`] holds no samples, attitudes or health
/// reports, only what describes the file (metadata, counts, completeness, damage). When
/// `sink` returns `Break` the read stops there.
pub fn read_recording_visit(
    path: &Path,
    options: ReadOptions,
    sink: BatchSink<'_>,
) -> Result<Recording, ReadError> {
    read(path, options, Some(sink))
}

fn read(
    path: &Path,
    options: ReadOptions,
    sink: Option<BatchSink<'_>>,
) -> Result<Recording, ReadError> {
    let mut file = crate::input::open_input(path).map_err(io_error(path))?;
    let total_bytes = file.metadata().map_err(io_error(path))?.len();
    check_magic(&mut file, path)?;
    let rec = Recording {
        path: path.to_owned(),
        total_bytes,
        recovered_bytes: mcap::MAGIC.len() as u64,
        ..Recording::default()
    };
    let mut st = State::new(rec, options, sink);
    let known = RwLock::new(Decoders::new());
    let walk = pool::with_decoders(&known, &mut st, |order, st| {
        read_records(&mut file, order, st)
    })?;
    ending::conclude(&mut st, &mut file, walk);
    Ok(st.rec)
}

/// Refuses a file that does not start with the MCAP magic, saying what it is instead; leaves
/// `file` at its start.
fn check_magic(file: &mut File, path: &Path) -> Result<(), ReadError> {
    let io = io_error(path);
    let mut magic = [0u8; 8];
    let mut got = 0;
    while got < magic.len() {
        match read_some(file, &mut magic[got..]).map_err(&io)? {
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
    Ok(())
}

/// The read loop: walks the file's records with the `mcap` crate's linear reader, hands each
/// chunk to the decoding threads and queues every other record (but message indexes, which
/// a linear read does not need) to be applied in its turn, until the footer, the end of what
/// is there, or the sink's stop.
fn read_records(
    file: &mut File,
    order: &mut pool::Ordered,
    st: &mut State,
) -> Result<Walk, ReadError> {
    let limit = usize::try_from(st.rec.total_bytes)
        .unwrap_or(usize::MAX)
        .max(64);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit),
    );
    let mut walk = Walk {
        offset: mcap::MAGIC.len() as u64,
        footer: false,
        stopped: None,
    };
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let buf = reader.insert(need.clamp(1, READ_BLOCK));
                let n = read_some(file, buf).map_err(io_error(&st.rec.path))?;
                reader.notify_read(n);
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                let len = data.len() as u64;
                match opcode {
                    op::CHUNK => {
                        if !order.push_chunk(data, walk.offset, st)? {
                            break;
                        }
                    }
                    // Message indexes are not needed for a linear read: not even parsed.
                    op::MESSAGE_INDEX => {}
                    _ => {
                        walk.footer |= opcode == op::FOOTER;
                        order.push_record(opcode, data, walk.offset);
                    }
                }
                order.apply_ready(st, false)?;
                walk.offset += 1 + 8 + len;
                st.rec.recovered_bytes = walk.offset;
                if st.stop {
                    break;
                }
            }
            Err(e) => {
                walk.stopped = Some(e);
                break;
            }
        }
    }
    Ok(walk)
}

fn read_some(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match file.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            other => return other,
        }
    }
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
            plan: crate::ChannelPlan::everything(),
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
