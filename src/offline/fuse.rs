//! `attitude fuse INPUT -o OUTPUT`: the live fuser's filter over a file, without IPC, as fast as
//! the machine goes. MCAP or CSV in and out, by extension; an MCAP output is a complete
//! recording (samples, reference, attitudes, and metadata saying how it was made) that `verify`
//! and `eval` accept.

use super::{describe, filter_config, load, load_with, pipeline, truncation_note, FilterChoice};
use super::{ConfigSource, Format};
use anyhow::{bail, Context, Result};
use fuser::filter::FilterConfig;
use recording::{RecorderOptions, Recording};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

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

/// How `attitude fuse` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Read, filter and write overlap (see [`super::pipeline`]). The default.
    #[default]
    Streamed,
    /// Read everything, then filter, then write: the simple form, kept as the reference the
    /// streamed one is tested and measured against.
    Phased,
}

/// Runs `attitude fuse`.
pub fn run(input: &Path, output: &Path, overrides: &FilterChoice, mode: Mode) -> Result<()> {
    let out_format = Format::of(output)?;
    refuse_overwriting_input(input, output)?;
    let start = Instant::now();
    let done = match mode {
        Mode::Streamed => run_streamed(input, output, out_format, overrides)?,
        Mode::Phased => None,
    };
    let done = match done {
        Some(done) => done,
        None => run_phased(input, output, out_format, overrides)?,
    };
    let total_s = start.elapsed().as_secs_f64();
    let fused_s = done.filter_time.as_secs_f64();
    let c = done.counters;
    println!(
        "fused {} samples with {} [{}] → {}",
        done.estimates,
        describe(&done.cfg),
        origin(&done.source, overrides),
        output.display()
    );
    println!(
        "filter {:.3} s ({:.2} M samples/s); with reading and writing {:.3} s; rejected {}, \
         resets {}, gaps {}",
        fused_s,
        done.estimates as f64 / fused_s.max(1e-9) / 1e6,
        total_s,
        c.rejected,
        c.resets,
        c.gaps
    );
    Ok(())
}

/// What a run did, for the report.
struct Done {
    estimates: usize,
    cfg: FilterConfig,
    source: ConfigSource,
    counters: fuser::filter::FilterCounters,
    filter_time: Duration,
}

fn no_samples(input: &Path) -> anyhow::Error {
    anyhow::anyhow!(
        "{} has no IMU samples to fuse (an estimate-only CSV?)",
        input.display()
    )
}

fn build(cfg: &FilterConfig) -> Result<Box<dyn fuser::filter::Filter>> {
    cfg.build()
        .map_err(|e| anyhow::anyhow!("invalid filter configuration: {e}"))
}

/// Read everything, filter, write.
fn run_phased(
    input: &Path,
    output: &Path,
    out_format: Format,
    overrides: &FilterChoice,
) -> Result<Done> {
    let rec = read_input(input)?;
    if let Some(note) = truncation_note(&rec) {
        eprintln!("note: {note}");
    }
    if rec.samples.is_empty() {
        return Err(no_samples(input));
    }
    let (cfg, source) = filter_config(&rec, overrides)?;
    let start = Instant::now();
    let (attitudes, counters) = fuse_samples(&cfg, &rec.samples)?;
    let filter_time = start.elapsed();
    match out_format {
        Format::Mcap => write_mcap(
            output,
            &rec,
            &rec.samples,
            &attitudes,
            &cfg,
            &source,
            overrides,
        )?,
        Format::Csv => recording::csv::write_attitudes_csv(output, &attitudes)?,
    }
    Ok(Done {
        estimates: attitudes.len(),
        cfg,
        source,
        counters,
        filter_time,
    })
}

/// The phased form's read: the input's samples and metadata. The recorded attitudes are
/// recomputed, not read (only counted).
pub fn read_input(input: &Path) -> Result<Recording> {
    load_with(input, recording::ReadOptions { attitudes: false })
}

/// The phased form's filtering: `cfg`'s filter over every sample, one estimate each, and the
/// filter's counters at the end.
pub fn fuse_samples(
    cfg: &FilterConfig,
    samples: &[shared::ImuSample],
) -> Result<(Vec<shared::Attitude>, fuser::filter::FilterCounters)> {
    let mut filter = build(cfg)?;
    let attitudes = fuser::fuse_offline(filter.as_mut(), samples);
    Ok((attitudes, filter.counters()))
}

