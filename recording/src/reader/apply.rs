//! Record application: what the read loop and the decoded chunks do to the [`Recording`],
//! strictly in file order.

use super::decode::{ChunkResult, Decoder, Decoders, Item, Message};
use super::length_prefix::parse_record_checked;
use super::{ReadError, ReadOptions, Recording, SampleSink};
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
    /// With a sink, the samples go there (after each chunk) instead of into the recording.
    sink: Option<SampleSink<'s>>,
    /// The sink asked to stop.
    pub(super) stop: bool,
    /// Samples handed to the sink so far.
    pub(super) streamed: usize,
}

impl<'s> State<'s> {
    pub(super) fn new(rec: Recording, options: ReadOptions, sink: Option<SampleSink<'s>>) -> Self {
        Self {
            rec,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            notes: Vec::new(),
            options,
            sink,
            stop: false,
            streamed: 0,
        }
    }

    /// Hands the samples gathered so far to the sink, if there is one.
    pub(super) fn drain_samples(&mut self) {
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
        match parse_record_checked(opcode, data) {
            Ok(record) => self.process_record(record, known),
            Err(e) => {
                self.notes.push(format!(
                    "a record (opcode 0x{opcode:02x}) at byte {offset} is malformed and was skipped: {e}"
                ));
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
                        self.notes.push(format!(
                            "a chunk holds a malformed record (rest of chunk skipped): {e}"
                        ));
                        return Ok(result.spare);
                    }
                },
            }
        }
        match result.damage {
            Some(note) => {
                self.rec.damaged_chunks += 1;
                self.notes.push(note);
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
            Ok(Message::Attitude(a)) => self.rec.attitudes.push(a),
            Ok(Message::Health(h)) => self.rec.health.push(h),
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
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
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
            _ => {}
        }
        Ok(())
    }
}
