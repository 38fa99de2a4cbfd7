//! Offline tools on recordings: `fuse`, `verify`, `eval`, `plot`, `tune`, `calibrate`,
//! `import csv`, `export`; `bench`, which runs the filters on a motion made in memory; and `synth`, which
//! writes synthetic data sets.
//!
//! Everything here streams: an MCAP file is read chunk by chunk by the logger's linear,
//! truncation-safe reader ([`recording::stream`]), a CSV file row by row, and what a tool keeps
//! per sample is a running sum, a bounded window or a decimated series, so the memory does not
//! grow with the length of the recording. Every damaged part of an input is printed on stderr
//! with its byte offset and what was lost, and fails the command unless `--allow-damaged`
//! ([`check_damage`]); outputs are written under a hidden name and moved into place only once
//! whole ([`output::Pending`]). The filter code is the live fuser's, called without IPC.

pub mod allan_plot;
pub mod bench;
pub mod calibrate;
pub mod convert;
pub mod eval;
pub mod fuse;
pub mod output;
pub mod pipeline;
pub mod plot;
pub mod reproduce;
pub mod synth;
pub mod tune;
pub mod verify;

use anyhow::{bail, Context, Result};
use fuser::filter::FilterConfig;
use recording::Recording;
use std::path::Path;

/// The two file formats, told apart by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `.mcap`: a recording.
    Mcap,
    /// `.csv`: samples, or estimates.
    Csv,
}

/// A file name whose extension names no format: bad usage (exit 2), like any other wrong
/// command line.
#[derive(Debug)]
pub struct UnknownFormat(pub std::path::PathBuf);

impl std::fmt::Display for UnknownFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "cannot tell the format of {}: the name must end in .mcap or .csv",
            self.0.display()
        )
    }
}

impl std::error::Error for UnknownFormat {}

impl shared::exit::ExitStatus for UnknownFormat {
    fn exit_code(&self) -> Option<u8> {
        Some(shared::exit::USAGE)
    }
}

impl Format {
    /// The format of `path`, by its extension.
    pub fn of(path: &Path) -> Result<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("mcap") => Ok(Format::Mcap),
            Some("csv") => Ok(Format::Csv),
            _ => Err(UnknownFormat(path.to_owned()).into()),
        }
    }
}

/// Reads an MCAP or CSV file (by extension). A truncated MCAP file is read up to its last
/// complete chunk; what was lost is in [`Recording::note`]. A recording split into parts is
/// named by its configured output (`session.mcap` for `session_000.mcap`, …).
pub fn load(path: &Path) -> Result<Recording> {
    load_with(path, recording::ReadOptions::default())
}

/// As [`load`]; `options` says what an MCAP file's reader decodes.
pub fn load_with(path: &Path, options: recording::ReadOptions) -> Result<Recording> {
    match Format::of(path)? {
        Format::Mcap => Ok(recording::split::read_recording_or_parts_with(
            path, options,
        )?),
        Format::Csv => {
            let data = recording::csv::read_csv(path)?;
            let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
            Ok(Recording {
                path: path.to_owned(),
                samples: data.samples,
                attitudes: data.attitudes,
                complete: true,
                recovered_bytes: bytes,
                total_bytes: bytes,
                ..Recording::default()
            })
        }
    }
}

/// Where a filter configuration came from, for people.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigSource {
    /// The `[fuser]` section of the file given with `--config`.
    ConfigFile,
    /// The recording's `fuser` metadata.
    Recording,
    /// The defaults (the file says nothing).
    Defaults,
}

/// What the user asked of the filter: the `[fuser]` section of a configuration file (when
/// `--config` was given) and the command-line options on top of it.
#[derive(Debug, Clone, Default)]
pub struct FilterChoice {
    /// `[fuser]` of the `--config` file; `None` without `--config`.
    pub file: Option<FilterConfig>,
    /// `--filter`, `--acc-noise-var`, …
    pub options: fuser::service::Args,
}

impl FilterChoice {
    /// The filter an offline command runs: `cfg`'s `[fuser]` when the `--config` file was
    /// given (`config_given`), with the command-line `options` on top.
    pub fn new(
        options: fuser::service::Args,
        cfg: &crate::config::FileConfig,
        config_given: bool,
    ) -> Self {
        FilterChoice {
            file: config_given.then_some(cfg.fuser.filter),
            options,
        }
    }

    /// Whether the user asked for nothing, so that the recording's own filter is used as is.
    pub fn is_empty(&self) -> bool {
        self.file.is_none() && self.options.is_empty()
    }
}

/// The filter to run on `rec`: the configuration file's when one was given, else the
/// recorded `fuser` configuration (or the defaults when there is none), with the command-line
/// options on top.
pub fn filter_config(
    rec: &Recording,
    choice: &FilterChoice,
) -> Result<(FilterConfig, ConfigSource)> {
    let (mut cfg, source) = match (&choice.file, rec.metadata.get("fuser")) {
        (Some(file), _) => (*file, ConfigSource::ConfigFile),
        (None, Some(values)) => {
            let cfg = fuser::service::filter_config_from_session(values).with_context(|| {
                format!(
                    "{}: cannot rebuild the filter from the recorded configuration \
                     (give --filter and its parameters to choose one)",
                    rec.path.display()
                )
            })?;
            (cfg, ConfigSource::Recording)
        }
        (None, None) => (FilterConfig::default(), ConfigSource::Defaults),
    };
    choice
        .options
        .apply_to_filter(&mut cfg)
        .context("the filter options")?;
    Ok((cfg, source))
}

