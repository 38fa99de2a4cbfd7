//! Record application: what the read loop and the decoded chunks do to the [`Recording`],
//! strictly in file order.

use super::decode::{ChunkResult, Decoder, Decoders, Item, Message};
use super::length_prefix::parse_record_checked;
use super::{Batch, BatchSink, Damage, ReadError, ReadOptions, Recording};
use crate::cdr::CdrError;
use crate::schemas::MESSAGE_ENCODING;
use crate::writer::Channel;
use mcap::records::Record;
use std::collections::BTreeMap;
use std::sync::RwLock;

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    /// How its messages are decoded; `None`: only counted.
    decoder: Option<Decoder>,
    /// Messages read on this channel (folded into [`Recording::counts`] at the end, so that
    /// the hot loop neither allocates nor compares topic strings).
    count: u64,
}

/// A read in progress: the recording so far, and what it takes to go on.
pub(super) struct State<'s> {
    pub(super) rec: Recording,
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelInfo>,
    /// What was lost and why, for people (joined into [`Recording::note`] at the end).
    pub(super) notes: Vec<String>,
    options: ReadOptions,
    /// With a sink, the messages go there (after each chunk) instead of into the recording.
    sink: Option<BatchSink<'s>>,
    /// The sink asked to stop.
    pub(super) stop: bool,
    /// Samples handed to the sink so far.
    pub(super) streamed: usize,
    /// Health reports handed to the sink so far.
    pub(super) streamed_health: usize,
    /// Offsets of the chunks read (decoded or damaged), in file order.
    chunks_seen: Vec<u64>,
    /// The summary's chunk index: offset, length, first and last log time of every chunk.
    chunk_index: Vec<(u64, u64, u64, u64)>,
    /// The summary's statistics: messages per channel id, and the record's offset.
    statistics: Option<(u64, BTreeMap<u16, u64>)>,
    /// Offset of the top-level record being applied.
    record_offset: u64,
}

impl<'s> State<'s> {
    pub(super) fn new(rec: Recording, options: ReadOptions, sink: Option<BatchSink<'s>>) -> Self {
        Self {
            rec,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            notes: Vec::new(),
            options,
            sink,
            stop: false,
            streamed: 0,
            streamed_health: 0,
            chunks_seen: Vec::new(),
            chunk_index: Vec::new(),
            statistics: None,
            record_offset: 0,
        }
    }

    /// Hands the messages gathered so far to the sink, if there is one.
    pub(super) fn drain_samples(&mut self) {
        if let Some(sink) = self.sink.as_mut() {
            let batch = Batch {
                samples: std::mem::take(&mut self.rec.samples),
                attitudes: std::mem::take(&mut self.rec.attitudes),
                health: std::mem::take(&mut self.rec.health),
            };
            if !batch.is_empty() {
                self.streamed += batch.samples.len();
                self.streamed_health += batch.health.len();
                if sink(batch).is_break() {
                    self.stop = true;
                }
            }
        }
    }

    /// Checks what was read against the summary of a closed file: a chunk its chunk index
    /// lists that was never read (a damaged record header made the read skip it), and, when
    /// nothing else explains it, fewer messages on a channel than its statistics count.
    pub(super) fn check_against_summary(&mut self) {
        let seen: std::collections::HashSet<u64> = self.chunks_seen.iter().copied().collect();
        let missed: Vec<_> = self
            .chunk_index
            .iter()
            .filter(|(offset, ..)| !seen.contains(offset))
            .copied()
            .collect();
        for (offset, length, start, end) in missed {
            self.rec.damaged_chunks += 1;
            self.damaged(
                offset,
                format!(
                    "the chunk the summary lists here was not read (its record header is \
                     damaged); {length} bytes with the messages logged from {start} to {end} ns \
                     ({:.3} s) lost",
                    end.saturating_sub(start) as f64 * 1e-9
                ),
            );
        }
        if !self.rec.damage.is_empty() {
            return;
        }
        let Some((offset, counts)) = self.statistics.take() else {
            return;
        };
        for (id, n) in counts {
            let (topic, read) = match self.channels.get(&id) {
                Some(info) => (info.topic.clone(), info.count),
                None => (format!("channel {id}"), 0),
            };
            if read < n {
                self.damaged(
                    offset,
                    format!(
                        "the summary counts {n} messages on {topic}, but only {read} could be \
                         read: {} lost to damage the read did not see",
                        n - read
                    ),
                );
            }
        }
    }

