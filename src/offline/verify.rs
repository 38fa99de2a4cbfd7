//! `attitude verify session.mcap`: re-runs the recorded filter with the recorded parameters (or
//! the ones given) on exactly the samples the live fuser saw, and checks that every recorded
//! attitude is reproduced bit for bit (host times aside).
//!
//! The samples the fuser saw are those whose `seq` has a recorded attitude, in the attitudes'
//! order: a fuser that started late or lost samples in live flow saw only those, so feeding it
//! every recorded sample would not reproduce it. Streamed: samples and attitudes are paired as
//! they are read ([`recording::stream::Join`]), so the memory does not grow with the file.

use super::reproduce::Reproducer;
use super::{describe, filter_config, input_metadata, report_input, FilterChoice};
use anyhow::{bail, Context, Result};
use recording::stream::{Join, Joined, MatchBy};
use recording::Recording;
use std::ops::ControlFlow;
use std::path::Path;

/// What the comparison found.
#[derive(Debug, Default)]
struct Comparison {
    attitudes: usize,
    compared: usize,
    /// Of those compared, how many with their internal state (an `/attitude/detail`); the
    /// others are estimates (`/attitude/estimate`), compared in every field they hold.
    compared_in_full: usize,
    /// The first mismatch: seq, field, recorded, recomputed.
    mismatch: Option<(u64, String, String, String)>,
    /// The first attitude whose sample is not in the recording.
    unmatched_from: Option<u64>,
}

/// Runs `attitude verify`; an `Err` when the attitude is not reproduced (exit code 1), or when
/// the recording is damaged (unless `allow_damaged`).
pub fn run(path: &Path, overrides: &FilterChoice, allow_damaged: bool) -> Result<()> {
    let head = Recording {
        path: path.to_owned(),
        metadata: input_metadata(path)?,
        ..Recording::default()
    };
    if !head.metadata.contains_key("fuser") && overrides.is_empty() {
        // Which is the problem: no estimate at all, or no word of the filter? (A counting
        // pass, which also finds a file that cannot be read.)
        let rec = super::stream_input(
            path,
            recording::ReadOptions { attitudes: false },
            &mut |_| ControlFlow::Continue(()),
        )?;
        let attitudes = rec.attitude_count();
        if attitudes == 0 {
            bail!(
                "{} has no recorded attitudes to verify{}",
                path.display(),
                super::truncation_note(&rec)
                    .map(|n| format!(" ({n})"))
                    .unwrap_or_default()
            );
        }
        bail!(
            "{} has no fuser metadata saying which filter made it: give --filter and its \
             parameters",
            path.display()
        );
    }
    let (cfg, source) = filter_config(&head, overrides)?;
    let filter = super::build_recorded_filter(&cfg, &head.metadata)
        .with_context(|| format!("{}", path.display()))?;
    if let Some(w) = head
        .metadata
        .get("fuser")
        .and_then(|v| fuser::warm::WarmState::from_entries(v).ok().flatten())
    {
        println!(
            "warm start   gyro bias [{:.6}, {:.6}, {:.6}] rad/s (as recorded)",
            w.gyro_bias_radps[0], w.gyro_bias_radps[1], w.gyro_bias_radps[2]
        );
    }
    let mut reproducer = Reproducer::new(filter);

    let mut c = Comparison::default();
    let mut join = Join::new(MatchBy::Seq);
    let mut step = |j: Joined, c: &mut Comparison| {
        if c.mismatch.is_some() || c.unmatched_from.is_some() {
            return;
        }
        match j {
            Joined::Pair(s, recorded) => match reproducer.step(&s, &recorded) {
                Some(r) => {
                    c.compared += 1;
                    c.compared_in_full += usize::from(r.in_full);
                }
                None => {
                    if let Some((seq, d)) = reproducer.divergence() {
                        c.mismatch = Some((*seq, d.field.clone(), d.left.clone(), d.right.clone()));
                    }
                }
            },
            // A sample the fuser did not see.
            Joined::Sample(_) => {}
            // The sample of an attitude is missing: the filter's history breaks there.
            Joined::Attitude(a) => c.unmatched_from = Some(a.seq),
        }
    };
    let rec = super::stream_input(path, recording::ReadOptions::default(), &mut |b| {
        c.attitudes += b.attitudes.len();
        join.push(b.samples, b.attitudes, &mut |j| step(j, &mut c));
        // Past a mismatch only the attitudes are still counted.
        ControlFlow::Continue(())
    })?;
    join.finish(&mut |j| step(j, &mut c));
    let truncated = super::truncation_note(&rec);
    report_input(&rec, allow_damaged)?;
    if c.attitudes == 0 {
        bail!(
            "{} has no recorded attitudes to verify{}",
            path.display(),
            truncated.map(|n| format!(" ({n})")).unwrap_or_default()
        );
    }
    println!(
        "filter       {} [{}]",
        describe(&cfg),
        super::fuse::origin(&source, overrides)
    );
    let cal = &cfg.calibration;
    if !cal.mag_is_identity() || !cal.imu_is_identity() {
        let mut applied = Vec::new();
        if !cal.mag_is_identity() {
            applied.push("magnetometer (hard and soft iron)");
        }
        if !cal.imu_is_identity() {
            applied.push("accelerometer and gyro");
        }
        println!(
            "calibration  {} applied to the raw samples (fuser.calibration)",
            applied.join(", ")
        );
    }
    if let Some(n) = &truncated {
        println!("truncated    {n}");
    }
    let compared = c.compared;
    let left_over = c.attitudes - compared;
    if let Some((seq, field, left, right)) = c.mismatch {
        println!(
            "compared     {} of {} recorded attitudes: {compared} reproduced, then a mismatch",
            compared + 1,
            c.attitudes
        );
        bail!(
            "NOT reproduced: first mismatch at seq {seq}, field {field}: recorded {left}, \
             recomputed {right}"
        );
    }
    if let Some(seq) = c.unmatched_from {
        let why = if rec.complete {
            "the recording lacks its sample"
        } else {
            "its sample was lost with the end of the file"
        };
        if rec.complete {
            println!(
                "compared     {compared} of {} recorded attitudes",
                c.attitudes
            );
            bail!(
                "cannot verify past seq {seq}: {why}, so the {left_over} attitudes from there on \
                 cannot be recomputed"
            );
        }
        println!(
            "compared     {compared} of {} recorded attitudes; the last {left_over} not \
             (from seq {seq}: {why})",
            c.attitudes
        );
    } else {
        println!(
            "compared     {compared} of {} recorded attitudes",
            c.attitudes
        );
    }
    if compared == 0 {
        bail!("no recorded attitude could be compared: nothing was verified");
    }
    if c.compared_in_full == compared {
        println!(
            "reproduced   bit for bit: all {compared} compared attitudes (every field but the \
             host times)"
        );
    } else {
        println!(
            "reproduced   bit for bit: all {compared} compared attitudes (every recorded field \
             but the host times: the quaternion and status of all {compared}, and the internal \
             state, bias and covariance, of the {} recorded with their detail)",
            c.compared_in_full
        );
    }
    Ok(())
}
