//! `attitude eval FILE [--against FILE2] [--json]`: accuracy of the estimate in FILE against a
//! reference orientation (FILE's own samples, or FILE2's matched by device time): inclination
//! (the angle between the true and the estimated vertical), roll, pitch and yaw errors, RMSE
//! and maximum, over the whole file and per window of time, next to the accelerometer-only and
//! gyro-only solutions.

use super::{input_metadata, report_input, stream_input, InputStream};
use crate::summary::{render_accuracy, Accuracy, AccuracyRun, MatchBy};
use anyhow::{bail, Result};
use fuser::eval::WindowErrors;
use recording::stream::Join;
use recording::ReadOptions;
use serde::Serialize;
use std::fmt::Write as _;
use std::ops::ControlFlow;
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

/// Runs `attitude eval`; `allow_damaged` accepts inputs with damaged chunks.
pub fn run(
    file: &Path,
    against: Option<&Path>,
    json: bool,
    window_s: f64,
    allow_damaged: bool,
) -> Result<()> {
    let e = evaluate(file, against, window_s, allow_damaged)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        print!("{}", render(&e));
    }
    Ok(())
}

/// Computes the evaluation, streaming the file(s) in bounded memory.
pub fn evaluate(
    file: &Path,
    against: Option<&Path>,
    window_s: f64,
    allow_damaged: bool,
) -> Result<Evaluation> {
    if !(window_s.is_finite() && window_s > 0.0) {
        bail!("--window must be a positive number of seconds, not {window_s}");
    }
    let metadata = input_metadata(file)?;
    let mut run = AccuracyRun::new(Some(window_s));
    let (by, ref_path) = match against {
        None => {
            let mut join = Join::new(MatchBy::Seq);
            let rec = stream_input(file, ReadOptions::default(), &mut |b| {
                join.push(b.samples, b.attitudes, &mut |j| run.push(&j));
                ControlFlow::Continue(())
            })?;
            join.finish(&mut |j| run.push(&j));
            report_input(&rec, allow_damaged)?;
            (MatchBy::Seq, file)
        }
        Some(reference) => {
            // Both files side by side: the estimates of one, the samples of the other, paired
            // by device time as they stream by.
            let mut est = InputStream::open(file, ReadOptions::default());
            let mut refs = InputStream::open(reference, ReadOptions { attitudes: false });
            let mut join = Join::new(MatchBy::DeviceTime);
            let (mut est_done, mut ref_done) = (false, false);
            while !(est_done && ref_done) {
                let (samples_waiting, attitudes_waiting) = join.waiting();
                if !ref_done && (est_done || samples_waiting <= attitudes_waiting) {
                    match refs.next() {
                        Some(b) => join.push(b.samples, Vec::new(), &mut |j| run.push(&j)),
                        None => ref_done = true,
                    }
                } else {
                    match est.next() {
                        Some(b) => join.push(Vec::new(), b.attitudes, &mut |j| run.push(&j)),
                        None => est_done = true,
                    }
                }
            }
            join.finish(&mut |j| run.push(&j));
            let est_rec = est.finish()?;
            let ref_rec = refs.finish()?;
            report_input(&est_rec, allow_damaged)?;
            report_input(&ref_rec, allow_damaged)?;
            (MatchBy::DeviceTime, reference)
        }
    };
    let by_name = match by {
        MatchBy::Seq => "seq",
        MatchBy::DeviceTime => "device time",
    };
    if run.estimates() == 0 {
        bail!(
            "{} has no recorded attitudes (no estimate to evaluate): fuse it first, e.g. \
             `attitude fuse {} -o fused.mcap`",
            file.display(),
            file.display()
        );
    }
    let Some(accuracy) = run.stats() else {
        bail!(
            "{} has no reference orientation (no sample with q_w … q_z / a reference){}",
            ref_path.display(),
            if against.is_none() {
                ": give one with --against FILE2"
            } else {
                ""
            }
        );
    };
    if run.filter.is_empty() {
        bail!(
            "0 of {} estimates of {} could be compared: none matches a sample of {} with a \
             usable reference orientation by {by_name}, so there is no error to report",
            run.estimates(),
            file.display(),
            ref_path.display(),
        );
    }
    let filter = metadata.get("fuser").and_then(|m| m.get("filter")).cloned();
    let name = filter.as_deref().unwrap_or("of unknown name");
    let (yaw_meaningful, yaw_note) = if run.heading_observed() {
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
        reference_file: ref_path.display().to_string(),
        matched_by: match by {
            MatchBy::Seq => "seq",
            MatchBy::DeviceTime => "device_time",
        },
        estimates: run.estimates() as usize,
        compared: run.filter.len(),
        filter,
        yaw_meaningful,
        yaw_note,
        accuracy,
        window_s,
        over_time: run.filter.windows(),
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
