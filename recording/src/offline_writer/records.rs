//! MCAP records as bytes, written by hand as <https://mcap.dev/spec> lays them out: an opcode,
//! the body's length (u64), the body; integers little-endian, strings and byte arrays with a
//! u32 length before them, maps with a u32 byte length before their entries.

use mcap::records::op;
use std::collections::BTreeMap;

/// Bytes before every record's body: opcode and length.
pub(crate) const RECORD_PREFIX: usize = 1 + 8;
/// Bytes of a message record before its data: prefix, channel id, sequence, log and publish
/// time.
pub(crate) const MESSAGE_RECORD_HEAD: usize = RECORD_PREFIX + 2 + 4 + 8 + 8;
/// The compression name of every chunk.
pub(crate) const ZSTD: &str = "zstd";
/// Bytes of a zstd chunk record before its compressed data.
pub(crate) const CHUNK_HEAD: usize = RECORD_PREFIX + 8 + 8 + 8 + 4 + 4 + ZSTD.len() + 8;

/// A string, byte array or map too long for the u32 length MCAP gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct TooLong;

fn len_u32(n: usize) -> Result<u32, TooLong> {
    u32::try_from(n).map_err(|_| TooLong)
}

/// Appends one record: `body` writes the body after a placeholder length, filled in after.
pub(crate) fn record(
    out: &mut Vec<u8>,
    opcode: u8,
    body: impl FnOnce(&mut Vec<u8>) -> Result<(), TooLong>,
) -> Result<(), TooLong> {
    out.push(opcode);
    let len_at = out.len();
    out.extend_from_slice(&[0; 8]);
    body(out)?;
    let len = (out.len() - len_at - 8) as u64;
    out[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
    Ok(())
}

pub(crate) fn put_u16(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_le_bytes());
}

pub(crate) fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

pub(crate) fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// A string or byte array: u32 length, bytes.
pub(crate) fn put_bytes(out: &mut Vec<u8>, bytes: &[u8]) -> Result<(), TooLong> {
    put_u32(out, len_u32(bytes.len())?);
    out.extend_from_slice(bytes);
    Ok(())
}

/// A map of strings, in key order: u32 byte length, then each key and value.
pub(crate) fn put_string_map(
    out: &mut Vec<u8>,
    map: &BTreeMap<String, String>,
) -> Result<(), TooLong> {
    let len_at = out.len();
    put_u32(out, 0);
    for (k, v) in map {
        put_bytes(out, k.as_bytes())?;
        put_bytes(out, v.as_bytes())?;
    }
    let len = len_u32(out.len() - len_at - 4)?;
    out[len_at..len_at + 4].copy_from_slice(&len.to_le_bytes());
    Ok(())
}

/// A map of u16 keys to u64 values, in key order.
pub(crate) fn put_u16_u64_map(
    out: &mut Vec<u8>,
    entries: impl ExactSizeIterator<Item = (u16, u64)>,
) -> Result<(), TooLong> {
    put_u32(out, len_u32(entries.len() * (2 + 8))?);
    for (k, v) in entries {
        put_u16(out, k);
        put_u64(out, v);
    }
    Ok(())
}

/// The header of a message record, for a message of `data_len` bytes.
pub(crate) fn message_head(
    channel_id: u16,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data_len: usize,
) -> [u8; MESSAGE_RECORD_HEAD] {
    let mut head = [0u8; MESSAGE_RECORD_HEAD];
    head[0] = op::MESSAGE;
    let body_len = (MESSAGE_RECORD_HEAD - RECORD_PREFIX + data_len) as u64;
    head[1..9].copy_from_slice(&body_len.to_le_bytes());
    head[9..11].copy_from_slice(&channel_id.to_le_bytes());
    head[11..15].copy_from_slice(&sequence.to_le_bytes());
    head[15..23].copy_from_slice(&log_time.to_le_bytes());
    head[23..31].copy_from_slice(&publish_time.to_le_bytes());
    head
}

/// What a chunk record says about its contents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ChunkHeader {
    /// Earliest and latest log time of its messages (0, 0 without messages).
    pub(crate) message_start_time: u64,
    pub(crate) message_end_time: u64,
    pub(crate) uncompressed_size: u64,
    pub(crate) uncompressed_crc: u32,
    pub(crate) compressed_size: u64,
}

