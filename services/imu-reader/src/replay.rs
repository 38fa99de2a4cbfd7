//! The replay source: the samples of a recording, with their recorded device times and gaps,
//! at 1×, N× or full speed, optionally cut to a window of device time.
//!
//! The device times are published unchanged, so a filter fed from a replay computes the same
//! `dt`s, and so the same bits, as the live run that made the recording. The gaps of the
//! recording (jumps in its `seq`) are kept as jumps in the replayed `seq`.
//!
//! The recording is streamed, never held: a first pass reads it through (samples counted, not
//! kept) to refuse a damaged file before anything is published and to know how many samples
//! the window holds; the second pass ([`BatchStream`]: chunk by chunk on a thread of its own,
//! a few chunks ahead) gives the samples. Memory does not grow with the recording's length.

use crate::source::{Next, Pacing, Source, SourceError};
use recording::reader::{ReadError, ReadOptions};
use recording::stream::BatchStream;
use serde::{Deserialize, Serialize};
use shared::ImuSample;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Speed {
    /// `N`: N times real time (`1` is real time).
    Factor(f64),
    /// `max`: as fast as the pipeline goes.
    Max,
}

impl Default for Speed {
    fn default() -> Self {
        Self::Factor(1.0)
    }
}

/// The slowest and the fastest replay factor: beyond them a replay would never end (a factor of
/// 1e-300 makes every sample due after the end of time) or is `max` in all but name.
pub const SPEED_RANGE: std::ops::RangeInclusive<f64> = 0.001..=1_000_000.0;

/// A speed that is neither `max` nor a factor in [`SPEED_RANGE`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid replay speed {0:?}: expected a factor from 0.001 to 1000000 (1 = real time, 4 = four times) or \"max\"")]
pub struct BadSpeed(pub String);

impl FromStr for Speed {
    type Err = BadSpeed;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("max") {
            return Ok(Self::Max);
        }
        let factor = t.strip_suffix(['x', '×']).unwrap_or(t);
        match factor.parse::<f64>() {
            Ok(f) if SPEED_RANGE.contains(&f) => Ok(Self::Factor(f)),
            _ => Err(BadSpeed(s.to_owned())),
        }
    }
}

impl fmt::Display for Speed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Factor(x) => write!(f, "{x}"),
            Self::Max => f.write_str("max"),
        }
    }
}

impl TryFrom<String> for Speed {
    type Error = BadSpeed;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<Speed> for String {
    fn from(s: Speed) -> Self {
        s.to_string()
    }
}

/// `[reader.replay]` in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// The recording (`--source replay:PATH` overrides it). Default: none.
    pub path: Option<PathBuf>,
    /// `1` real time (default), `4` four times (any factor from 0.001 to 1000000), `max` as
    /// fast as the pipeline goes.
    pub speed: Speed,
    /// Skip the samples before this much device time after the first, s (finite, ≥ 0).
    /// Default: none (from the first sample).
    pub start_s: Option<f64>,
    /// Stop at this much device time after the first sample, s (finite, ≥ 0, after
    /// `start_s`). Default: none (to the last sample).
    pub end_s: Option<f64>,
    /// Show a progress bar when stderr is a terminal. Default true.
    pub progress: bool,
    /// Replay a recording with damaged chunks (what could be read; each damaged part is still
    /// reported on stderr). Default false: a damaged recording is refused.
    pub allow_damaged: bool,
}

impl ReplayConfig {
    /// Checks the window's bounds (what can be checked without reading the recording).
    pub fn validate(&self) -> Result<(), ReplayError> {
        for (key, value) in [("start_s", self.start_s), ("end_s", self.end_s)] {
            if let Some(v) = value.filter(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(ReplayError::Bound { key, value: v });
            }
        }
        if let (Some(start_s), Some(end_s)) = (self.start_s, self.end_s) {
            if end_s <= start_s {
                return Err(ReplayError::Window { start_s, end_s });
            }
        }
        Ok(())
    }
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            path: None,
            speed: Speed::default(),
            start_s: None,
            end_s: None,
            progress: true,
            allow_damaged: false,
        }
    }
}

/// Errors of the replay source.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Neither `replay:PATH` nor `[reader.replay] path` names a file.
    #[error(
        "the replay source needs a recording: --source replay:FILE.mcap or [reader.replay] path"
    )]
    NoPath,
    /// The recording could not be read.
    #[error("cannot replay {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why (boxed: it is large, and errors travel by value).
        source: Box<ReadError>,
    },
    /// The recording has damaged chunks (each was reported on stderr).
    #[error(
        "cannot replay {path}: it is damaged ({count} damaged part(s), reported above; what they \
         held is lost): give --allow-damaged to replay what could be read"
    )]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Damaged parts.
        count: usize,
    },
    /// The window is empty or inverted.
    #[error("replay window start {start_s} s .. end {end_s} s is empty: the end must come after the start")]
    Window {
        /// `start_s`.
        start_s: f64,
        /// `end_s`.
        end_s: f64,
    },
    /// A window bound is negative or not finite.
    #[error("replay.{key} = {value} is out of range: expected seconds ≥ 0")]
    Bound {
        /// The key.
        key: &'static str,
        /// The value.
        value: f64,
    },
}

