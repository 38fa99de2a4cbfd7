//! The chunk decoders (a worker's job: the fast hand walker, and the `mcap` crate's reader for
//! everything it refuses) and the one channel → CDR dispatch every decoded message goes
//! through, in a worker or in the read loop.

use super::chunk::{ChunkDecompressor, ChunkRecord};
use super::MAX_CHUNK_BYTES;
use crate::cdr::{self, CdrError};
use crate::writer::Channel;
use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use shared::{Attitude, Health, ImuSample};
use std::collections::BTreeMap;

/// How the messages of a decoded channel are decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Decoder {
    /// `/imu/sample` into an [`ImuSample`].
    Sample,
    /// `/attitude/detail` into an [`Attitude`].
    Attitude,
    /// `/attitude/estimate` into an [`Attitude`] without its internal state
    /// ([`crate::estimate`]).
    Estimate,
    /// `/diagnostics` into a [`Health`].
    Health,
}

/// A message its channel's [`Decoder`] decoded.
#[derive(Debug)]
pub(super) enum Message {
    Sample(ImuSample),
    Attitude(Attitude),
    // Boxed: a report is rare (one a second per process) and twice the size of a sample.
    Health(Box<Health>),
}

impl Decoder {
    /// The decoder of `channel`'s messages; `None` for a channel whose messages are only
    /// counted (the attitudes too, unless `attitudes`).
    pub(super) fn for_channel(channel: Channel, attitudes: bool) -> Option<Self> {
        match channel {
            Channel::ImuSample => Some(Self::Sample),
            Channel::AttitudeDetail if attitudes => Some(Self::Attitude),
            Channel::AttitudeEstimate if attitudes => Some(Self::Estimate),
            Channel::Diagnostics => Some(Self::Health),
            _ => None,
        }
    }

    /// Decodes one message's CDR. Inlined: the decoded value is then built in place in the
    /// chunk's item instead of being copied there (the per-message hot path).
    #[inline]
    pub(super) fn decode(self, data: &[u8]) -> Result<Message, CdrError> {
        Ok(match self {
            Self::Sample => Message::Sample(cdr::decode_imu_sample(data)?),
            Self::Attitude => Message::Attitude(cdr::decode_attitude_detail(data)?),
            Self::Estimate => Message::Attitude(cdr::decode_attitude_estimate(data)?),
            Self::Health => Message::Health(Box::new(cdr::decode_health(data)?)),
        })
    }
}

/// The decoder of every channel defined so far, by channel id (`None`: only counted). A worker
/// decodes a chunk with the channels defined before the chunk was handed out.
pub(super) type Decoders = BTreeMap<u16, Option<Decoder>>;

/// What a decoding thread does with a message of a channel.
#[derive(Clone, Copy)]
enum Route {
    /// The channel was not defined when the chunk was handed out: decoded when applied.
    Unknown,
    /// Only counted.
    Count,
    /// Decoded here.
    Decode(Decoder),
}

impl Route {
    fn of(decoder: Option<&Option<Decoder>>) -> Self {
        match decoder {
            None => Self::Unknown,
            Some(None) => Self::Count,
            Some(&Some(decoder)) => Self::Decode(decoder),
        }
    }
}

/// What a worker made of one chunk, in the chunk's order.
#[derive(Default)]
pub(super) struct ChunkResult {
    pub(super) items: Vec<Item>,
    /// Why the rest of the chunk (or all of it) was skipped, if it was.
    pub(super) damage: Option<String>,
    /// The job's buffer, handed back for the next chunk (no fresh allocation per chunk).
    pub(super) spare: Vec<u8>,
    /// Where the chunk starts in the file, bytes.
    pub(super) offset: u64,
    /// With damage: what the chunk held, for people (its size and log times), as a clause
    /// starting with "; ".
    pub(super) lost: String,
}

/// One record of a chunk.
pub(super) enum Item {
    /// A message of a decoded channel: channel, what its decoder made of it.
    Decoded(u16, Result<Message, CdrError>),
    /// Messages on a channel this reader does not decode (only counted): channel, how many.
    Counted(u16, u64),
    /// A message on a channel the worker did not know yet: decoded when applied.
    Raw(u16, Vec<u8>),
    /// A schema, channel, metadata or other record inside the chunk.
    Record(u8, Vec<u8>),
}

/// [`decode_chunk`]'s fast path (see [`super::chunk`]): the same items, with the messages of
/// channels only counted gathered into one count per channel between the chunk's other records.
/// `None` when the chunk is not one the fast path accepts: [`decode_chunk`] then decodes it.
pub(super) fn decode_chunk_fast(
    decompressor: &mut ChunkDecompressor,
    bytes: &[u8],
    known: &Decoders,
) -> Option<ChunkResult> {
    let records = decompressor.records(bytes, MAX_CHUNK_BYTES)?;
    let table_len = known
        .keys()
        .next_back()
        .map_or(0, |&id| usize::from(id) + 1);
    // The routes by channel id, as a table: no map lookup per message.
    let mut table = vec![Route::Unknown; table_len];
    for (&id, decoder) in known {
        table[usize::from(id)] = Route::of(Some(decoder));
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
                let route = table
                    .get(usize::from(id))
                    .copied()
                    .unwrap_or(Route::Unknown);
                let item = match route {
                    Route::Count => {
                        counts[usize::from(id)] += 1;
                        continue;
                    }
                    Route::Unknown => Item::Raw(id, data.to_vec()),
                    Route::Decode(decoder) => Item::Decoded(id, decoder.decode(data)),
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
pub(super) fn decode_chunk(bytes: &[u8], offset: u64, known: &Decoders) -> ChunkResult {
    let mut out = ChunkResult {
        offset,
        ..ChunkResult::default()
    };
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
                        out.items.push(match Route::of(known.get(&id)) {
                            Route::Unknown => Item::Raw(id, data.into_owned()),
                            Route::Count => Item::Counted(id, 1),
                            Route::Decode(decoder) => Item::Decoded(id, decoder.decode(&data)),
                        });
                    }
                    Ok(_) => {}
                    Err(e) => {
                        out.damage = Some(format!(
                            "the chunk holds a malformed record (rest of chunk skipped): {e}"
                        ));
                        return out;
                    }
                }
            }
            Err(e) => {
                out.damage = Some(format!("the chunk is damaged and was skipped: {e}"));
                return out;
            }
        }
    }
    out
}

/// What a chunk record (opcode, length, body) held, from its header, for the note of a damaged
/// one: "; N bytes, messages logged from a to b ns (c s) lost".
pub(super) fn chunk_contents(bytes: &[u8]) -> String {
    let u64_at = |at: usize| {
        bytes
            .get(at..at + 8)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_le_bytes)
    };
    match (u64_at(9), u64_at(17)) {
        (Some(start), Some(end)) if end >= start => format!(
            "; {} bytes with the messages logged from {start} to {end} ns ({:.3} s) lost",
            bytes.len(),
            (end - start) as f64 * 1e-9
        ),
        _ => format!("; {} bytes lost", bytes.len()),
    }
}
