//! The fast way through an MCAP chunk: decompress it once into a reused buffer and walk its
//! records by hand, borrowing every record from that buffer.
//!
//! This is the reader's hot path (a recording is mostly chunks). It accepts only chunks that
//! are perfectly well formed: zstd or uncompressed, the CRC right (when one is recorded), no
//! padding, records that tile the decompressed bytes exactly. For anything else it says `None`
//! and the reader decodes the chunk with the `mcap` crate's reader instead, which knows how to
//! describe the damage; so the outcome is that reader's, only faster.

use mcap::records::op;

/// The bytes of a chunk record's body before the compression name: start and end time,
/// uncompressed size, CRC, the name's length.
const HEADER_FIXED: usize = 8 + 8 + 8 + 4 + 4;
/// Opcode and length before every record.
#[cfg(test)]
const RECORD_PREFIX: usize = 1 + 8;
/// Channel id, sequence, log time and publish time before a message's data.
const MESSAGE_HEADER: usize = 2 + 4 + 8 + 8;

/// Decompresses chunks, keeping its zstd context and output buffer from one chunk to the next
/// (one per decoding thread).
pub(crate) struct ChunkDecompressor {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    buffer: Vec<u8>,
}

/// One record of a chunk, borrowed from the decompressed bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ChunkRecord<'a> {
    /// A message: its channel and CDR data.
    Message {
        /// The channel id.
        channel_id: u16,
        /// The message data (CDR).
        data: &'a [u8],
    },
    /// Any other record: opcode and body.
    Other {
        /// The opcode.
        opcode: u8,
        /// The record's body.
        body: &'a [u8],
    },
}

impl ChunkDecompressor {
    pub(crate) fn new() -> Self {
        Self {
            // Created on first use; without one (out of memory in zstd) every chunk takes the
            // slow path, which reports what goes wrong.
            zstd: zstd::bulk::Decompressor::new().ok(),
            buffer: Vec::new(),
        }
    }

    /// The records of `record` (a whole chunk record: opcode, length, body), or `None` when the
    /// chunk is not one this fast path accepts (see the module docs). `max_bytes` bounds the
    /// uncompressed size.
    pub(crate) fn records<'a>(
        &'a mut self,
        record: &'a [u8],
        max_bytes: usize,
    ) -> Option<Vec<ChunkRecord<'a>>> {
        let records = self.decompress(record, max_bytes)?;
        walk(records)
    }

    /// The decompressed records of a chunk record, checked against its CRC.
    fn decompress<'a>(&'a mut self, record: &'a [u8], max_bytes: usize) -> Option<&'a [u8]> {
        let (&opcode, rest) = record.split_first()?;
        if opcode != op::CHUNK {
            return None;
        }
        let (len, body) = split_u64(rest)?;
        if usize::try_from(len).ok()? != body.len() || body.len() < HEADER_FIXED {
            return None;
        }
        let uncompressed_size = usize::try_from(read_u64(&body[16..24])?).ok()?;
        let crc = u32::from_le_bytes(body[24..28].try_into().ok()?);
        let name_len = usize::try_from(u32::from_le_bytes(body[28..32].try_into().ok()?)).ok()?;
        let after_name = HEADER_FIXED.checked_add(name_len)?;
        let compression = body.get(HEADER_FIXED..after_name)?;
        let (compressed_size, data) = split_u64(body.get(after_name..)?)?;
        // Padding after the compressed bytes is legal but unusual: the slow path handles it.
        if usize::try_from(compressed_size).ok()? != data.len() || uncompressed_size > max_bytes {
            return None;
        }
        let records: &[u8] = match compression {
            b"" if data.len() == uncompressed_size => data,
            b"zstd" => {
                let zstd = self.zstd.as_mut()?;
                self.buffer.clear();
                self.buffer.reserve_exact(uncompressed_size);
                let n = zstd.decompress_to_buffer(data, &mut self.buffer).ok()?;
                if n != uncompressed_size || self.buffer.len() != uncompressed_size {
                    return None;
                }
                &self.buffer
            }
            _ => return None,
        };
        if crc != 0 && crc32fast::hash(records) != crc {
            return None;
        }
        Some(records)
    }
}

/// Splits the records of a decompressed chunk; `None` unless they tile it exactly and every
/// message record holds at least a message header.
fn walk(mut bytes: &[u8]) -> Option<Vec<ChunkRecord<'_>>> {
    // About six messages of ≈ 180 bytes per sample: a fair first guess of the count.
    let mut out = Vec::with_capacity(bytes.len() / 128 + 1);
    while !bytes.is_empty() {
        let (&opcode, rest) = bytes.split_first()?;
        let (len, rest) = split_u64(rest)?;
        let len = usize::try_from(len).ok()?;
        let body = rest.get(..len)?;
        bytes = &rest[len..];
        if opcode == op::MESSAGE {
            if body.len() < MESSAGE_HEADER {
                return None;
            }
            let channel_id = u16::from_le_bytes([body[0], body[1]]);
            out.push(ChunkRecord::Message {
                channel_id,
                data: &body[MESSAGE_HEADER..],
            });
        } else {
            out.push(ChunkRecord::Other { opcode, body });
        }
    }
    Some(out)
}

