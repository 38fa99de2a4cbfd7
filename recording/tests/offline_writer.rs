//! The offline writer (`write_session`) against the `mcap` crate's writer
//! (`write_session_with_mcap_writer`) on the same session: our reader and the `mcap` crate's
//! readers see the same recording, the chunks hold the same records byte for byte, and the
//! file's own CRCs and indexes are right.

use crate::common::*;
use mcap::records::{op, Record};
use recording::writer::write_session_with_mcap_writer;
use recording::{read_recording, write_session, RecorderOptions, RecorderStats};
use shared::{Attitude, ImuSample};
use std::collections::BTreeMap;
use std::path::PathBuf;

type Metadata = Vec<(&'static str, BTreeMap<String, String>)>;

/// 6000 samples (15 s of device time, so chunks close by time and by size), optional topics
/// on some, an attitude for most, one attitude matching no sample, two metadata records.
fn session() -> (Vec<ImuSample>, Vec<Attitude>, Metadata) {
    let mut rng = Rng::new(42);
    let samples: Vec<ImuSample> = (0..6000).map(|i| sample(i, &mut rng)).collect();
    let mut attitudes: Vec<Attitude> = (0..6000)
        .filter(|i| i % 11 != 5)
        .map(|i| attitude(i, &mut rng))
        .collect();
    attitudes.push(Attitude {
        seq: 1_000_000,
        t_device_ns: 3,
        ..attitude(1, &mut rng)
    });
    let meta = vec![
        (
            "session",
            [("tool".to_owned(), "attitude fuse".to_owned())].into(),
        ),
        (
            "fuser",
            [
                ("filter".to_owned(), "paper".to_owned()),
                ("q_gyro".to_owned(), "1e-6".to_owned()),
            ]
            .into(),
        ),
    ];
    (samples, attitudes, meta)
}

fn options() -> RecorderOptions {
    RecorderOptions {
        chunk_size_bytes: 64 << 10,
        compression_level: 1,
        ..test_options()
    }
}

struct Pair {
    _dir: tempfile::TempDir,
    /// Written by the `mcap` crate's writer, and by ours.
    old: PathBuf,
    new: PathBuf,
    old_stats: RecorderStats,
    new_stats: RecorderStats,
}

fn write_both() -> Pair {
    let dir = tempfile::tempdir().unwrap();
    let (samples, attitudes, meta) = session();
    let old = dir.path().join("old.mcap");
    let new = dir.path().join("new.mcap");
    let opts = options();
    let old_stats =
        write_session_with_mcap_writer(&old, &opts, &meta, &samples, &attitudes).unwrap();
    let new_stats = write_session(&new, &opts, &meta, &samples, &attitudes).unwrap();
    Pair {
        _dir: dir,
        old,
        new,
        old_stats,
        new_stats,
    }
}

#[test]
fn our_reader_reads_the_same_recording_from_both_writers() {
    let p = write_both();
    // Only the compressed bytes differ.
    let size = std::fs::metadata(&p.new).unwrap().len();
    assert_eq!(p.new_stats.bytes_flushed, size);
    assert_eq!(
        RecorderStats {
            bytes_flushed: p.old_stats.bytes_flushed,
            ..p.new_stats.clone()
        },
        p.old_stats
    );
    assert!(p.new_stats.chunks > 20, "{:?}", p.new_stats);
    let (old, new) = (
        read_recording(&p.old).unwrap(),
        read_recording(&p.new).unwrap(),
    );
    assert!(new.complete && old.complete, "{:?}", new.note);
    let bits = |r: &recording::Recording| {
        (
            r.samples.iter().map(sample_bits).collect::<Vec<_>>(),
            r.attitudes.iter().map(attitude_bits).collect::<Vec<_>>(),
        )
    };
    assert_eq!(bits(&new), bits(&old));
    assert_eq!(new.samples.len(), 6000);
    assert_eq!(new.health.len(), old.health.len());
    assert_eq!(new.metadata, old.metadata);
    assert_eq!(new.metadata["fuser"]["q_gyro"], "1e-6");
    assert_eq!(new.counts, old.counts);
    assert_eq!(
        (new.chunks, new.damaged_chunks, new.orphan_messages),
        (old.chunks, 0, 0)
    );
    assert_eq!(new.profile, old.profile);
    assert!(
        new.library.starts_with("attitude-logger/"),
        "{}",
        new.library
    );
}

/// The top-level records of a file: opcode, offset, the whole record's bytes.
fn top_level(bytes: &[u8]) -> Vec<(u8, usize, &[u8])> {
    assert_eq!(&bytes[..8], mcap::MAGIC);
    assert_eq!(&bytes[bytes.len() - 8..], mcap::MAGIC);
    let mut out = Vec::new();
    let mut pos = 8;
    while pos < bytes.len() - 8 {
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        out.push((opcode, pos, &bytes[pos..pos + 9 + len]));
        pos += 9 + len;
    }
    assert_eq!(pos, bytes.len() - 8, "the records tile the file");
    out
}

fn parse(record: &[u8]) -> Record<'_> {
    mcap::parse_record(record[0], &record[9..]).unwrap()
}

