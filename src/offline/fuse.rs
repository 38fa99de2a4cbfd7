//! `attitude fuse INPUT -o OUTPUT`: the live fuser's filter over a file, without IPC, as fast as
//! the machine goes. MCAP or CSV in and out, by extension; an MCAP output is a complete
//! recording (samples, reference, attitudes, and metadata saying how it was made) that `verify`
//! and `eval` accept. Streamed in bounded memory: read, filter and write overlap, and only the
//! batches in flight are held.

use super::output::Pending;
use super::{describe, filter_config, input_metadata, pipeline, report_input, FilterChoice};
use super::{stream_input, ConfigSource, Format};
use anyhow::{Context, Result};
use fuser::filter::FilterConfig;
use recording::csv::EstimateCsvWriter;
use recording::offline_writer::OfflineWriter;
use recording::{Batch, RecorderOptions, Recording};
use shared::{Attitude, ImuSample};
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;
use std::time::{Duration, Instant};

pub use super::output::refuse_overwriting_input;

/// How `attitude fuse` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Read, filter and write overlap (see [`super::pipeline`]). The default.
    #[default]
    Streamed,
    /// Read everything, then filter, then write: the simple form, kept as the reference the
    /// streamed one is tested and measured against (its memory grows with the input).
    Phased,
}

/// Runs `attitude fuse`; `allow_damaged` accepts an input with damaged chunks.
pub fn run(
    input: &Path,
    output: &Path,
    overrides: &FilterChoice,
    mode: Mode,
    allow_damaged: bool,
) -> Result<()> {
    let out_format = Format::of(output)?;
    Format::of(input)?;
    refuse_overwriting_input(input, output)?;
    let start = Instant::now();
    let done = match mode {
        Mode::Streamed => run_streamed(input, output, out_format, overrides, allow_damaged)?,
        Mode::Phased => None,
    };
    let done = match done {
        Some(done) => done,
        None => run_phased(input, output, out_format, overrides, allow_damaged)?,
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
         resets {}, gaps {}, time jumps {}",
        fused_s,
        done.estimates as f64 / fused_s.max(1e-9) / 1e6,
        total_s,
        c.rejected,
        c.resets,
        c.gaps,
        c.time_jumps
    );
    if c.time_jumps > 0 {
        eprintln!(
            "warning: the device time jumped {} time(s) (beyond limits.max_gap_s = {} s, or \
             back): each a new time base, the attitude kept",
            c.time_jumps, done.cfg.limits.max_gap_s
        );
    }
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
    cfg.build().context("invalid filter configuration")
}

/// Where the estimates go: an estimate CSV, or a complete MCAP recording.
enum Output {
    Csv(EstimateCsvWriter),
    Mcap(Box<OfflineWriter>),
}

impl Output {
    /// Creates `path` (the pending file) for `format`; an MCAP one starts with the metadata
    /// known before the read (the filter, the input's reader).
    fn create(
        path: &Path,
        format: Format,
        input_metadata: &BTreeMap<String, BTreeMap<String, String>>,
        cfg: &FilterConfig,
    ) -> Result<Self> {
        Ok(match format {
            Format::Csv => Output::Csv(EstimateCsvWriter::create(path)?),
            Format::Mcap => {
                let mut w = OfflineWriter::create(path, &offline_options())
                    .with_context(|| format!("cannot write {}", path.display()))?;
                for (name, values) in head_metadata(input_metadata, cfg, "attitude fuse") {
                    w.write_metadata(name, &values)?;
                }
                Output::Mcap(Box::new(w))
            }
        })
    }

    /// Writes a batch of samples and their estimates (one each, in order).
    fn write(&mut self, samples: &[ImuSample], estimates: &[Attitude]) -> Result<()> {
        match self {
            Output::Csv(w) => w.write(estimates)?,
            Output::Mcap(w) => {
                for (s, a) in samples.iter().zip(estimates) {
                    w.write_imu(s, s.t_device_ns)?;
                    w.write_attitude(a, a.t_device_ns)?;
                }
            }
        }
        Ok(())
    }

    /// Finishes the file; an MCAP one ends with the `session` record, which says whether the
    /// input was complete (known only now).
    fn finish(self, session: BTreeMap<String, String>) -> Result<()> {
        match self {
            Output::Csv(w) => w.finish()?,
            Output::Mcap(mut w) => {
                w.write_metadata("session", &session)?;
                w.finish()?;
            }
        }
        Ok(())
    }
}

/// Read everything, filter, write.
fn run_phased(
    input: &Path,
    output: &Path,
    out_format: Format,
    overrides: &FilterChoice,
    allow_damaged: bool,
) -> Result<Done> {
    let (rec, samples) = read_input(input)?;
    report_input(&rec, allow_damaged)?;
    if samples.is_empty() {
        return Err(no_samples(input));
    }
    let (cfg, source) = filter_config(&rec, overrides)?;
    let start = Instant::now();
    let (attitudes, counters) = fuse_samples(&cfg, &samples)?;
    let filter_time = start.elapsed();
    let pending = Pending::new(output);
    let mut out = Output::create(pending.path(), out_format, &rec.metadata, &cfg)?;
    out.write(&samples, &attitudes)?;
    out.finish(session_metadata(&rec, &source, overrides, "attitude fuse"))?;
    pending.commit()?;
    Ok(Done {
        estimates: attitudes.len(),
        cfg,
        source,
        counters,
        filter_time,
    })
}

