//! Arbitrary bytes as a recording: the linear reader (the hand chunk walker, the mcap crate's
//! fallback, truncation handling) and the metadata scan must return or fail, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::io::Write;

fuzz_target!(|data: &[u8]| {
    // The readers take a path: a file in /dev/shm keeps it off the disk.
    let path = std::env::temp_dir().join(format!("recording-fuzz-{}.mcap", std::process::id()));
    let Ok(mut f) = std::fs::File::create(&path) else {
        return;
    };
    if f.write_all(data).is_err() {
        return;
    }
    drop(f);
    for attitudes in [true, false] {
        if let Ok(rec) = recording::read_recording_with(&path, recording::ReadOptions { attitudes }) {
            assert!(rec.recovered_bytes <= rec.total_bytes.max(8));
        }
    }
    let _ = recording::reader::read_metadata(&path);
});
