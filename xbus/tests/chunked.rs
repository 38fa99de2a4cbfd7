//! The wartek69 capture, which a real serial read() split at arbitrary
//! points, decodes identically however it is chunked.

use crate::common::*;
use proptest::prelude::*;
use xbus::{decode_mtdata2, Counters, Decoder};

const STREAM: &str = "wartek69-chunked/large_dump_chunked_stream.bin";

/// Feed `bytes` in chunks cut at `cuts` (sorted offsets); return the frames
/// (as payload copies), the counters and the bytes still pending.
fn decode_in_chunks(bytes: &[u8], cuts: &[usize]) -> (Vec<Vec<u8>>, Counters, usize) {
    let mut dec = Decoder::new();
    let mut frames = Vec::new();
    let mut prev = 0;
    for &c in cuts.iter().chain([&bytes.len()]) {
        let c = c.clamp(prev, bytes.len());
        dec.feed(&bytes[prev..c], |f| frames.push(f.payload.to_vec()));
        prev = c;
    }
    (frames, dec.counters(), dec.pending())
}

#[test]
fn the_chunked_stream_yields_42_frames_and_a_pending_tail() {
    let bytes = read(STREAM);
    let (frames, c, pending) = decode_in_chunks(&bytes, &[]);
    assert_eq!(frames.len(), 42);
    assert_eq!(c.frames_ok, 42);
    assert_eq!(c.checksum_failures, 0);
    assert_eq!(
        c.bytes_skipped, 2,
        "only the two leading junk bytes are skipped"
    );
    assert_eq!(c.resyncs, 1);
    assert_eq!(pending, 53, "the truncated last frame waits, uncounted");
    let counters: Vec<u16> = frames
        .iter()
        .map(|p| decode_mtdata2(p).unwrap().packet_counter.unwrap())
        .collect();
    for w in counters.windows(2) {
        assert_eq!(w[1], w[0].wrapping_add(1));
    }
    let s = decode_mtdata2(&frames[0]).unwrap();
    assert!(s.euler_deg.is_some() && s.delta_v_mps.is_some());
    assert!(s.free_acceleration_mps2.is_some() && s.status_word.is_some());
}

#[test]
fn the_original_read_sizes_give_the_same_frames() {
    let bytes = read(STREAM);
    let whole = decode_in_chunks(&bytes, &[]);
    assert_eq!(decode_in_chunks(&bytes, &[653, 653 + 1056]), whole);
}

#[test]
fn every_two_chunk_split_gives_the_same_frames() {
    let bytes = read(STREAM);
    let whole = decode_in_chunks(&bytes, &[]);
    for cut in 0..=bytes.len() {
        let got = decode_in_chunks(&bytes, &[cut]);
        assert_eq!(got, whole, "split at {cut}");
    }
}

#[test]
fn byte_at_a_time_gives_the_same_frames() {
    let bytes = read(STREAM);
    let cuts: Vec<usize> = (1..bytes.len()).collect();
    assert_eq!(
        decode_in_chunks(&bytes, &cuts),
        decode_in_chunks(&bytes, &[])
    );
}

#[test]
fn single_frame_plus_trailing_preamble_yields_one_frame() {
    let bytes = read("wartek69-chunked/single_frame_plus_trailing_preamble.bin");
    let (frames, c, pending) = decode_in_chunks(&bytes, &[]);
    assert_eq!(frames.len(), 1);
    assert_eq!(c.checksum_failures, 0);
    assert_eq!(c.bytes_skipped, 0);
    assert_eq!(pending, 1, "the lone 0xFA waits for more bytes");
}

proptest! {
    #[test]
    fn random_multi_chunk_splits_give_the_same_frames(mut cuts in prop::collection::vec(0usize..2953, 0..40)) {
        let bytes = read(STREAM);
        cuts.sort_unstable();
        prop_assert_eq!(decode_in_chunks(&bytes, &cuts), decode_in_chunks(&bytes, &[]));
    }
}
