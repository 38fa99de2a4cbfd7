//! `attitude fuse INPUT -o OUTPUT`: the live fuser's filter over a file, without IPC, as fast as
//! the machine goes. MCAP or CSV in and out, by extension; an MCAP output is a complete
//! recording (samples, reference, attitudes, and metadata saying how it was made) that `verify`
//! and `eval` accept.

use super::{describe, filter_config, load_with, truncation_note, ConfigSource, Format};
use anyhow::{bail, Context, Result};
use fuser::filter::FilterConfig;
use logger::{RecorderOptions, Recording};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Refuses to write over the input (a typo that would destroy the recording).
pub fn refuse_overwriting_input(input: &Path, output: &Path) -> Result<()> {
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize()) {
        if a == b {
            bail!(
                "the output {} is the input: choose another file name",
                output.display()
            );
        }
    }
    Ok(())
}

/// Runs `attitude fuse`.
pub fn run(input: &Path, output: &Path, overrides: &fuser::service::Args) -> Result<()> {
    let out_format = Format::of(output)?;
    refuse_overwriting_input(input, output)?;
    // The recorded attitudes are recomputed, not read: only counted.
    let rec = load_with(input, logger::ReadOptions { attitudes: false })?;
    if let Some(note) = truncation_note(&rec) {
        eprintln!("note: {note}");
    }
    if rec.samples.is_empty() {
        bail!(
            "{} has no IMU samples to fuse (an estimate-only CSV?)",
            input.display()
        );
    }
    let (cfg, source) = filter_config(&rec, overrides)?;
    let start = Instant::now();
    let mut filter = cfg
        .build()
        .map_err(|e| anyhow::anyhow!("invalid filter configuration: {e}"))?;
    let attitudes = fuser::fuse_offline(filter.as_mut(), &rec.samples);
    let fused_s = start.elapsed().as_secs_f64();
    match out_format {
        Format::Mcap => {
            let metadata = output_metadata(&rec, &cfg, &source, overrides, "attitude fuse");
            let metadata: Vec<(&str, _)> = metadata.iter().map(|(k, v)| (*k, v.clone())).collect();
            logger::write_session(
                output,
                &offline_options(),
                &metadata,
                &rec.samples,
                &attitudes,
            )
            .with_context(|| format!("cannot write {}", output.display()))?;
        }
        Format::Csv => logger::csv::write_attitudes_csv(output, &attitudes)?,
    }
    let total_s = start.elapsed().as_secs_f64();
    let c = filter.counters();
    println!(
        "fused {} samples with {} [{}] → {}",
        attitudes.len(),
        describe(&cfg),
        origin(&source, overrides),
        output.display()
    );
    println!(
        "filter {:.3} s ({:.2} M samples/s); with writing {:.3} s; rejected {}, resets {}, gaps {}",
        fused_s,
        attitudes.len() as f64 / fused_s.max(1e-9) / 1e6,
        total_s,
        c.rejected,
        c.resets,
        c.gaps
    );
    Ok(())
}

/// Where the filter configuration came from, for people.
pub fn origin(source: &ConfigSource, overrides: &fuser::service::Args) -> &'static str {
    match (source, overrides.is_empty()) {
        (ConfigSource::Recording, true) => "as the input's fuser metadata records it",
        (ConfigSource::Recording, false) => "the input's recorded one, with the options given",
        (ConfigSource::Defaults, true) => "defaults: the input does not record one",
        (ConfigSource::Defaults, false) => "defaults with the options given",
    }
}

/// Recorder options for files written offline: no `fsync` per chunk (nothing is live to lose).
pub fn offline_options() -> RecorderOptions {
    RecorderOptions {
        sync_each_chunk: false,
        compression_level: 1,
        ..RecorderOptions::default()
    }
}

/// The metadata of a recording written by an offline tool: a `session` record naming the tool
/// and the input, the input's `imu-reader` record, and a `fuser` record with the filter and
/// every parameter exactly as the live fuser writes it (so `verify` rebuilds the same filter).
pub fn output_metadata(
    rec: &Recording,
    cfg: &FilterConfig,
    source: &ConfigSource,
    overrides: &fuser::service::Args,
    tool: &str,
) -> Vec<(&'static str, BTreeMap<String, String>)> {
    let mut session: BTreeMap<String, String> = [
        ("tool", tool.to_owned()),
        ("version", env!("CARGO_PKG_VERSION").to_owned()),
        ("input", rec.path.display().to_string()),
        ("input_complete", rec.complete.to_string()),
        ("filter_configuration", origin(source, overrides).to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    if let Some(note) = &rec.note {
        session.insert("input_note".to_owned(), note.clone());
    }
    let service_cfg = fuser::service::Config {
        filter: cfg.filter,
        paper: cfg.paper,
        ..fuser::service::Config::default()
    };
    let mut fuser_values =
        logger::writer::session_values(&fuser::service::session_json(&service_cfg));
    fuser_values.insert("mode".to_owned(), format!("offline ({tool})"));
    let mut out = vec![("session", session)];
    if let Some(reader) = rec.metadata.get("imu-reader") {
        out.push(("imu-reader", reader.clone()));
    }
    out.push(("fuser", fuser_values));
    out
}