/// Read, filter and write at once (see [`super::pipeline`]). `None` when the configuration
/// the full read found differs from the one the quick look at the metadata found (metadata
/// inside a chunk): the caller then runs the phased form, which reads it all first.
fn run_streamed(
    input: &Path,
    output: &Path,
    out_format: Format,
    overrides: &FilterChoice,
) -> Result<Option<Done>> {
    let in_format = Format::of(input)?;
    // The filter must be known before the first sample: an MCAP input's metadata is found
    // first without decompressing anything; a CSV input is read whole (its parsing is the
    // slow part, and its rows come after a header that decides their meaning).
    let (head, csv_samples) = match in_format {
        Format::Mcap => {
            let metadata = recording::read_metadata(input)?;
            let head = Recording {
                path: input.to_owned(),
                metadata,
                ..Recording::default()
            };
            (head, None)
        }
        Format::Csv => {
            let mut rec = load(input)?;
            if rec.samples.is_empty() {
                return Err(no_samples(input));
            }
            let samples = std::mem::take(&mut rec.samples);
            (rec, Some(samples))
        }
    };
    let (cfg, source) = filter_config(&head, overrides)?;
    let mut filter = build(&cfg)?;
    let sink = match out_format {
        Format::Csv => pipeline::Sink::Csv {
            partial: pipeline::partial_path(output),
            final_path: output.to_owned(),
        },
        Format::Mcap => pipeline::Sink::Memory,
    };
    let (rec, outcome) = match csv_samples {
        None => pipeline::run(
            filter.as_mut(),
            |tx| {
                let options = recording::ReadOptions { attitudes: false };
                Ok(recording::read_recording_streamed(
                    input,
                    options,
                    &mut pipeline::forward(&tx),
                )?)
            },
            &sink,
        )?,
        Some(samples) => {
            let (_, outcome) = pipeline::run(
                filter.as_mut(),
                |tx| {
                    pipeline::send_in_batches(&samples, &tx);
                    Ok(())
                },
                &sink,
            )?;
            (head, outcome)
        }
    };
    let discard = |sink: &pipeline::Sink| {
        if let pipeline::Sink::Csv { partial, .. } = sink {
            let _ = std::fs::remove_file(partial);
        }
    };
    // (An error rebuilding it is the phased form's to report.)
    let same_filter = filter_config(&rec, overrides).is_ok_and(|(c, _)| c == cfg);
    if !same_filter {
        discard(&sink);
        tracing::info!("the recording's configuration is not where expected: reading it whole");
        return Ok(None);
    }
    if let Some(note) = truncation_note(&rec) {
        eprintln!("note: {note}");
    }
    if outcome.estimates == 0 {
        discard(&sink);
        return Err(no_samples(input));
    }
    if out_format == Format::Mcap {
        write_mcap(
            output,
            &rec,
            &outcome.samples,
            &outcome.attitudes,
            &cfg,
            &source,
            overrides,
        )?;
    }
    pipeline::commit(&sink)?;
    Ok(Some(Done {
        estimates: outcome.estimates,
        cfg,
        source,
        counters: filter.counters(),
        filter_time: outcome.filter_time,
    }))
}

/// Writes the complete MCAP output: metadata saying how it was made, samples, estimates.
pub fn write_mcap(
    output: &Path,
    rec: &Recording,
    samples: &[shared::ImuSample],
    attitudes: &[shared::Attitude],
    cfg: &FilterConfig,
    source: &ConfigSource,
    overrides: &FilterChoice,
) -> Result<()> {
    let metadata = output_metadata(rec, cfg, source, overrides, "attitude fuse");
    let metadata: Vec<(&str, _)> = metadata.iter().map(|(k, v)| (*k, v.clone())).collect();
    recording::write_session(output, &offline_options(), &metadata, samples, attitudes)
        .with_context(|| format!("cannot write {}", output.display()))?;
    Ok(())
}

/// Where the filter configuration came from, for people.
pub fn origin(source: &ConfigSource, overrides: &FilterChoice) -> &'static str {
    match (source, overrides.options.is_empty()) {
        (ConfigSource::ConfigFile, true) => "the [fuser] section of the --config file",
        (ConfigSource::ConfigFile, false) => {
            "the [fuser] section of the --config file, with the options given"
        }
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
    overrides: &FilterChoice,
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
    let fuser_json = serde_json::Value::Object(fuser::filter::session_object(cfg)).to_string();
    let mut fuser_values = recording::writer::session_values(&fuser_json);
    fuser_values.insert("mode".to_owned(), format!("offline ({tool})"));
    let mut out = vec![("session", session)];
    if let Some(reader) = rec.metadata.get("imu-reader") {
        out.push(("imu-reader", reader.clone()));
    }
    out.push(("fuser", fuser_values));
    out
}