/// The recording's samples as a [`Source`].
pub struct ReplaySource {
    path: PathBuf,
    /// The second pass; `None` once it ended.
    batches: Option<BatchStream>,
    /// The samples of the batch being replayed.
    current: std::vec::IntoIter<ImuSample>,
    window_ns: Window,
    total: usize,
    speed: Speed,
    previous_seq: Option<u64>,
    recovery_note: Option<String>,
    window: (Option<f64>, Option<f64>),
    progress: Option<indicatif::ProgressBar>,
}

/// Device times `[start_ns, end_ns)` to replay, once the first sample is known.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    start_s: Option<f64>,
    end_s: Option<f64>,
    /// `[start, end)` in device ns, from the first sample's time.
    bounds_ns: Option<(u64, u64)>,
}

impl Window {
    fn new(start_s: Option<f64>, end_s: Option<f64>) -> Self {
        Self {
            start_s,
            end_s,
            bounds_ns: None,
        }
    }

    /// Whether `s` is inside; the first sample seen fixes the window's origin.
    fn holds(&mut self, s: &ImuSample) -> bool {
        let (start, end) = *self.bounds_ns.get_or_insert_with(|| {
            let first = s.t_device_ns;
            let offset_ns = |s: f64| first.saturating_add((s * 1e9).round() as u64);
            (
                self.start_s.map_or(0, offset_ns),
                self.end_s.map_or(u64::MAX, offset_ns),
            )
        });
        s.t_device_ns >= start && s.t_device_ns < end
    }
}

fn read_options() -> ReadOptions {
    // The replay publishes samples only: attitudes are not decoded.
    ReadOptions { attitudes: false }
}

impl ReplaySource {
    /// Reads the recording through once (`path` overrides the configured one): refuses it if
    /// damaged (unless allowed), counts the samples of the window, then starts streaming them.
    pub fn open(cfg: &ReplayConfig, path: Option<&Path>) -> Result<Self, ReplayError> {
        let path = path
            .or(cfg.path.as_deref())
            .ok_or(ReplayError::NoPath)?
            .to_owned();
        cfg.validate()?;
        let read_error = |source| ReplayError::Read {
            path: path.clone(),
            source: Box::new(source),
        };
        let mut counting = Window::new(cfg.start_s, cfg.end_s);
        let mut total = 0usize;
        let recording =
            recording::split::visit_recording_or_parts(&path, read_options(), &mut |batch| {
                total += batch.samples.iter().filter(|s| counting.holds(s)).count();
                std::ops::ControlFlow::Continue(())
            })
            .map_err(read_error)?;
        let level = if cfg.allow_damaged {
            "warning"
        } else {
            "error"
        };
        for d in &recording.damage {
            eprintln!("{level}: {d}");
        }
        if !recording.damage.is_empty() && !cfg.allow_damaged {
            return Err(ReplayError::Damaged {
                path,
                count: recording.damage.len(),
            });
        }
        let recovery_note = recording.note.clone().filter(|_| !recording.complete);
        if let Some(note) = &recovery_note {
            tracing::warn!(
                path = %path.display(),
                "replaying an incomplete recording: {note}"
            );
        }
        tracing::info!(path = %path.display(), samples = total, speed = %cfg.speed, "replay");
        let progress = cfg.progress.then(|| progress_bar(total as u64));
        Ok(Self {
            batches: Some(BatchStream::open(&path, read_options())),
            path,
            current: Vec::new().into_iter(),
            window_ns: Window::new(cfg.start_s, cfg.end_s),
            total,
            speed: cfg.speed,
            previous_seq: None,
            recovery_note,
            window: (cfg.start_s, cfg.end_s),
            progress,
        })
    }

    /// Samples the replay will publish.
    pub fn len(&self) -> usize {
        self.total
    }

    /// Whether the window holds no sample.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// The next sample of the window, from the stream; `None` at its end.
    fn next_in_window(&mut self) -> Result<Option<ImuSample>, ReplayError> {
        loop {
            if let Some(s) = self.current.next() {
                if self.window_ns.holds(&s) {
                    return Ok(Some(s));
                }
                continue;
            }
            let Some(stream) = self.batches.as_mut() else {
                return Ok(None);
            };
            match stream.next() {
                Some(batch) => self.current = batch.samples.into_iter(),
                None => {
                    if let Some(stream) = self.batches.take() {
                        stream.finish().map_err(|source| ReplayError::Read {
                            path: self.path.clone(),
                            source: Box::new(source),
                        })?;
                    }
                    return Ok(None);
                }
            }
        }
    }
}

/// The samples whose device time lies in `[first + start, first + end)`, in recorded order.
#[cfg(test)]
fn select_window(
    samples: Vec<ImuSample>,
    start_s: Option<f64>,
    end_s: Option<f64>,
) -> Vec<ImuSample> {
    let mut window = Window::new(start_s, end_s);
    samples.into_iter().filter(|s| window.holds(s)).collect()
}