/// Builds `cfg`'s filter to re-run a recording whose metadata is `metadata`: a run that the
/// live fuser warm-started (`warm.*` in its `fuser` record) starts from the same state.
pub fn build_recorded_filter(
    cfg: &FilterConfig,
    metadata: &std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>,
) -> Result<Box<dyn fuser::filter::Filter>> {
    let mut filter = cfg.build().context("invalid filter configuration")?;
    let warm = match metadata.get("fuser") {
        Some(values) => fuser::warm::WarmState::from_entries(values).map_err(anyhow::Error::msg)?,
        None => None,
    };
    if let Some(w) = warm {
        if !filter.set_warm_start(w) {
            bail!(
                "the recording was warm-started, and filter {} has no warm start",
                filter.name()
            );
        }
    }
    Ok(filter)
}

/// One line describing a filter configuration: its name and every parameter.
pub fn describe(cfg: &FilterConfig) -> String {
    let section = format!("{}.", cfg.filter.name());
    let params: Vec<String> = cfg
        .entries()
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix(&section).map(|k| format!("{k} {v}")))
        .collect();
    format!("{} ({})", cfg.filter.name(), params.join(", "))
}

/// A note for people about a recording that was not closed properly, if it was not.
pub fn truncation_note(rec: &Recording) -> Option<String> {
    if rec.complete {
        return None;
    }
    let pct = if rec.total_bytes > 0 {
        100.0 * rec.recovered_bytes as f64 / rec.total_bytes as f64
    } else {
        0.0
    };
    // The reader's note says where the file ends and how much of it was recovered.
    Some(format!(
        "{} was not closed properly (logger killed?), read up to its last complete chunk \
         ({pct:.2} % of its bytes recovered): {}",
        rec.path.display(),
        rec.note.as_deref().unwrap_or("no detail")
    ))
}

/// Prints every damaged part of `rec` on stderr (with its byte offset and what was lost) and,
/// unless `allow` (`--allow-damaged`), fails: a damaged input must never pass as good.
pub fn check_damage(rec: &Recording, allow: bool) -> Result<()> {
    if rec.damage.is_empty() {
        return Ok(());
    }
    let level = if allow { "warning" } else { "error" };
    for d in &rec.damage {
        eprintln!("{level}: {d}");
    }
    if !allow {
        bail!(
            "{} is damaged ({} damaged part(s), listed above; what they held is lost): \
             give --allow-damaged to accept what could be read",
            rec.path.display(),
            rec.damage.len()
        );
    }
    Ok(())
}

/// The notes about an input for people, on stderr: cut off (not closed) and damage; fails on
/// damage unless `allow`.
pub fn report_input(rec: &Recording, allow: bool) -> Result<()> {
    if let Some(note) = truncation_note(rec) {
        eprintln!("note: {note}");
    }
    check_damage(rec, allow)
}

/// The metadata of an MCAP input, or nothing for a CSV one.
pub fn input_metadata(
    path: &Path,
) -> Result<std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>> {
    Ok(match Format::of(path)? {
        Format::Mcap => recording::split::read_metadata_or_parts(path)?,
        Format::Csv => Default::default(),
    })
}

/// The samples and attitudes of an MCAP or CSV file, streamed to `sink` in batches of about
/// one chunk (a CSV file: 4096 rows), in file order. Returns what describes the file (for a
/// CSV file: complete, with its size).
pub fn stream_input(
    path: &Path,
    options: recording::ReadOptions,
    sink: &mut dyn FnMut(recording::Batch) -> std::ops::ControlFlow<()>,
) -> Result<Recording> {
    match Format::of(path)? {
        Format::Mcap => Ok(recording::split::visit_recording_or_parts(
            path, options, sink,
        )?),
        Format::Csv => {
            recording::csv::visit_csv(path, 4096, &mut |samples, attitudes| {
                sink(recording::Batch {
                    samples,
                    attitudes,
                    health: Vec::new(),
                })
            })?;
            let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
            Ok(Recording {
                path: path.to_owned(),
                complete: true,
                recovered_bytes: bytes,
                total_bytes: bytes,
                ..Recording::default()
            })
        }
    }
}

/// The batches of an MCAP or CSV file ([`stream_input`]), read on a thread of its own: an
/// iterator, for a tool that walks two files side by side. [`InputStream::finish`] gives what
/// describes the file.
pub struct InputStream {
    rx: Option<std::sync::mpsc::Receiver<recording::Batch>>,
    handle: Option<std::thread::JoinHandle<Result<Recording>>>,
}

impl InputStream {
    /// Starts reading `path`.
    pub fn open(path: &Path, options: recording::ReadOptions) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<recording::Batch>(4);
        let path = path.to_owned();
        let handle = std::thread::spawn(move || {
            stream_input(&path, options, &mut |b| match tx.send(b) {
                Ok(()) => std::ops::ControlFlow::Continue(()),
                Err(_) => std::ops::ControlFlow::Break(()),
            })
        });
        Self {
            rx: Some(rx),
            handle: Some(handle),
        }
    }

    /// Ends the read (early, if the batches were not all taken) and returns its outcome.
    pub fn finish(mut self) -> Result<Recording> {
        self.rx = None;
        match self.handle.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            _ => bail!("the reading thread failed"),
        }
    }
}

impl Iterator for InputStream {
    type Item = recording::Batch;

    fn next(&mut self) -> Option<recording::Batch> {
        self.rx.as_ref()?.recv().ok()
    }
}

impl Drop for InputStream {
    fn drop(&mut self) {
        self.rx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