/// The phased form's read: the input's samples and what describes it. The recorded attitudes
/// are recomputed, not read (only counted).
pub fn read_input(input: &Path) -> Result<(Recording, Vec<ImuSample>)> {
    let mut samples = Vec::new();
    let mut rec = stream_input(
        input,
        recording::ReadOptions { attitudes: false },
        &mut |b: Batch| {
            samples.extend(b.samples);
            ControlFlow::Continue(())
        },
    )?;
    if rec.metadata.is_empty() {
        rec.metadata = input_metadata(input)?;
    }
    Ok((rec, samples))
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
    allow_damaged: bool,
) -> Result<Option<Done>> {
    // The filter must be known before the first sample: an MCAP input's metadata is found
    // first without decompressing anything.
    let head = Recording {
        path: input.to_owned(),
        metadata: input_metadata(input)?,
        ..Recording::default()
    };
    let (cfg, source) = filter_config(&head, overrides)?;
    let mut filter = build(&cfg)?;
    let pending = Pending::new(output);
    let mut out = Output::create(pending.path(), out_format, &head.metadata, &cfg)?;
    let (rec, outcome) = pipeline::run(
        filter.as_mut(),
        |tx| {
            stream_input(
                input,
                recording::ReadOptions { attitudes: false },
                &mut pipeline::forward(&tx),
            )
        },
        |samples, estimates| out.write(&samples, &estimates),
    )?;
    let mut rec = rec;
    if rec.metadata.is_empty() {
        rec.metadata = head.metadata.clone();
    }
    // (An error rebuilding it is the phased form's to report.)
    let same_filter = filter_config(&rec, overrides).is_ok_and(|(c, _)| c == cfg);
    if !same_filter {
        drop(out);
        drop(pending);
        tracing::info!("the recording's configuration is not where expected: reading it whole");
        return Ok(None);
    }
    report_input(&rec, allow_damaged)?;
    if outcome.estimates == 0 {
        return Err(no_samples(input));
    }
    out.finish(session_metadata(&rec, &source, overrides, "attitude fuse"))?;
    pending.commit()?;
    Ok(Some(Done {
        estimates: outcome.estimates,
        cfg,
        source,
        counters: filter.counters(),
        filter_time: outcome.filter_time,
    }))
}

/// Writes the complete MCAP output of `samples` and their `attitudes` as `attitude fuse` does
/// (the phased form's writing, for the benchmark).
pub fn write_mcap(
    output: &Path,
    rec: &Recording,
    samples: &[ImuSample],
    attitudes: &[Attitude],
    cfg: &FilterConfig,
    source: &ConfigSource,
    overrides: &FilterChoice,
) -> Result<()> {
    let mut out = Output::create(output, Format::Mcap, &rec.metadata, cfg)?;
    out.write(samples, attitudes)?;
    out.finish(session_metadata(rec, source, overrides, "attitude fuse"))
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

/// Recorder options for files written offline: no `fsync` per chunk (nothing is live to lose),
/// the default (compact) channels.
pub fn offline_options() -> RecorderOptions {
    RecorderOptions {
        sync_each_chunk: false,
        compression_level: 1,
        ..RecorderOptions::default()
    }
}

/// The metadata an offline tool's recording starts with: the input's `imu-reader` record and
/// (with a filter) a `fuser` record with the filter and every parameter exactly as the live
/// fuser writes it (so `verify` rebuilds the same filter).
pub fn head_metadata(
    input: &BTreeMap<String, BTreeMap<String, String>>,
    cfg: &FilterConfig,
    tool: &str,
) -> Vec<(&'static str, BTreeMap<String, String>)> {
    let mut out = Vec::new();
    if let Some(reader) = input.get("imu-reader") {
        out.push(("imu-reader", reader.clone()));
    }
    let fuser_json = serde_json::Value::Object(fuser::filter::session_object(cfg)).to_string();
    let mut fuser_values = recording::writer::session_values(&fuser_json);
    fuser_values.insert("mode".to_owned(), format!("offline ({tool})"));
    out.push(("fuser", fuser_values));
    out
}

/// The `session` record of a recording written by an offline tool, written last: the tool,
/// the input and whether it was complete, where the filter came from, the channels.
pub fn session_metadata(
    rec: &Recording,
    source: &ConfigSource,
    overrides: &FilterChoice,
    tool: &str,
) -> BTreeMap<String, String> {
    let mut session: BTreeMap<String, String> = [
        ("tool", tool.to_owned()),
        ("version", env!("CARGO_PKG_VERSION").to_owned()),
        ("input", rec.path.display().to_string()),
        ("input_complete", rec.complete.to_string()),
        ("filter_configuration", origin(source, overrides).to_owned()),
        ("profile", recording::Profile::default().name().to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    session.extend(offline_options().plan.metadata());
    if let Some(note) = &rec.note {
        session.insert("input_note".to_owned(), note.clone());
    }
    session
}
