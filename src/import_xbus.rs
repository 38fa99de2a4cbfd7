//! `attitude import xbus FILE -o session.mcap`: thin glue over
//! `imu_reader::mti::import::import_xbus`, which does the work.

use anyhow::Context;
use imu_reader::mti::import::{import_xbus, ImportOptions};
use imu_reader::mti::MtiConfig;
use std::path::Path;

/// Imports `file` into `output` and prints what was found.
pub fn run(file: &Path, output: &Path, mti: &MtiConfig) -> anyhow::Result<()> {
    let options = ImportOptions {
        sample_time_wrap: mti.sample_time_wrap,
    };
    let r = import_xbus(file, output, &options)
        .with_context(|| format!("cannot import {}", file.display()))?;
    println!(
        "imported {}: {} samples ({} gaps, {} lost) from {} frames; {} checksum errors, {} \
         resyncs, {} bytes skipped, {} non-sample messages → {}",
        file.display(),
        r.samples,
        r.gaps,
        r.lost_samples,
        r.frames,
        r.checksum_errors,
        r.resyncs,
        r.skipped_bytes,
        r.not_samples,
        output.display()
    );
    Ok(())
}