    /// Notes a damaged or skipped part of the file at `offset`.
    pub(super) fn damaged(&mut self, offset: u64, what: String) {
        self.notes.push(format!("at byte {offset}: {what}"));
        self.rec.damage.push(Damage {
            path: self.rec.path.clone(),
            offset,
            what,
        });
    }

    /// Folds the message counts per channel into [`Recording::counts`] by topic.
    pub(super) fn count_by_topic(&mut self) {
        for info in self.channels.values().filter(|c| c.count > 0) {
            *self.rec.counts.entry(info.topic.clone()).or_insert(0) += info.count;
        }
    }

    /// Applies a top-level record (not a chunk); a malformed one is noted and skipped.
    pub(super) fn apply_record(
        &mut self,
        opcode: u8,
        data: &[u8],
        offset: u64,
        known: &RwLock<Decoders>,
    ) -> Result<(), ReadError> {
        self.record_offset = offset;
        match parse_record_checked(opcode, data) {
            Ok(record) => self.process_record(record, known),
            Err(e) => {
                self.damaged(
                    offset,
                    format!("a record (opcode 0x{opcode:02x}) is malformed and was skipped: {e}"),
                );
                Ok(())
            }
        }
    }

    /// Applies a decoded chunk to the recording, in order; gives back the chunk's buffer.
    pub(super) fn apply_chunk(
        &mut self,
        result: ChunkResult,
        known: &RwLock<Decoders>,
    ) -> Result<Vec<u8>, ReadError> {
        self.chunks_seen.push(result.offset);
        self.rec.samples.reserve(result.items.len());
        for item in result.items {
            match item {
                Item::Decoded(id, message) => self.push_message(id, message)?,
                Item::Counted(id, n) => self.count_messages(id, n),
                Item::Raw(id, data) => self.apply_message(id, &data)?,
                Item::Record(opcode, data) => match parse_record_checked(opcode, &data) {
                    Ok(record) => self.process_record(record, known)?,
                    Err(e) => {
                        self.rec.damaged_chunks += 1;
                        self.damaged(
                            result.offset,
                            format!(
                                "the chunk holds a malformed record (rest of chunk skipped{}): {e}",
                                result.lost
                            ),
                        );
                        return Ok(result.spare);
                    }
                },
            }
        }
        match result.damage {
            Some(note) => {
                self.rec.damaged_chunks += 1;
                self.damaged(result.offset, format!("{note}{}", result.lost));
            }
            None => self.rec.chunks += 1,
        }
        Ok(result.spare)
    }

    /// Counts `n` messages of channel `id` that are not decoded.
    fn count_messages(&mut self, id: u16, n: u64) {
        match self.channels.get_mut(&id) {
            Some(info) => info.count += n,
            None => self.rec.orphan_messages += n,
        }
    }

    /// A message of channel `id`, decoded (or counted) as its channel says now.
    fn apply_message(&mut self, id: u16, data: &[u8]) -> Result<(), ReadError> {
        match self.channels.get(&id).and_then(|info| info.decoder) {
            Some(decoder) => self.push_message(id, decoder.decode(data)),
            None => {
                self.count_messages(id, 1);
                Ok(())
            }
        }
    }