/// The bytes of a zstd chunk record before its compressed data.
pub(crate) fn chunk_head(h: &ChunkHeader) -> [u8; CHUNK_HEAD] {
    let mut out = Vec::with_capacity(CHUNK_HEAD);
    out.push(op::CHUNK);
    put_u64(
        &mut out,
        (CHUNK_HEAD - RECORD_PREFIX) as u64 + h.compressed_size,
    );
    put_u64(&mut out, h.message_start_time);
    put_u64(&mut out, h.message_end_time);
    put_u64(&mut out, h.uncompressed_size);
    put_u32(&mut out, h.uncompressed_crc);
    put_u32(&mut out, ZSTD.len() as u32);
    out.extend_from_slice(ZSTD.as_bytes());
    put_u64(&mut out, h.compressed_size);
    let mut head = [0u8; CHUNK_HEAD];
    head.copy_from_slice(&out);
    head
}

/// A message index record: the (log time, offset in the uncompressed chunk) of each of a
/// channel's messages in a chunk.
pub(crate) fn message_index(
    out: &mut Vec<u8>,
    channel_id: u16,
    entries: &[(u64, u64)],
) -> Result<(), TooLong> {
    record(out, op::MESSAGE_INDEX, |out| {
        put_u16(out, channel_id);
        put_u32(out, len_u32(entries.len() * 16)?);
        for &(log_time, offset) in entries {
            put_u64(out, log_time);
            put_u64(out, offset);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mcap::records::{MessageHeader, Record};

    /// The one record in `bytes`, parsed by the mcap crate.
    fn parse(bytes: &[u8]) -> Record<'_> {
        let opcode = bytes[0];
        let len = u64::from_le_bytes(bytes[1..9].try_into().unwrap()) as usize;
        assert_eq!(
            bytes.len(),
            RECORD_PREFIX + len,
            "the length covers the body"
        );
        mcap::parse_record(opcode, &bytes[RECORD_PREFIX..]).unwrap()
    }

    #[test]
    fn a_message_head_and_its_data_parse_as_that_message() {
        let data = [1u8, 2, 3, 4, 5];
        let mut bytes = message_head(7, 0xdead_beef, 11, 22, data.len()).to_vec();
        bytes.extend_from_slice(&data);
        match parse(&bytes) {
            Record::Message { header, data: d } => {
                assert_eq!(
                    header,
                    MessageHeader {
                        channel_id: 7,
                        sequence: 0xdead_beef,
                        log_time: 11,
                        publish_time: 22
                    }
                );
                assert_eq!(&d[..], &data);
            }
            other => panic!("not a message: {other:?}"),
        }
    }

    #[test]
    fn a_chunk_head_and_its_data_parse_as_that_chunk() {
        let h = ChunkHeader {
            message_start_time: 3,
            message_end_time: 9,
            uncompressed_size: 1000,
            uncompressed_crc: 0x1234_5678,
            compressed_size: 6,
        };
        let mut bytes = chunk_head(&h).to_vec();
        bytes.extend_from_slice(b"abcdef");
        match parse(&bytes) {
            Record::Chunk { header, data } => {
                assert_eq!(
                    (
                        header.message_start_time,
                        header.message_end_time,
                        header.uncompressed_size,
                        header.uncompressed_crc,
                        header.compression.as_str(),
                        header.compressed_size
                    ),
                    (3, 9, 1000, 0x1234_5678, "zstd", 6)
                );
                assert_eq!(&data[..], b"abcdef");
            }
            other => panic!("not a chunk: {other:?}"),
        }
    }

    #[test]
    fn a_message_index_and_a_string_map_parse_as_written() {
        let mut bytes = Vec::new();
        message_index(&mut bytes, 3, &[(10, 0), (20, 57)]).unwrap();
        match parse(&bytes) {
            Record::MessageIndex(ix) => {
                assert_eq!(ix.channel_id, 3);
                let got: Vec<_> = ix.records.iter().map(|e| (e.log_time, e.offset)).collect();
                assert_eq!(got, [(10, 0), (20, 57)]);
            }
            other => panic!("not a message index: {other:?}"),
        }
        let map: BTreeMap<String, String> =
            [("b".into(), "2".into()), ("a".into(), "héllo".into())].into();
        let mut bytes = Vec::new();
        record(&mut bytes, op::METADATA, |out| {
            put_bytes(out, b"name")?;
            put_string_map(out, &map)
        })
        .unwrap();
        match parse(&bytes) {
            Record::Metadata(m) => assert_eq!((m.name.as_str(), &m.metadata), ("name", &map)),
            other => panic!("not metadata: {other:?}"),
        }
    }
}
