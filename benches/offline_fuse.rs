//! Throughput of `attitude fuse` from MCAP and from CSV: the real binary on a generated
//! recording (the paper's simulation 2 at 2 kHz, with its live-style attitudes), streamed (the
//! default) and `--phased` (read all, filter, write: the reference), runs alternating so that
//! both see the same machine load; then the phases it is made of (read, filter, write) timed in
//! process by calling the command's own phases (`attitude::offline::fuse`), and the floors of
//! reading and writing (zstd alone).
//!
//! Run: `cargo bench --bench offline_fuse` (release build). `OFFLINE_BENCH_MINUTES` sets the
//! recording's length (default 10 min = 1.2 M samples); each case runs 5 times, medians printed.
//! `OFFLINE_BENCH_DIR` keeps the files there instead of in a temporary directory.
//! Target (issue 4): over 1 M samples/s from MCAP, i.e. an hour at 2 kHz in under 10 s.

use attitude::offline::{fuse, ConfigSource, FilterChoice};
use fuser::filter::FilterConfig;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use synthetic::{Profile, Synthetic, SyntheticConfig};

const RUNS: usize = 5;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn time<T>(f: impl FnOnce() -> T) -> (Duration, T) {
    let start = Instant::now();
    let out = f();
    (start.elapsed(), out)
}

fn report(what: &str, samples: usize, runs: Vec<Duration>) {
    let m = median(runs);
    println!(
        "{what:<44} median {:>8.3} s  {:>6.2} M samples/s",
        m.as_secs_f64(),
        samples as f64 / m.as_secs_f64() / 1e6
    );
}