#[test]
fn the_chunks_hold_the_records_of_the_mcap_crate_writer_byte_for_byte() {
    let p = write_both();
    let (old_bytes, new_bytes) = (
        std::fs::read(&p.old).unwrap(),
        std::fs::read(&p.new).unwrap(),
    );
    let (old, new) = (top_level(&old_bytes), top_level(&new_bytes));
    let opcodes = |r: &[(u8, usize, &[u8])]| r.iter().map(|x| x.0).collect::<Vec<_>>();
    assert_eq!(
        opcodes(&new),
        opcodes(&old),
        "the same records in the same order"
    );
    let mut chunks = 0;
    for ((opcode, _, n), (_, _, o)) in new.iter().zip(&old) {
        match *opcode {
            op::CHUNK => {
                let (
                    Record::Chunk {
                        header: nh,
                        data: nd,
                    },
                    Record::Chunk {
                        header: oh,
                        data: od,
                    },
                ) = (parse(n), parse(o))
                else {
                    unreachable!()
                };
                let unpack = |d: &[u8], size| zstd::bulk::decompress(d, size as usize).unwrap();
                assert_eq!(
                    unpack(&nd, nh.uncompressed_size),
                    unpack(&od, oh.uncompressed_size)
                );
                assert_eq!(
                    (
                        nh.message_start_time,
                        nh.message_end_time,
                        nh.uncompressed_size
                    ),
                    (
                        oh.message_start_time,
                        oh.message_end_time,
                        oh.uncompressed_size
                    )
                );
                assert_eq!(
                    (nh.uncompressed_crc, &nh.compression),
                    (oh.uncompressed_crc, &oh.compression)
                );
                assert_eq!(nh.compressed_size as usize, nd.len());
                chunks += 1;
            }
            op::CHUNK_INDEX => {
                let (Record::ChunkIndex(ni), Record::ChunkIndex(oi)) = (parse(n), parse(o)) else {
                    unreachable!()
                };
                assert_eq!(
                    (
                        ni.message_start_time,
                        ni.message_end_time,
                        ni.message_index_length
                    ),
                    (
                        oi.message_start_time,
                        oi.message_end_time,
                        oi.message_index_length
                    )
                );
                assert_eq!(
                    ni.message_index_offsets.keys().collect::<Vec<_>>(),
                    oi.message_index_offsets.keys().collect::<Vec<_>>()
                );
                assert_eq!(
                    (ni.uncompressed_size, &ni.compression),
                    (oi.uncompressed_size, &oi.compression)
                );
                // The offsets point at that chunk and at its channels' message indexes.
                let at = ni.chunk_start_offset as usize;
                let chunk = &new_bytes[at..at + ni.chunk_length as usize];
                assert!(matches!(parse(chunk), Record::Chunk { .. }));
                for (&channel, &offset) in &ni.message_index_offsets {
                    let (_, _, ix) = new.iter().find(|r| r.1 == offset as usize).unwrap();
                    match parse(ix) {
                        Record::MessageIndex(ix) => assert_eq!(ix.channel_id, channel),
                        other => panic!("not a message index: {other:?}"),
                    }
                }
            }
            op::METADATA_INDEX => {
                let (Record::MetadataIndex(ni), Record::MetadataIndex(oi)) = (parse(n), parse(o))
                else {
                    unreachable!()
                };
                assert_eq!((&ni.name, ni.length), (&oi.name, oi.length));
                let at = ni.offset as usize;
                let m = &new_bytes[at..at + ni.length as usize];
                assert!(matches!(parse(m), Record::Metadata(_)));
            }
            op::HEADER => {
                let (Record::Header(nh), Record::Header(oh)) = (parse(n), parse(o)) else {
                    unreachable!()
                };
                assert_eq!(nh.profile, oh.profile);
            }
            // Offsets and CRCs of the file: checked below.
            op::DATA_END | op::SUMMARY_OFFSET | op::FOOTER => {}
            // Message indexes, metadata, schemas, channels, statistics: the same bytes.
            _ => assert_eq!(n, o, "opcode {opcode:#x}"),
        }
    }
    assert_eq!(chunks as u64, p.new_stats.chunks);

    // The data section's CRC, the summary's CRC and the summary offsets.
    let (_, data_end_at, data_end) = new.iter().find(|r| r.0 == op::DATA_END).unwrap();
    let Record::DataEnd(d) = parse(data_end) else {
        unreachable!()
    };
    assert_eq!(
        d.data_section_crc,
        crc32fast::hash(&new_bytes[..*data_end_at])
    );
    let footer = mcap::read::footer(&new_bytes).unwrap();
    let summary_start = footer.summary_start as usize;
    let crc_end = new_bytes.len() - 8 - 4;
    assert_eq!(
        footer.summary_crc,
        crc32fast::hash(&new_bytes[summary_start..crc_end])
    );
    for (_, _, r) in new.iter().filter(|r| r.0 == op::SUMMARY_OFFSET) {
        let Record::SummaryOffset(so) = parse(r) else {
            unreachable!()
        };
        let group: Vec<_> = new
            .iter()
            .filter(|g| {
                g.1 >= so.group_start as usize && g.1 < (so.group_start + so.group_length) as usize
            })
            .collect();
        assert!(!group.is_empty());
        assert!(group.iter().all(|g| g.0 == so.group_opcode), "{so:?}");
        let end = group.last().map(|g| g.1 + g.2.len()).unwrap();
        assert_eq!(end as u64, so.group_start + so.group_length);
    }
    assert_eq!(
        footer.summary_offset_start as usize,
        new.iter().find(|r| r.0 == op::SUMMARY_OFFSET).unwrap().1
    );
}

