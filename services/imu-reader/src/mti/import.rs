//! `attitude import xbus`: a raw byte dump of an MTi's serial stream, or an MT Manager `.mtb`
//! log (a header, then Xbus messages), into a recording with the channels of a live session.
//!
//! The bytes go through the live source's decode path ([`xbus::Decoder`], then
//! [`SampleDecoder`]); a header or any other bytes that are not checked frames are skipped and
//! counted. A Configuration message in the stream (MT Manager writes one) gives the layout of
//! legacy MTData; a ProductCode gives the SampleTimeFine wrap. Samples have no host read time
//! (`t_host_ns` 0); MCAP `log_time` is the import time plus the sample's device time since the
//! first sample.
//!
//! ```no_run
//! use imu_reader::mti::import::{import_xbus, ImportOptions};
//! let report = import_xbus("dump.bin".as_ref(), "session.mcap".as_ref(), &ImportOptions::default())?;
//! println!("{} samples, {} checksum errors", report.samples, report.checksum_errors);
//! # Ok::<(), imu_reader::mti::import::ImportError>(())
//! ```

use crate::mti::decode::SampleDecoder;
use crate::mti::session::describe_outputs;
use crate::mti::StfWrap;
use recording::writer::{Recorder, RecorderOptions, WriteError};
use shared::time::realtime_ns;
use shared::{Health, ProcessRole};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use xbus::{messages, mid, Decoder};

/// How to import.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportOptions {
    /// Where SampleTimeFine wraps (auto: by the ProductCode in the stream, else 2³²).
    pub sample_time_wrap: StfWrap,
}

/// What an import did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ImportReport {
    /// Bytes read.
    pub bytes: u64,
    /// Checked frames.
    pub frames: u64,
    /// Candidate frames with a bad checksum.
    pub checksum_errors: u64,
    /// Times the decoder lost and regained sync.
    pub resyncs: u64,
    /// Bytes that were not part of a frame (a header, junk, a truncated last frame).
    pub skipped_bytes: u64,
    /// Samples written.
    pub samples: u64,
    /// Data messages that were not samples (GNSS only).
    pub not_samples: u64,
    /// Jumps in the PacketCounter (or time).
    pub gaps: u64,
    /// Samples those jumps lost.
    pub lost_samples: u64,
}

/// What can go wrong importing.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The input could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The input.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The input holds no sample.
    #[error(
        "{path} holds no MTi samples ({frames} Xbus frames, {bytes} bytes): is it a raw MTi \
         serial dump or an MT Manager .mtb log?"
    )]
    NoSamples {
        /// The input.
        path: PathBuf,
        /// Frames found.
        frames: u64,
        /// Its size.
        bytes: u64,
    },
    /// Writing the recording failed.
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// What the stream says about its device.
#[derive(Debug, Default)]
struct StreamFacts {
    product_code: Option<String>,
    device_id: Option<u64>,
    outputs: Option<String>,
}

fn scan_facts(bytes: &[u8]) -> StreamFacts {
    let mut facts = StreamFacts::default();
    let mut dec = Decoder::new().with_bid_check(true);
    dec.feed(bytes, |f| match f.mid {
        mid::PRODUCT_CODE => {
            if let Ok(p) = messages::parse_product_code(f.payload) {
                facts.product_code = Some(p.to_owned());
            }
        }
        mid::DEVICE_ID => facts.device_id = messages::parse_device_id(f.payload).ok(),
        mid::SET_OUTPUT_CONFIGURATION_ACK => {
            if let Ok(c) = messages::parse_output_configuration(f.payload) {
                if !c.is_empty() {
                    facts.outputs = Some(describe_outputs(c.as_slice()));
                }
            }
        }
        _ => {}
    });
    facts
}

