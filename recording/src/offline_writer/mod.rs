//! The MCAP writer of offline tools (`attitude fuse … -o out.mcap`, `import`): the records of
//! [`crate::writer::write_session`], written faster than the `mcap` crate's writer can.
//!
//! Each message record goes into the open chunk's buffer as two copies (its 31-byte header
//! from the stack, then its CDR data), with its message index entry kept per channel; a closed
//! chunk goes to a pool of worker threads (one per core) that compress it with zstd in one
//! call, compute its CRCs and build its message index records, while this thread encodes and
//! fills the next one. Finished chunks are written in order, each followed by its
//! message index records; at the end the data end, the summary (schemas, channels,
//! statistics, chunk and metadata indexes, summary offsets) and the footer, as
//! <https://mcap.dev/spec> lays them out.
//!
//! It writes what the [`Recorder`](crate::Recorder) writes for the same calls: the same
//! schemas and channels (with the same ids) in a first chunk of their own, metadata records
//! between chunks, chunks closed at the same messages (by log time or size, as
//! [`RecorderOptions`] says) holding the same records byte for byte, the same message indexes,
//! statistics and summary groups. Only the compressed bytes (and so the file offsets) differ:
//! one zstd frame per chunk, with its content size, instead of a stream. The live logger keeps
//! the `mcap` crate's writer.
//!
//! A file not [`finish`](OfflineWriter::finish)ed has no summary (readers that scan records,
//! ours included, still read its written chunks).

mod compress;
mod records;

pub use compress::CompressError;

use crate::schemas::{Schema, MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::writer::{Channel, MessageSink, RecorderOptions, RecorderStats, WriteError};
use compress::{CompressorPool, FinishedChunk, OpenChunk};
use mcap::records::op;
use records::{put_bytes, put_string_map, put_u16, put_u16_u64_map, put_u32, put_u64, record};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The `library` of the MCAP header.
const LIBRARY: &str = concat!("attitude-logger/", env!("CARGO_PKG_VERSION"));
/// The MCAP profile, as the live logger writes it.
const PROFILE: &str = "ros2";

/// The file being written, with its position and the running CRC of what was written.
struct Output {
    file: BufWriter<File>,
    position: u64,
    crc: crc32fast::Hasher,
}

impl Output {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.crc.update(bytes);
        self.write_unhashed(bytes)
    }

    /// Writes bytes whose CRC the caller adds to [`Output::crc`] itself.
    fn write_unhashed(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.file.write_all(bytes)?;
        self.position += bytes.len() as u64;
        Ok(())
    }
}

/// Writes one MCAP recording offline, compressing its chunks on worker threads.
pub struct OfflineWriter {
    path: PathBuf,
    options: RecorderOptions,
    /// `None` once finished.
    out: Option<Output>,
    pool: CompressorPool,
    open: OpenChunk,
    spare_chunks: Vec<OpenChunk>,
    /// Log time of the open chunk's first message (`None`: the chunk has no messages).
    chunk_start_ns: Option<u64>,
    /// Schema records and channel records, as the summary repeats them.
    schema_records: Vec<u8>,
    channel_records: Vec<u8>,
    schema_count: u16,
    /// The summary's chunk index and metadata index records, in file order.
    chunk_indexes: Vec<u8>,
    metadata_indexes: Vec<u8>,
    /// Messages per channel, by [`Channel::ALL`] position.
    message_counts: [u64; Channel::ALL.len()],
    /// MCAP channel id per channel, by [`Channel::ALL`] position (0: not in the plan).
    ids: [u16; Channel::ALL.len()],
    plan: crate::writer::PlanState,
    /// Earliest and latest log time of all messages.
    bounds: Option<(u64, u64)>,
    stats: RecorderStats,
}

