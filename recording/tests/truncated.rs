//! A killed logger leaves a file whose complete chunks are all readable; no bytes make the
//! reader panic.

use crate::common::*;
use recording::{read_recording, ReadError};

#[test]
fn a_file_cut_in_its_last_chunk_yields_every_message_of_the_complete_chunks() {
    // GIVEN 5 s of log time at 200 Hz in 1 s chunks, finished
    let dir = tempfile::tempdir().unwrap();
    let full_path = dir.path().join("full.mcap");
    let written = write_synthetic(&full_path, 1000, 5_000_000, &test_options(), true);
    let bytes = std::fs::read(&full_path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let last = summary
        .chunk_indexes
        .iter()
        .max_by_key(|c| c.chunk_start_offset)
        .unwrap()
        .clone();
    assert!(summary.chunk_indexes.len() >= 5);

    // WHEN the file is cut in the middle of its last chunk
    let cut = (last.chunk_start_offset + last.chunk_length / 2) as usize;
    let cut_path = dir.path().join("cut.mcap");
    std::fs::write(&cut_path, &bytes[..cut]).unwrap();
    let r = read_recording(&cut_path).unwrap();

    // THEN every message before the last chunk is there, and the loss is reported
    let expected = written
        .sample_log_times
        .iter()
        .filter(|t| **t < last.message_start_time)
        .count();
    assert!(expected > 0 && expected < written.samples.len());
    assert!(!r.complete);
    assert_eq!(r.samples.len(), expected);
    assert_eq!(r.attitudes.len(), expected);
    for (a, b) in r.samples.iter().zip(&written.samples) {
        assert_eq!(sample_bits(a), sample_bits(b));
    }
    for (a, b) in r.attitudes.iter().zip(&written.attitudes) {
        assert_eq!(attitude_bits(a), attitude_bits(b));
    }
    assert_eq!(r.recovered_bytes, last.chunk_start_offset);
    assert_eq!(r.total_bytes, cut as u64);
    assert_eq!(r.metadata, written.metadata);
    let note = r.note.unwrap();
    assert!(
        note.contains("truncated") && note.contains("chunk"),
        "{note}"
    );
}

#[test]
fn a_file_left_by_a_killed_recorder_is_readable_up_to_its_last_flush() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let written = write_synthetic(&path, 700, 5_000_000, &test_options(), false);
    let r = read_recording(&path).unwrap();
    assert!(!r.complete);
    // The final flush() closed the last chunk: nothing is lost, only the summary is missing.
    assert_eq!(r.samples.len(), written.samples.len());
    assert_eq!(r.health, written.health);
    let note = r.note.unwrap();
    assert!(note.contains("footer"), "{note}");
}

#[test]
fn every_prefix_of_a_recording_reads_without_panicking_and_yields_a_prefix() {
    let dir = tempfile::tempdir().unwrap();
    let full_path = dir.path().join("full.mcap");
    let written = write_synthetic(&full_path, 600, 5_000_000, &test_options(), true);
    let bytes = std::fs::read(&full_path).unwrap();
    let cut_path = dir.path().join("prefix.mcap");
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(bytes.len() / 150 + 1).collect();
    cuts.extend([
        0,
        1,
        7,
        8,
        9,
        16,
        bytes.len() - 9,
        bytes.len() - 8,
        bytes.len() - 1,
    ]);
    let mut last_count = 0;
    cuts.sort_unstable();
    for cut in cuts {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        match read_recording(&cut_path) {
            Ok(r) => {
                assert!(!r.complete, "cut {cut}");
                assert!(r.samples.len() >= last_count, "cut {cut}");
                last_count = r.samples.len();
                for (a, b) in r.samples.iter().zip(&written.samples) {
                    assert_eq!(sample_bits(a), sample_bits(b), "cut {cut}");
                }
                assert!(r.note.is_some());
            }
            Err(ReadError::NotMcap { .. }) => assert!(cut < 8, "cut {cut}"),
            Err(e) => panic!("cut {cut}: {e}"),
        }
    }
    assert_eq!(last_count, written.samples.len());
}

#[test]
fn garbage_and_damaged_files_give_errors_or_notes_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("garbage.mcap");
    let mut rng = Rng::new(99);
    for len in [0usize, 3, 8, 9, 64, 1000, 100_000] {
        for with_magic in [false, true] {
            let mut bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            if with_magic && len >= 8 {
                bytes[..8].copy_from_slice(mcap::MAGIC);
            }
            std::fs::write(&path, &bytes).unwrap();
            if let Ok(r) = read_recording(&path) {
                assert!(!r.complete);
            }
        }
    }
    // A real file with bytes flipped here and there.
    let full_path = dir.path().join("real.mcap");
    write_synthetic(&full_path, 300, 5_000_000, &test_options(), true);
    let good = std::fs::read(&full_path).unwrap();
    for round in 0..200 {
        let mut bytes = good.clone();
        for _ in 0..(1 + round % 4) {
            let at = (rng.next_u64() as usize) % bytes.len();
            bytes[at] ^= 1 << (rng.next_u64() % 8);
        }
        std::fs::write(&path, &bytes).unwrap();
        let _ = read_recording(&path);
    }
}