fn progress_bar(len: u64) -> indicatif::ProgressBar {
    // Draws only when stderr is a terminal, so logs and CI output stay clean.
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr_with_hz(4),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "replay {bar:40} {pos}/{len} samples  {elapsed_precise} (eta {eta})",
    ) {
        bar.set_style(style);
    }
    bar
}

impl Source for ReplaySource {
    fn next_sample(&mut self) -> Result<Next, SourceError> {
        let Some(sample) = self.next_in_window()? else {
            if let Some(bar) = self.progress.take() {
                bar.finish();
            }
            return Ok(Next::End);
        };
        // A jump in the recorded seq was a gap in the recording: keep it a gap.
        let lost_before = match self.previous_seq {
            Some(prev) => sample.seq.saturating_sub(prev).saturating_sub(1),
            None => 0,
        };
        self.previous_seq = Some(sample.seq);
        if let Some(bar) = &self.progress {
            bar.inc(1);
        }
        Ok(Next::Sample {
            sample,
            lost_before,
        })
    }

    fn pacing(&self) -> Pacing {
        match self.speed {
            Speed::Factor(speed) => Pacing::DeviceTime { speed },
            Speed::Max => Pacing::AsFastAsPossible,
        }
    }

    fn describe(&self) -> Vec<(String, String)> {
        let mut out = vec![
            ("source".to_owned(), "replay".to_owned()),
            ("replay.path".to_owned(), self.path.display().to_string()),
            ("replay.speed".to_owned(), self.speed.to_string()),
            ("replay.samples".to_owned(), self.total.to_string()),
        ];
        if let Some(s) = self.window.0 {
            out.push(("replay.start_s".to_owned(), s.to_string()));
        }
        if let Some(s) = self.window.1 {
            out.push(("replay.end_s".to_owned(), s.to_string()));
        }
        if let Some(note) = &self.recovery_note {
            out.push(("replay.recovered".to_owned(), note.clone()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use recording::writer::{Recorder, RecorderOptions};

    #[test]
    fn speeds_parse_and_print_back() {
        assert_eq!("max".parse(), Ok(Speed::Max));
        assert_eq!("4".parse(), Ok(Speed::Factor(4.0)));
        assert_eq!("0.5x".parse(), Ok(Speed::Factor(0.5)));
        for bad in [
            "0", "-1", "fast", "nan", "inf", "", "1e-300", "0.0009", "2e6",
        ] {
            assert!(bad.parse::<Speed>().is_err(), "{bad}");
        }
        for s in [Speed::Max, Speed::Factor(2.5)] {
            assert_eq!(s.to_string().parse(), Ok(s));
        }
    }

    fn sample(seq: u64, t_ms: u64) -> ImuSample {
        ImuSample {
            seq,
            t_device_ns: 5_000_000_000 + t_ms * 1_000_000,
            ..ImuSample::default()
        }
    }

    #[test]
    fn the_window_is_relative_to_the_first_sample() {
        let samples: Vec<_> = (0..100).map(|i| sample(i, i * 10)).collect();
        let w = select_window(samples, Some(0.2), Some(0.5));
        assert_eq!(w.first().map(|s| s.seq), Some(20));
        assert_eq!(w.last().map(|s| s.seq), Some(49));
    }

    #[test]
    fn recorded_gaps_stay_gaps_and_device_times_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut rec = Recorder::create(&path, &RecorderOptions::default()).unwrap();
        for s in [sample(0, 0), sample(1, 10), sample(5, 50), sample(6, 60)] {
            rec.write_imu(&s, 1).unwrap();
        }
        rec.finish().unwrap();
        let cfg = ReplayConfig {
            speed: Speed::Max,
            ..ReplayConfig::default()
        };
        let mut source = ReplaySource::open(&cfg, Some(&path)).unwrap();
        assert_eq!(source.pacing(), Pacing::AsFastAsPossible);
        let mut got = Vec::new();
        while let Next::Sample {
            sample,
            lost_before,
        } = source.next_sample().unwrap()
        {
            got.push((sample.t_device_ns, lost_before));
        }
        assert_eq!(
            got,
            [
                (5_000_000_000, 0),
                (5_010_000_000, 0),
                (5_050_000_000, 3),
                (5_060_000_000, 0)
            ]
        );
    }

    #[test]
    fn bad_inputs_are_named() {
        let cfg = ReplayConfig::default();
        assert!(matches!(
            ReplaySource::open(&cfg, None),
            Err(ReplayError::NoPath)
        ));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("not.mcap");
        std::fs::write(&path, b"hello, world").unwrap();
        let err = ReplaySource::open(&cfg, Some(&path)).err().unwrap();
        assert!(err.to_string().contains("not.mcap"), "{err}");
        let window = ReplayConfig {
            start_s: Some(5.0),
            end_s: Some(2.0),
            ..ReplayConfig::default()
        };
        assert!(matches!(
            ReplaySource::open(&window, Some(&path)),
            Err(ReplayError::Window { .. })
        ));
    }
}
