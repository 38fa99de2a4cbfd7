//! A recording written by the Recorder reads back bit for bit.

use crate::common::*;
use recording::read_recording;

#[test]
fn thousands_of_messages_read_back_bit_for_bit_with_counts_and_metadata() {
    // GIVEN 3000 samples and attitudes at 400 Hz (7.5 s), health reports and session metadata
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("round_trip.mcap");
    let written = write_synthetic(&path, 3000, 2_500_000, &test_options(), true);

    // WHEN it is read back
    let r = read_recording(&path).unwrap();

    // THEN everything is there, exactly
    assert!(r.complete, "{:?}", r.note);
    assert_eq!(r.note, None);
    assert_eq!(r.recovered_bytes, r.total_bytes);
    assert_eq!(r.profile, "ros2");
    assert_eq!(r.samples.len(), written.samples.len());
    for (a, b) in r.samples.iter().zip(&written.samples) {
        assert_eq!(sample_bits(a), sample_bits(b), "sample {}", b.seq);
    }
    assert_eq!(r.attitudes.len(), written.attitudes.len());
    for (a, b) in r.attitudes.iter().zip(&written.attitudes) {
        assert_eq!(attitude_bits(a), attitude_bits(b), "attitude {}", b.seq);
    }
    assert_eq!(r.health, written.health);
    assert_eq!(r.counts, written.counts);
    assert_eq!(r.metadata, written.metadata);
    // 7.5 s of log time in 1 s chunks, plus the schema chunk.
    assert!((8..=10).contains(&r.chunks), "{} chunks", r.chunks);
    assert_eq!(r.damaged_chunks, 0);
}

#[test]
fn the_summary_of_a_finished_file_indexes_every_channel() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("summary.mcap");
    let written = write_synthetic(&path, 500, 2_500_000, &test_options(), true);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, written.counts.values().sum::<u64>());
    assert_eq!(summary.channels.len(), 9);
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(ch.message_encoding, "cdr");
        assert_eq!(
            recording::Channel::from_topic(&ch.topic)
                .unwrap()
                .schema()
                .name(),
            schema.name
        );
    }
    assert!(summary.chunk_indexes.len() >= 2);
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));
    // Every chunk but the first (schemas and channels only) has message indexes.
    assert!(summary.chunk_indexes[1..]
        .iter()
        .all(|c| !c.message_index_offsets.is_empty()));
}
