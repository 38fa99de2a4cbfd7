//! `attitude eval FILE [--against FILE2] [--json]`: accuracy of the estimate in FILE against a
//! reference orientation (FILE's own samples, or FILE2's matched by device time): inclination
//! (the angle between the true and the estimated vertical), roll, pitch and yaw errors, RMSE
//! and maximum, over the whole file and per window of time, next to the accelerometer-only and
//! gyro-only solutions.

use super::load;
use crate::summary::{render_accuracy, Accuracy, AccuracySeries, MatchBy};
use anyhow::{bail, Result};
use fuser::eval::WindowErrors;
use recording::Recording;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// What `attitude eval` reports (`--json` prints this).
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The file whose estimate is evaluated.
    pub estimate_file: String,
    /// The file whose samples give the reference.
    pub reference_file: String,
    /// How estimates were paired with reference samples: `seq` or `device_time`.
    pub matched_by: &'static str,
    /// Estimates in the file.
    pub estimates: usize,
    /// Estimates with a reference to compare against.
    pub compared: usize,
    /// The filter that made the estimate, if the file says.
    pub filter: Option<String>,
    /// Whether the yaw error is an accuracy figure: only when the filter has a heading
    /// reference; otherwise its yaw is the integrated gyro and drifts without bound.
    pub yaw_meaningful: bool,
    /// Why yaw is or is not meaningful.
    pub yaw_note: String,
    /// Errors over the whole file.
    pub accuracy: Accuracy,
    /// Window length of `over_time`, s.
    pub window_s: f64,
    /// The filter's errors per window of device time.
    pub over_time: Vec<WindowErrors>,
}

/// Parses `--window`: a positive, finite number of seconds.
pub fn parse_window(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

/// Runs `attitude eval`.
pub fn run(file: &Path, against: Option<&Path>, json: bool, window_s: f64) -> Result<()> {
    let e = evaluate(file, against, window_s)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        print!("{}", render(&e));
    }
    Ok(())
}

/// Computes the evaluation.
pub fn evaluate(file: &Path, against: Option<&Path>, window_s: f64) -> Result<Evaluation> {
    if !(window_s.is_finite() && window_s > 0.0) {
        bail!("--window must be a positive number of seconds, not {window_s}");
    }
    let est = load(file)?;
    if let Some(note) = super::truncation_note(&est) {
        eprintln!("note: {note}");
    }
    if est.attitudes.is_empty() {
        bail!(
            "{} has no recorded attitudes (no estimate to evaluate): fuse it first, e.g. \
             `attitude fuse {} -o fused.mcap`",
            file.display(),
            file.display()
        );
    }
    let reference: Recording;
    let (ref_rec, by) = match against {
        Some(path) => {
            reference = load(path)?;
            (&reference, MatchBy::DeviceTime)
        }
        None => (&est, MatchBy::Seq),
    };
    let Some(series) = AccuracySeries::compute(&ref_rec.samples, &est.attitudes, by) else {
        bail!(
            "{} has no reference orientation (no sample with q_w … q_z / a reference){}",
            ref_rec.path.display(),
            if against.is_none() {
                ": give one with --against FILE2"
            } else {
                ""
            }
        );
    };
    if series.filter.is_empty() {
        bail!(
            "no estimate of {} matches a reference sample of {} by {}",
            file.display(),
            ref_rec.path.display(),
            match by {
                MatchBy::Seq => "seq",
                MatchBy::DeviceTime => "device time",
            }
        );
    }
    let filter = est
        .metadata
        .get("fuser")
        .and_then(|m| m.get("filter"))
        .cloned();
    let name = filter.as_deref().unwrap_or("of unknown name");
    let (yaw_meaningful, yaw_note) = if fuser::filter::heading_observed(&est.attitudes) {
        (true, format!("filter {name} has a heading reference"))
    } else {
        (
            false,
            format!(
                "filter {name} has no heading reference (no magnetometer): its yaw is the \
                 integrated gyro and drifts, so the yaw error is not an accuracy figure"
            ),
        )
    };
    Ok(Evaluation {
        estimate_file: file.display().to_string(),
        reference_file: ref_rec.path.display().to_string(),
        matched_by: match by {
            MatchBy::Seq => "seq",
            MatchBy::DeviceTime => "device_time",
        },
        estimates: est.attitudes.len(),
        compared: series.filter.len(),
        filter,
        yaw_meaningful,
        yaw_note,
        accuracy: series.stats(),
        window_s,
        over_time: series.filter.windows(window_s),
    })
}

/// The evaluation for people.
pub fn render(e: &Evaluation) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "estimate     {} (filter {})",
        e.estimate_file,
        e.filter.as_deref().unwrap_or("unknown")
    );
    let _ = writeln!(
        out,
        "reference    {} by {}: {} of {} estimates compared",
        e.reference_file,
        e.matched_by.replace('_', " "),
        e.compared,
        e.estimates
    );
    render_accuracy(&mut out, &e.accuracy, e.yaw_meaningful);
    let _ = writeln!(out, "yaw          {}", e.yaw_note);
    let _ = writeln!(
        out,
        "over time    filter errors per {} s window, degrees: RMSE / max",
        e.window_s
    );
    let _ = writeln!(
        out,
        "             {:>8} {:>15} {:>15} {:>15}",
        "from s", "inclination", "roll", "pitch"
    );
    for w in &e.over_time {
        let cell = |x: &fuser::eval::ErrorStats| format!("{:.3} / {:.3}", x.rmse_deg, x.max_deg);
        let _ = writeln!(
            out,
            "             {:>8.1} {:>15} {:>15} {:>15}",
            w.start_s,
            cell(&w.errors.inclination),
            cell(&w.errors.roll),
            cell(&w.errors.pitch)
        );
    }
    out
}