fn fuse_binary(input: &Path, output: &Path, phased: bool) -> Duration {
    // Each case writes up to 440 MB; without this the kernel's write-back of the previous
    // case's output competes with the one being timed.
    // SAFETY: sync(2) takes no arguments and cannot fail.
    unsafe { libc::sync() };
    let (d, status) = time(|| {
        Command::new(env!("CARGO_BIN_EXE_attitude"))
            .args([
                "fuse".as_ref(),
                input.as_os_str(),
                "-o".as_ref(),
                output.as_os_str(),
            ])
            .args(phased.then_some("--phased"))
            .env("RUST_LOG", "warn")
            .stdout(std::process::Stdio::null())
            .status()
    });
    match status {
        Ok(s) if s.success() => d,
        other => panic!("attitude fuse failed: {other:?}"),
    }
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is ignored (one bench here).
    let minutes: f64 = std::env::var("OFFLINE_BENCH_MINUTES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10.0);
    // OFFLINE_BENCH_DIR keeps the inputs and outputs there (to profile the binary by hand);
    // by default they go to a temporary directory removed at the end.
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir_path = std::env::var_os("OFFLINE_BENCH_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| tmp.path().to_owned());
    std::fs::create_dir_all(&dir_path).expect("bench dir");
    let mcap_in = dir_path.join("in.mcap");
    let csv_in = dir_path.join("in.csv");

    let cfg = SyntheticConfig {
        profile: Profile::PaperSim2,
        rate_hz: Some(2000.0),
        duration_s: minutes * 60.0,
        realtime: false,
        ..Default::default()
    };
    let samples: Vec<_> = Synthetic::new(&cfg).expect("synthetic").collect();
    let filter_cfg = FilterConfig::default();
    let mut filter = filter_cfg.build().expect("filter");
    let attitudes = fuser::fuse_offline(filter.as_mut(), &samples);
    let fuser_meta = recording::writer::session_values(&fuser::service::session_json(
        &fuser::service::Config::default(),
    ));
    // The input is written as `attitude fuse` writes its outputs.
    let options = fuse::offline_options();
    recording::write_session(
        &mcap_in,
        &options,
        &[("fuser", fuser_meta)],
        &samples,
        &attitudes,
    )
    .expect("write input");
    recording::csv::write_samples_csv(&csv_in, &samples, &|_| None).expect("write csv");
    let n = samples.len();
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
    println!(
        "input: {n} samples ({minutes} min at 2 kHz); {:.0} MB MCAP, {:.0} MB CSV",
        size(&mcap_in),
        size(&csv_in)
    );

    // The real command, end to end (process start, read, filter, write), streamed and phased
    // runs alternating.
    for (input, out) in [
        (&mcap_in, "out.csv"),
        (&mcap_in, "out.mcap"),
        (&csv_in, "out2.csv"),
        (&csv_in, "out2.mcap"),
    ] {
        let output = dir_path.join(out);
        let (mut streamed, mut phased) = (Vec::new(), Vec::new());
        for _ in 0..RUNS {
            streamed.push(fuse_binary(input, &output, false));
            phased.push(fuse_binary(input, &output, true));
        }
        let name = format!(
            "attitude fuse {} -o {}",
            input.file_name().unwrap_or_default().to_string_lossy(),
            out
        );
        let ratio = median(phased.clone()).as_secs_f64() / median(streamed.clone()).as_secs_f64();
        report(&name, n, streamed);
        report(&format!("{name} --phased"), n, phased);
        println!("{:<44} {ratio:.2}× faster streamed", "");
    }

    // The phases: the phased form's own functions, then the reader's variants around them.
    let runs = (0..RUNS)
        .map(|_| {
            let (d, (_, read)) = time(|| fuse::read_input(&mcap_in).expect("read"));
            assert_eq!(read.len(), n);
            d
        })
        .collect();
    report("  fuse::read_input (MCAP, samples only)", n, runs);
    let runs = (0..RUNS)
        .map(|_| time(|| fuse::read_input(&csv_in).expect("read csv")).0)
        .collect();
    report("  fuse::read_input (CSV)", n, runs);
    let runs = (0..RUNS)
        .map(|_| time(|| fuse::fuse_samples(&filter_cfg, &samples).expect("fuse")).0)
        .collect();
    report("  fuse::fuse_samples (paper filter)", n, runs);
    let (input, _) = fuse::read_input(&mcap_in).expect("read");
    let out = dir_path.join("phase.mcap");
    let runs = (0..RUNS)
        .map(|_| {
            // SAFETY: sync(2) takes no arguments and cannot fail.
            unsafe { libc::sync() };
            let write = || {
                fuse::write_mcap(
                    &out,
                    &input,
                    &samples,
                    &attitudes,
                    &filter_cfg,
                    &ConfigSource::Recording,
                    &FilterChoice::default(),
                )
                .expect("write")
            };
            time(write).0
        })
        .collect();
    report("  fuse::write_mcap", n, runs);
    let mut runs = Vec::new();
    for _ in 0..RUNS {
        let (d, rec) = time(|| recording::read_recording(&mcap_in).expect("read"));
        assert_eq!(rec.samples.len(), n);
        runs.push(d);
    }
    report("  read_recording (MCAP: samples + attitudes)", n, runs);
    // The offline chunk writer and the mcap crate's writer, runs alternating.
    let (mut ours, mut crates) = (Vec::new(), Vec::new());
    for _ in 0..RUNS {
        // SAFETY: sync(2) takes no arguments and cannot fail.
        unsafe { libc::sync() };
        ours.push(
            time(|| {
                recording::write_session(&out, &options, &[], &samples, &attitudes).expect("w")
            })
            .0,
        );
        // SAFETY: as above.
        unsafe { libc::sync() };
        crates.push(
            time(|| {
                recording::writer::write_session_with_mcap_writer(
                    &out,
                    &options,
                    &[],
                    &samples,
                    &attitudes,
                )
                .expect("w")
            })
            .0,
        );
    }
    let ratio = median(crates.clone()).as_secs_f64() / median(ours.clone()).as_secs_f64();
    report("  write_session (MCAP, zstd level 1)", n, ours);
    report("  write_session_with_mcap_writer", n, crates);
    println!("{:<44} {ratio:.2}× faster with the chunk writer", "");
    let runs = (0..RUNS)
        .map(|_| time(|| compress_every_chunk(&mcap_in, options.compression_level)).0)
        .collect();
    report("  floor: zstd-compress every chunk, 1 thread", n, runs);
    let out = dir_path.join("phase.csv");
    let runs = (0..RUNS)
        .map(|_| time(|| recording::csv::write_attitudes_csv(&out, &attitudes).expect("w")).0)
        .collect();
    report("  write_attitudes_csv", n, runs);
    let runs = (0..RUNS)
        .map(|_| time(|| decompress_every_chunk(&mcap_in)).0)
        .collect();
    report("  floor: zstd-decompress every chunk, 1 thread", n, runs);
}

/// The compressed chunks of the MCAP file `bytes`, with their uncompressed sizes: the top-level
/// records walked by their lengths up to the footer.
fn chunks(bytes: &[u8]) -> Vec<(usize, &[u8])> {
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
    let (mut pos, mut out) = (8, Vec::new());
    while pos + 9 <= bytes.len() {
        let (opcode, len) = (bytes[pos], u64_at(pos + 1) as usize);
        let body = &bytes[pos + 9..pos + 9 + len];
        if opcode == 0x06 {
            let uncompressed = u64::from_le_bytes(body[16..24].try_into().expect("8")) as usize;
            let name_len = u32::from_le_bytes(body[28..32].try_into().expect("4")) as usize;
            out.push((uncompressed, &body[32 + name_len + 8..]));
        }
        if opcode == 0x02 {
            break; // the footer
        }
        pos += 9 + len;
    }
    out
}

/// Decompresses every chunk of `path` on one thread and nothing else: what reading an MCAP
/// file costs at the least.
fn decompress_every_chunk(path: &Path) -> usize {
    let bytes = std::fs::read(path).expect("read input");
    let mut d = zstd::bulk::Decompressor::new().expect("zstd");
    let mut out = Vec::new();
    let mut total = 0;
    for (uncompressed, data) in chunks(&bytes) {
        out.clear();
        out.reserve(uncompressed);
        total += d.decompress_to_buffer(data, &mut out).expect("zstd chunk");
    }
    total
}

/// Decompresses every chunk of `path` and compresses it again at `level` in one call, on one
/// thread, timing only the compression: what writing the chunks costs at the least.
fn compress_every_chunk(path: &Path, level: u32) -> Duration {
    let bytes = std::fs::read(path).expect("read input");
    let mut d = zstd::bulk::Decompressor::new().expect("zstd");
    let mut c = zstd::bulk::Compressor::new(level as i32).expect("zstd");
    let (mut raw, mut packed) = (Vec::new(), Vec::new());
    let mut spent = Duration::ZERO;
    for (uncompressed, data) in chunks(&bytes) {
        raw.clear();
        raw.reserve(uncompressed);
        d.decompress_to_buffer(data, &mut raw).expect("zstd chunk");
        packed.clear();
        packed.reserve(zstd::compress_bound(raw.len()));
        let (t, r) = time(|| c.compress_to_buffer(&raw, &mut packed));
        r.expect("zstd compress");
        spent += t;
    }
    spent
}