impl std::fmt::Debug for OfflineWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OfflineWriter")
            .field("path", &self.path)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl OfflineWriter {
    /// Creates (or, with `overwrite`, truncates) `path`, writes the MCAP header and hands the
    /// chunk of every schema and channel to the compressors.
    /// Stamps the standard ROS messages with the samples' measurement time on the realtime
    /// clock, given how it stood to the monotonic one on the recording host (the imu-reader's
    /// session metadata `realtime_minus_monotonic_ns`); `None` (the default): device time.
    pub fn set_realtime_minus_monotonic_ns(&mut self, offset_ns: Option<i64>) {
        self.plan.realtime_minus_monotonic_ns = offset_ns;
    }

    pub fn create(path: &Path, options: &RecorderOptions) -> Result<Self, WriteError> {
        let file = crate::writer::create_output(path, options.overwrite)?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let level = i32::try_from(options.compression_level).unwrap_or(i32::MAX);
        let pool = CompressorPool::new(threads, level).map_err(|source| WriteError::Compress {
            path: path.to_owned(),
            source,
        })?;
        let mut w = Self {
            path: path.to_owned(),
            options: options.clone(),
            out: Some(Output {
                file: BufWriter::with_capacity(256 * 1024, file),
                position: 0,
                crc: crc32fast::Hasher::new(),
            }),
            pool,
            open: OpenChunk::default(),
            spare_chunks: Vec::new(),
            chunk_start_ns: None,
            schema_records: Vec::new(),
            channel_records: Vec::new(),
            schema_count: 0,
            chunk_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            message_counts: [0; Channel::ALL.len()],
            ids: [0; Channel::ALL.len()],
            plan: crate::writer::PlanState::new(&options.plan),
            bounds: None,
            stats: RecorderStats::default(),
        };
        let mut start = mcap::MAGIC.to_vec();
        record(&mut start, op::HEADER, |out| {
            put_bytes(out, PROFILE.as_bytes())?;
            put_bytes(out, LIBRARY.as_bytes())
        })
        .map_err(|_| w.too_long("the header"))?;
        w.write(&start, "write the header of")?;
        w.register_channels()?;
        Ok(w)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Schemas (each once, numbered from 1 in order of first use) and the plan's channels
    /// (numbered from 1 in order, as the `mcap` crate's writer numbers them), interleaved as
    /// that writer puts them in the first chunk.
    fn register_channels(&mut self) -> Result<(), WriteError> {
        let mut schemas: Vec<Schema> = Vec::new();
        for (index, channel) in self.options.plan.channels.clone().into_iter().enumerate() {
            let channel_id = index as u16 + 1;
            self.ids[channel as usize] = channel_id;
            let schema = channel.schema();
            let schema_id = match schemas.iter().position(|s| *s == schema) {
                Some(i) => i + 1,
                None => {
                    schemas.push(schema);
                    let id = schemas.len();
                    let at = self.schema_records.len();
                    record(&mut self.schema_records, op::SCHEMA, |out| {
                        put_u16(out, id as u16);
                        put_bytes(out, schema.name().as_bytes())?;
                        put_bytes(out, SCHEMA_ENCODING.as_bytes())?;
                        put_bytes(out, schema.text().as_bytes())
                    })
                    .map_err(|_| self.too_long("a schema"))?;
                    self.open
                        .records
                        .extend_from_slice(&self.schema_records[at..]);
                    id
                }
            };
            let at = self.channel_records.len();
            record(&mut self.channel_records, op::CHANNEL, |out| {
                put_u16(out, channel_id);
                put_u16(out, schema_id as u16);
                put_bytes(out, channel.topic().as_bytes())?;
                put_bytes(out, MESSAGE_ENCODING.as_bytes())?;
                put_string_map(out, &channel.metadata())
            })
            .map_err(|_| self.too_long("a channel"))?;
            self.open
                .records
                .extend_from_slice(&self.channel_records[at..]);
        }
        self.schema_count = schemas.len() as u16;
        self.close_chunk()
    }

    fn too_long(&self, what: &'static str) -> WriteError {
        WriteError::TooLong {
            what,
            path: self.path.clone(),
        }
    }

    fn io_err(&self, op: &'static str) -> impl FnOnce(std::io::Error) -> WriteError {
        let path = self.path.clone();
        move |source| WriteError::Io { op, path, source }
    }

    fn output(&mut self) -> Result<&mut Output, WriteError> {
        match self.out.as_mut() {
            Some(out) => Ok(out),
            None => Err(WriteError::Finished {
                path: self.path.clone(),
            }),
        }
    }

    fn write(&mut self, bytes: &[u8], op: &'static str) -> Result<(), WriteError> {
        let err = self.io_err(op);
        self.output()?.write(bytes).map_err(err)
    }

    fn encode_err(&self, topic: &'static str) -> impl FnOnce(crate::cdr::CdrError) -> WriteError {
        let path = self.path.clone();
        move |source| WriteError::Encode {
            topic,
            path,
            source,
        }
    }

    /// Writes one sample as [`Recorder::write_imu`](crate::Recorder::write_imu) does.
    pub fn write_imu(&mut self, s: &shared::ImuSample, log_time_ns: u64) -> Result<(), WriteError> {
        self.put_imu(s, log_time_ns)
    }

    /// Writes one attitude as [`Recorder::write_attitude`](crate::Recorder::write_attitude)
    /// does.
    pub fn write_attitude(
        &mut self,
        a: &shared::Attitude,
        log_time_ns: u64,
    ) -> Result<(), WriteError> {
        self.put_attitude(a, log_time_ns)
    }

    /// Hands the open chunk to the compressors, writing the oldest finished ones while too many
    /// are in flight.
    fn close_chunk(&mut self) -> Result<(), WriteError> {
        let next = self.spare_chunks.pop().unwrap_or_default();
        let chunk = std::mem::replace(&mut self.open, next);
        self.chunk_start_ns = None;
        let path = self.path.clone();
        self.pool
            .submit(chunk)
            .map_err(|source| WriteError::Compress { path, source })?;
        self.stats.chunks += 1;
        while self.pool.is_full() {
            self.write_next_chunk()?;
        }
        Ok(())
    }

    /// Writes every chunk handed to the compressors.
    fn write_pending_chunks(&mut self) -> Result<(), WriteError> {
        while self.pool.has_pending() {
            self.write_next_chunk()?;
        }
        Ok(())
    }

    /// Waits for the oldest chunk in flight and writes it, then its message indexes.
    fn write_next_chunk(&mut self) -> Result<(), WriteError> {
        let chunk = match self.pool.next_finished() {
            None => return Ok(()),
            Some(Ok(chunk)) => chunk,
            Some(Err(source)) => {
                return Err(WriteError::Compress {
                    path: self.path.clone(),
                    source,
                })
            }
        };
        let err = self.io_err("write a chunk to");
        let sync = self.options.sync_each_chunk;
        let out = self.output()?;
        let chunk_start = out.position;
        let written = (|| {
            out.write_unhashed(&chunk.head)?;
            out.write_unhashed(&chunk.compressed)?;
            out.write_unhashed(&chunk.indexes)?;
            out.crc.combine(&chunk.crc);
            if sync {
                out.file.flush()?;
                out.file.get_ref().sync_data()?;
            }
            Ok(())
        })();
        written.map_err(err)?;
        self.index_chunk(&chunk, chunk_start)?;
        let FinishedChunk {
            compressed, spent, ..
        } = chunk;
        self.pool.recycle(compressed);
        self.spare_chunks.push(spent);
        Ok(())
    }

    /// Adds the chunk index record of a chunk written at `chunk_start` to the summary.
    fn index_chunk(&mut self, chunk: &FinishedChunk, chunk_start: u64) -> Result<(), WriteError> {
        let chunk_length = (chunk.head.len() + chunk.compressed.len()) as u64;
        let indexes_start = chunk_start + chunk_length;
        let h = &chunk.header;
        record(&mut self.chunk_indexes, op::CHUNK_INDEX, |out| {
            put_u64(out, h.message_start_time);
            put_u64(out, h.message_end_time);
            put_u64(out, chunk_start);
            put_u64(out, chunk_length);
            put_u16_u64_map(
                out,
                chunk
                    .index_offsets
                    .iter()
                    .map(|&(id, at)| (id, indexes_start + at)),
            )?;
            put_u64(out, chunk.indexes.len() as u64);
            put_bytes(out, records::ZSTD.as_bytes())?;
            put_u64(out, h.compressed_size);
            put_u64(out, h.uncompressed_size);
            Ok(())
        })
        .map_err(|_| self.too_long("a chunk index"))
    }

    /// Writes one metadata record, after every chunk so far (the open one is closed first).
    pub fn write_metadata(
        &mut self,
        name: &str,
        values: &BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        self.output()?;
        if self.chunk_start_ns.is_some() {
            self.close_chunk()?;
        }
        self.write_pending_chunks()?;
        let mut bytes = Vec::new();
        record(&mut bytes, op::METADATA, |out| {
            put_bytes(out, name.as_bytes())?;
            put_string_map(out, values)
        })
        .map_err(|_| self.too_long("a metadata record"))?;
        let offset = self.output()?.position;
        self.write(&bytes, "write metadata to")?;
        record(&mut self.metadata_indexes, op::METADATA_INDEX, |out| {
            put_u64(out, offset);
            put_u64(out, bytes.len() as u64);
            put_bytes(out, name.as_bytes())
        })
        .map_err(|_| self.too_long("a metadata index"))?;
        self.stats.metadata_records += 1;
        Ok(())
    }

    /// What was written so far (chunks counted once handed to the compressors).
    pub fn stats(&self) -> RecorderStats {
        let mut stats = self.stats.clone();
        stats.messages = self.message_counts.iter().sum();
        stats.messages_per_topic = Channel::ALL
            .into_iter()
            .zip(self.message_counts)
            .filter(|&(_, n)| n > 0)
            .map(|(c, n)| (c.topic().to_owned(), n))
            .collect();
        stats
    }

    /// Closes the last chunk, writes every chunk, the data end, the summary and the footer,
    /// and (with `sync_each_chunk`) syncs. A second call returns the same stats; writing
    /// afterwards is [`WriteError::Finished`].
    pub fn finish(&mut self) -> Result<RecorderStats, WriteError> {
        if self.out.is_none() {
            return Ok(self.stats());
        }
        if self.chunk_start_ns.is_some() {
            self.close_chunk()?;
        }
        self.write_pending_chunks()?;
        let summary = self.summary()?;
        let err = self.io_err("write the end of");
        let Some(out) = self.out.take() else {
            return Ok(self.stats());
        };
        let file = write_end(out, &summary).map_err(err)?;
        if self.options.sync_each_chunk {
            file.sync_all().map_err(self.io_err("sync"))?;
        }
        self.stats.finished = true;
        self.stats.bytes_flushed = file.metadata().map(|m| m.len()).unwrap_or(0);
        Ok(self.stats())
    }

    /// The summary section's groups in file order (opcode, records), as the `mcap` crate's
    /// writer emits them: every group it has records for.
    fn summary(&self) -> Result<Vec<(u8, Vec<u8>)>, WriteError> {
        let (start, end) = self.bounds.unwrap_or((0, 0));
        let mut statistics = Vec::new();
        record(&mut statistics, op::STATISTICS, |out| {
            put_u64(out, self.message_counts.iter().sum());
            put_u16(out, self.schema_count);
            put_u32(out, self.options.plan.channels.len() as u32);
            put_u32(out, 0); // attachments
            put_u32(out, self.stats.metadata_records as u32);
            put_u32(out, self.stats.chunks as u32);
            put_u64(out, start);
            put_u64(out, end);
            let counts: Vec<(u16, u64)> = Channel::ALL
                .into_iter()
                .zip(self.message_counts)
                .filter(|&(_, n)| n > 0)
                .map(|(c, n)| (self.ids[c as usize], n))
                .collect();
            put_u16_u64_map(out, counts.into_iter())
        })
        .map_err(|_| self.too_long("the statistics"))?;
        let groups = [
            (op::SCHEMA, self.schema_records.clone()),
            (op::CHANNEL, self.channel_records.clone()),
            (op::STATISTICS, statistics),
            (op::CHUNK_INDEX, self.chunk_indexes.clone()),
            (op::METADATA_INDEX, self.metadata_indexes.clone()),
        ];
        Ok(groups.into_iter().filter(|(_, r)| !r.is_empty()).collect())
    }
}

impl MessageSink for OfflineWriter {
    /// Appends a message record to the open chunk: its header, then `data`.
    fn put(
        &mut self,
        channel: Channel,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        if self.out.is_none() {
            return Err(WriteError::Finished {
                path: self.path.clone(),
            });
        }
        let id = self.ids[channel as usize];
        if id == 0 {
            return Ok(());
        }
        let head = records::message_head(id, sequence, log_time, publish_time, data.len());
        self.open.push_message(id, log_time, &head, data);
        self.message_counts[channel as usize] += 1;
        self.chunk_start_ns.get_or_insert(log_time);
        self.bounds = Some(match self.bounds {
            None => (log_time, log_time),
            Some((a, b)) => (a.min(log_time), b.max(log_time)),
        });
        Ok(())
    }

    /// Closes the open chunk when it is full or old enough, judged at log time `now_ns`, as
    /// the [`Recorder`](crate::Recorder) does.
    fn close_chunk_if_due(&mut self, now_ns: u64) -> Result<bool, WriteError> {
        let Some(start) = self.chunk_start_ns else {
            return Ok(false);
        };
        let old = now_ns.saturating_sub(start) >= self.options.chunk_duration_ns;
        let full = self.open.records.len() as u64 >= self.options.chunk_size_bytes;
        if old || full {
            self.close_chunk()?;
            return Ok(true);
        }
        Ok(false)
    }

    fn encode_error(&self, topic: &'static str, source: crate::cdr::CdrError) -> WriteError {
        self.encode_err(topic)(source)
    }

    fn plan_state(&mut self) -> &mut crate::writer::PlanState {
        &mut self.plan
    }
}

/// Writes the data end, the summary `groups` with their offsets, and the footer; returns the
/// file.
fn write_end(mut out: Output, groups: &[(u8, Vec<u8>)]) -> std::io::Result<File> {
    let data_crc = std::mem::take(&mut out.crc).finalize();
    let mut data_end = Vec::new();
    // Cannot fail: a fixed-size body.
    let _ = record(&mut data_end, op::DATA_END, |out| {
        put_u32(out, data_crc);
        Ok(())
    });
    out.write(&data_end)?;
    // From here the CRC is the summary section's.
    out.crc = crc32fast::Hasher::new();
    let summary_start = out.position;
    let mut offsets = Vec::new();
    for (opcode, records) in groups {
        let start = out.position;
        out.write(records)?;
        let _ = record(&mut offsets, op::SUMMARY_OFFSET, |o| {
            o.push(*opcode);
            put_u64(o, start);
            put_u64(o, records.len() as u64);
            Ok(())
        });
    }
    let summary_offset_start = out.position;
    out.write(&offsets)?;
    let mut footer = vec![op::FOOTER];
    put_u64(&mut footer, 8 + 8 + 4);
    put_u64(
        &mut footer,
        if groups.is_empty() { 0 } else { summary_start },
    );
    put_u64(&mut footer, summary_offset_start);
    out.write(&footer)?;
    let summary_crc = std::mem::take(&mut out.crc).finalize();
    out.write(&summary_crc.to_le_bytes())?;
    out.write(mcap::MAGIC)?;
    out.file.into_inner().map_err(|e| e.into_error())
}