fn read_u64(bytes: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?))
}

fn split_u64(bytes: &[u8]) -> Option<(u64, &[u8])> {
    Some((read_u64(bytes)?, bytes.get(8..)?))
}

/// Bytes before the records of a decompressed chunk in a message record, for tests: prefix and
/// message header.
#[cfg(test)]
const MESSAGE_OVERHEAD: usize = RECORD_PREFIX + MESSAGE_HEADER;

#[cfg(test)]
mod tests {
    use super::*;
    use mcap::records::MessageHeader;
    use std::collections::BTreeMap;
    use std::io::Cursor;

    /// A small recording written by the mcap crate, and its chunk records.
    fn chunks_of(compression: Option<mcap::Compression>) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(None)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let schema = w.add_schema("s", "ros2msg", b"int32 x").unwrap();
        let ch = w
            .add_channel(schema, "/t", "cdr", &BTreeMap::new())
            .unwrap();
        let mut payloads = Vec::new();
        for i in 0..40u32 {
            let data = vec![i as u8; 3 + i as usize];
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: ch,
                    sequence: i,
                    log_time: u64::from(i),
                    publish_time: u64::from(i),
                },
                &data,
            )
            .unwrap();
            payloads.push(data);
            if i % 10 == 9 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap();
        let file = w.into_inner().into_inner();
        let mut chunks = Vec::new();
        let mut pos = 8;
        while pos + RECORD_PREFIX <= file.len() {
            let opcode = file[pos];
            let len = read_u64(&file[pos + 1..]).unwrap() as usize;
            if opcode == op::CHUNK {
                chunks.push(file[pos..pos + RECORD_PREFIX + len].to_vec());
            }
            if opcode == op::FOOTER {
                break;
            }
            pos += RECORD_PREFIX + len;
        }
        (chunks, payloads)
    }

    fn messages(records: &[ChunkRecord<'_>]) -> Vec<Vec<u8>> {
        records
            .iter()
            .filter_map(|r| match r {
                ChunkRecord::Message { data, .. } => Some(data.to_vec()),
                ChunkRecord::Other { .. } => None,
            })
            .collect()
    }

    #[test]
    fn zstd_and_uncompressed_chunks_yield_every_message_in_order() {
        for compression in [Some(mcap::Compression::Zstd), None] {
            let (chunks, payloads) = chunks_of(compression);
            let mut d = ChunkDecompressor::new();
            let mut got = Vec::new();
            for c in &chunks {
                let records = d.records(c, 1 << 20).expect("a well-formed chunk");
                got.extend(messages(&records));
            }
            assert_eq!(got, payloads, "{compression:?}");
        }
    }

    #[test]
    fn the_schema_and_channel_records_of_a_chunk_come_through_as_other_records() {
        let (chunks, _) = chunks_of(Some(mcap::Compression::Zstd));
        let mut d = ChunkDecompressor::new();
        let records = d.records(&chunks[0], 1 << 20).unwrap();
        let opcodes: Vec<u8> = records
            .iter()
            .filter_map(|r| match r {
                ChunkRecord::Other { opcode, .. } => Some(*opcode),
                ChunkRecord::Message { .. } => None,
            })
            .collect();
        assert_eq!(opcodes, [op::SCHEMA, op::CHANNEL]);
    }

    #[test]
    fn a_damaged_cut_or_oversized_chunk_is_left_to_the_slow_path() {
        let (chunks, _) = chunks_of(Some(mcap::Compression::Zstd));
        let mut d = ChunkDecompressor::new();
        let good = &chunks[1];
        // A flipped byte in the compressed data: bad zstd or a bad CRC.
        let mut bad = good.clone();
        let last = bad.len() - 3;
        bad[last] ^= 0x55;
        assert!(d.records(&bad, 1 << 20).is_none());
        // Cut short, at every length.
        for n in 0..good.len() {
            assert!(d.records(&good[..n], 1 << 20).is_none(), "cut at {n}");
        }
        // More than the caller accepts.
        assert!(d.records(good, 16).is_none());
        // Still fine afterwards: the buffer and context are reused.
        assert!(d.records(good, 1 << 20).is_some());
    }

    #[test]
    fn records_that_do_not_tile_the_chunk_are_refused() {
        // One message record of 2 data bytes, then a stray byte.
        let mut bytes = vec![op::MESSAGE];
        bytes.extend_from_slice(&((MESSAGE_HEADER + 2) as u64).to_le_bytes());
        bytes.extend_from_slice(&[0u8; MESSAGE_HEADER + 2]);
        assert_eq!(walk(&bytes).map(|r| r.len()), Some(1));
        assert_eq!(bytes.len(), MESSAGE_OVERHEAD + 2);
        bytes.push(0);
        assert!(walk(&bytes).is_none());
        // A message record too short for its header.
        let mut short = vec![op::MESSAGE];
        short.extend_from_slice(&3u64.to_le_bytes());
        short.extend_from_slice(&[0u8; 3]);
        assert!(walk(&short).is_none());
    }
}