    /// Counts a decoded message of channel `id` and keeps it; one that did not decode ends
    /// the read with an error naming the topic and the message.
    #[inline]
    fn push_message(
        &mut self,
        id: u16,
        message: Result<Message, CdrError>,
    ) -> Result<(), ReadError> {
        let Some(info) = self.channels.get_mut(&id) else {
            self.rec.orphan_messages += 1;
            return Ok(());
        };
        let index = info.count;
        info.count += 1;
        match message {
            Ok(Message::Sample(s)) => self.rec.samples.push(s),
            Ok(Message::Attitude(a)) => self.push_attitude(a),
            Ok(Message::Health(h)) => self.rec.health.push(*h),
            Err(source) => {
                return Err(ReadError::Decode {
                    path: self.rec.path.clone(),
                    topic: info.topic.clone(),
                    index,
                    source,
                })
            }
        }
        Ok(())
    }

    /// Keeps one attitude per estimate: the `/attitude/estimate` of an attitude and the
    /// `/attitude/detail` right after it (the writers put them one after the other, in one
    /// chunk) become the detail.
    #[inline]
    fn push_attitude(&mut self, a: shared::Attitude) {
        use crate::estimate::has_detail;
        if let Some(last) = self.rec.attitudes.last_mut() {
            let same = last.seq == a.seq && last.t_device_ns == a.t_device_ns;
            if same && !has_detail(last) && has_detail(&a) {
                *last = a;
                return;
            }
        }
        self.rec.attitudes.push(a);
    }

    fn process_record(
        &mut self,
        record: Record<'_>,
        known: &RwLock<Decoders>,
    ) -> Result<(), ReadError> {
        match record {
            Record::Header(h) => {
                self.rec.profile = h.profile;
                self.rec.library = h.library;
            }
            Record::Schema { header, .. } => match self.schemas.get(&header.id) {
                // The summary repeats the schemas the data section gave: a copy that differs
                // is a damaged copy (the chunks were decoded with the first), not a reason to
                // refuse a file whose data is intact.
                Some(first) if *first != header.name => {
                    let what = format!(
                        "schema record {} names {:?}, but the file gave it as {first:?} before:                          this copy is ignored",
                        header.id, header.name
                    );
                    self.damaged(self.record_offset, what);
                }
                Some(_) => {}
                None => {
                    self.schemas.insert(header.id, header.name);
                }
            },
            Record::Channel(c) => {
                let known_channel = Channel::from_topic(&c.topic);
                if let Some(channel) = known_channel {
                    let expected = channel.schema().name();
                    let schema =
                        self.schemas.get(&c.schema_id).cloned().unwrap_or_else(|| {
                            format!("<no schema record with id {}>", c.schema_id)
                        });
                    if schema != expected || c.message_encoding != MESSAGE_ENCODING {
                        return Err(ReadError::UnknownSchema {
                            path: self.rec.path.clone(),
                            topic: c.topic,
                            schema,
                            encoding: c.message_encoding,
                            expected,
                        });
                    }
                }
                // What the decoding threads decode: not the attitudes when they are not wanted.
                let decoder = known_channel
                    .and_then(|channel| Decoder::for_channel(channel, self.options.attitudes));
                if let Ok(mut k) = known.write() {
                    k.insert(c.id, decoder);
                }
                let count = self.channels.get(&c.id).map_or(0, |old| old.count);
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic,
                        decoder,
                        count,
                    },
                );
            }
            Record::Message { header, data } => self.apply_message(header.channel_id, &data)?,
            Record::Metadata(m) => {
                self.rec.metadata.insert(m.name, m.metadata);
            }
            Record::ChunkIndex(c) => self.chunk_index.push((
                c.chunk_start_offset,
                c.chunk_length,
                c.message_start_time,
                c.message_end_time,
            )),
            Record::Statistics(s) => {
                self.statistics = Some((self.record_offset, s.channel_message_counts));
            }
            _ => {}
        }
        Ok(())
    }
}