/// Imports `input` into a new recording at `output` (module docs).
pub fn import_xbus(
    input: &Path,
    output: &Path,
    options: &ImportOptions,
) -> Result<ImportReport, ImportError> {
    let bytes = std::fs::read(input).map_err(|source| ImportError::Read {
        path: input.to_owned(),
        source,
    })?;
    let facts = scan_facts(&bytes);
    let modulus = options
        .sample_time_wrap
        .modulus(facts.product_code.as_deref());
    let mut samples = SampleDecoder::new(modulus);
    // As the live session: only BID 0xFF / 0x01, fewer false frames in a header.
    let mut frames = Decoder::new().with_bid_check(true);
    let mut decoded = Vec::new();
    // Chunked like serial reads, so memory stays bounded by the decoder, not the file.
    for chunk in bytes.chunks(4096) {
        frames.feed(chunk, |f| {
            if let Some(d) = samples.on_frame(f.mid, f.payload, 0) {
                decoded.push(d);
            }
        });
    }
    let c = frames.counters();
    let mut report = ImportReport {
        bytes: bytes.len() as u64,
        frames: c.frames_ok,
        checksum_errors: c.checksum_failures,
        resyncs: c.resyncs,
        // Bytes of a partial frame left at the end count as skipped too.
        skipped_bytes: c.bytes_skipped + frames.pending() as u64,
        not_samples: samples.stats().not_samples,
        ..ImportReport::default()
    };
    if decoded.is_empty() {
        return Err(ImportError::NoSamples {
            path: input.to_owned(),
            frames: report.frames,
            bytes: report.bytes,
        });
    }

    let mut rec = Recorder::create(output, &RecorderOptions::default())?;
    let start = realtime_ns();
    let session: BTreeMap<String, String> = [
        ("source", "import xbus".to_owned()),
        ("input", input.display().to_string()),
        ("imported_at_ns", start.to_string()),
        ("importer_version", env!("CARGO_PKG_VERSION").to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    rec.write_metadata("session", session)?;
    let mut reader_meta: BTreeMap<String, String> = [
        ("source", "mti (imported Xbus stream)".to_owned()),
        ("input", input.display().to_string()),
        (
            "mag_unit",
            "a.u. (arbitrary units: the MTi normalises the field to 1 at the site of its magnetic field mapping)"
                .to_owned(),
        ),
        ("sample_time_wrap_ticks", modulus.to_string()),
        ("t_host_ns", "0: a file has no host read time".to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    if let Some(p) = &facts.product_code {
        reader_meta.insert("product_code".into(), p.clone());
    }
    if let Some(id) = facts.device_id {
        reader_meta.insert("device_id".into(), format!("{id:08X}"));
    }
    if let Some(o) = &facts.outputs {
        reader_meta.insert("output_configuration".into(), o.clone());
    }
    if let Some(l) = samples.legacy() {
        reader_meta.insert(
            "legacy_layout".into(),
            format!("mode 0x{:04X} settings 0x{:08X}", l.mode.0, l.settings.0),
        );
    }
    rec.write_metadata("imu-reader", reader_meta)?;

    let t0 = decoded.first().map_or(0, |d| d.sample.t_device_ns);
    let mut seq = 0u64;
    let mut last_log = start;
    for d in &decoded {
        if d.lost_before > 0 {
            report.gaps += 1;
            report.lost_samples += d.lost_before;
            seq += d.lost_before;
        }
        let mut s = d.sample;
        s.seq = seq;
        seq += 1;
        // Device time can step back (GNSS-era quirks); keep log time monotonic.
        last_log = last_log.max(start.saturating_add(s.t_device_ns.saturating_sub(t0)));
        rec.write_imu(&s, last_log)?;
        report.samples += 1;
    }
    let mut health = Health::new(ProcessRole::ImuReader);
    health.samples_in = report.samples;
    health.samples_out = report.samples;
    health.gaps = report.gaps;
    health.lost_samples = report.lost_samples;
    health.frames = report.frames;
    health.checksum_errors = report.checksum_errors;
    health.resyncs = report.resyncs;
    health.final_report = 1;
    health.t_host_ns = last_log;
    rec.write_health(&health, last_log)?;
    rec.finish()?;
    Ok(report)
}