/// Every message as the `mcap` crate's stream gives it: topic, sequence, times, data.
fn stream(bytes: &[u8]) -> Vec<(String, u32, u64, u64, Vec<u8>)> {
    mcap::MessageStream::new_with_options(bytes, mcap::read::Options::ValidateChunkCrcs.into())
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                m.publish_time,
                m.data.into_owned(),
            )
        })
        .collect()
}

#[test]
fn the_mcap_crate_reads_it_through_its_summary_its_indexes_and_its_message_stream() {
    let p = write_both();
    let (old_bytes, new_bytes) = (
        std::fs::read(&p.old).unwrap(),
        std::fs::read(&p.new).unwrap(),
    );
    let new = mcap::Summary::read(&new_bytes).unwrap().unwrap();
    let old = mcap::Summary::read(&old_bytes).unwrap().unwrap();
    assert_eq!(new.stats, old.stats);
    let topics = |s: &mcap::Summary| {
        let mut v: Vec<_> = s
            .channels
            .values()
            .map(|c| {
                (
                    c.id,
                    c.topic.clone(),
                    c.schema.as_ref().map(|s| s.id),
                    c.metadata.clone(),
                )
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(topics(&new), topics(&old));
    assert_eq!(new.chunk_indexes.len(), old.chunk_indexes.len());
    for (n, o) in new.metadata_indexes.iter().zip(&old.metadata_indexes) {
        assert_eq!(
            mcap::read::metadata(&new_bytes, n).unwrap(),
            mcap::read::metadata(&old_bytes, o).unwrap()
        );
    }
    assert_eq!(new.metadata_indexes.len(), 2);

    let messages = stream(&new_bytes);
    assert_eq!(messages, stream(&old_bytes));
    let stats = new.stats.as_ref().unwrap();
    assert_eq!(messages.len() as u64, stats.message_count);

    // Every message index entry leads to a message of its channel logged at its time.
    let mut indexed = 0;
    for chunk in new
        .chunk_indexes
        .iter()
        .filter(|c| !c.message_index_offsets.is_empty())
    {
        for (channel, entries) in new.read_message_indexes(&new_bytes, chunk).unwrap() {
            for e in &entries {
                let m = new.seek_message(&new_bytes, chunk, e).unwrap();
                assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time));
                indexed += 1;
            }
        }
    }
    assert_eq!(indexed, stats.message_count);
}

#[test]
fn an_existing_file_is_kept_when_overwrite_is_off_and_a_finished_writer_refuses_more() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("keep.mcap");
    std::fs::write(&path, b"precious").unwrap();
    let opts = RecorderOptions {
        overwrite: false,
        ..options()
    };
    let err = write_session(&path, &opts, &[], &[], &[]).unwrap_err();
    assert!(err.to_string().contains("keep.mcap"), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");

    let path = dir.path().join("w.mcap");
    let mut w = recording::offline_writer::OfflineWriter::create(&path, &options()).unwrap();
    let a = w.finish().unwrap();
    assert_eq!(w.finish().unwrap(), a);
    assert!(a.finished && a.chunks == 1 && a.messages == 0, "{a:?}");
    assert!(matches!(
        w.write_metadata("late", &BTreeMap::new()),
        Err(recording::WriteError::Finished { .. })
    ));
    let back = read_recording(&path).unwrap();
    assert!(back.complete && back.samples.is_empty(), "{:?}", back.note);
    assert_eq!(a.bytes_flushed, std::fs::metadata(&path).unwrap().len());
}
