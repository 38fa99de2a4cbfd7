//! `attitude import csv FILE -o session.mcap` and `attitude export FILE.mcap -o FILE.csv`.
//!
//! An import makes a recording of the CSV's samples (and of its `est_…` estimates, if any); an
//! export writes one row per sample with the input columns and, where an attitude was recorded
//! for it, the estimate columns, so the CSV can be fused or imported again.

use super::fuse::{offline_options, refuse_overwriting_input};
use super::{load, truncation_note, Format};
use anyhow::{bail, Context, Result};
use shared::seq::Sessions;
use shared::Attitude;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Runs `attitude import csv`.
pub fn import_csv(input: &Path, output: &Path) -> Result<()> {
    if Format::of(output)? != Format::Mcap {
        bail!(
            "the output of an import must be an .mcap file, not {}",
            output.display()
        );
    }
    refuse_overwriting_input(input, output)?;
    let data = recording::csv::read_csv(input)?;
    if data.samples.is_empty() {
        bail!(
            "{} has no IMU samples (no gyr_*/acc_* columns): nothing to import",
            input.display()
        );
    }
    let session: BTreeMap<String, String> = [
        ("tool", "attitude import csv".to_owned()),
        ("version", env!("CARGO_PKG_VERSION").to_owned()),
        ("input", input.display().to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    recording::write_session(
        output,
        &offline_options(),
        &[("session", session)],
        &data.samples,
        &data.attitudes,
    )
    .with_context(|| format!("cannot write {}", output.display()))?;
    println!(
        "imported {} samples and {} estimates from {} → {}",
        data.samples.len(),
        data.attitudes.len(),
        input.display(),
        output.display()
    );
    Ok(())
}

/// Runs `attitude export`.
pub fn export(input: &Path, output: &Path) -> Result<()> {
    if Format::of(output)? != Format::Csv {
        bail!(
            "the output of an export must be a .csv file, not {}",
            output.display()
        );
    }
    refuse_overwriting_input(input, output)?;
    let rec = load(input)?;
    if let Some(note) = truncation_note(&rec) {
        eprintln!("note: {note}");
    }
    if rec.samples.is_empty() {
        bail!("{} has no IMU samples to export", input.display());
    }
    // By seq within a session: a recording with a restarted reader holds each seq twice.
    let mut sessions = Sessions::default();
    let by_seq: HashMap<(u32, u64), Attitude> = rec
        .attitudes
        .iter()
        .map(|a| (sessions.key(a.seq), *a))
        .collect();
    let sample_sessions = std::cell::Cell::new(Sessions::default());
    let matched = std::cell::Cell::new(0usize);
    recording::csv::write_samples_csv(output, &rec.samples, &|s| {
        let mut sessions = sample_sessions.get();
        let key = sessions.key(s.seq);
        sample_sessions.set(sessions);
        let estimate = by_seq.get(&key).copied();
        matched.set(matched.get() + usize::from(estimate.is_some()));
        estimate
    })?;
    println!(
        "exported {} samples ({} with an estimate) from {} → {}",
        rec.samples.len(),
        matched.get(),
        input.display(),
        output.display()
    );
    Ok(())
}
