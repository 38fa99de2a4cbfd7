//! `attitude verify session.mcap`: re-runs the recorded filter with the recorded parameters (or
//! the ones given) on exactly the samples the live fuser saw, and checks that every recorded
//! attitude is reproduced bit for bit (host times aside).
//!
//! The samples the fuser saw are those whose `seq` has a recorded attitude, in the attitudes'
//! order: a fuser that started late or lost samples in live flow saw only those, so feeding it
//! every recorded sample would not reproduce it.

use super::{describe, filter_config, load, truncation_note, FilterChoice};
use anyhow::{bail, Result};
use fuser::compare::first_difference;
use shared::seq::Sessions;
use std::collections::HashMap;
use std::path::Path;

/// Runs `attitude verify`; an `Err` when the attitude is not reproduced (exit code 1).
pub fn run(path: &Path, overrides: &FilterChoice) -> Result<()> {
    let rec = load(path)?;
    let truncated = truncation_note(&rec);
    if rec.attitudes.is_empty() {
        bail!(
            "{} has no recorded attitudes to verify{}",
            path.display(),
            truncated.map(|n| format!(" ({n})")).unwrap_or_default()
        );
    }
    if !rec.metadata.contains_key("fuser") && overrides.is_empty() {
        bail!(
            "{} has no fuser metadata saying which filter made it: give --filter and its \
             parameters",
            path.display()
        );
    }
    let (cfg, source) = filter_config(&rec, overrides)?;
    println!(
        "filter       {} [{}]",
        describe(&cfg),
        super::fuse::origin(&source, overrides)
    );
    let mut filter = cfg
        .build()
        .map_err(|e| anyhow::anyhow!("invalid filter configuration: {e}"))?;

    // By seq within a session: a recording with a restarted reader holds each seq twice.
    let mut sessions = Sessions::default();
    let by_seq: HashMap<(u32, u64), usize> = rec
        .samples
        .iter()
        .enumerate()
        .map(|(i, s)| (sessions.key(s.seq), i))
        .collect();
    let mut compared = 0usize;
    let mut mismatch = None;
    let mut unmatched_from: Option<u64> = None;
    let mut sessions = Sessions::default();
    for recorded in &rec.attitudes {
        let Some(&i) = by_seq.get(&sessions.key(recorded.seq)) else {
            unmatched_from = Some(recorded.seq);
            break;
        };
        let recomputed = filter.step(&rec.samples[i]);
        if let Some(d) = first_difference(recorded, &recomputed) {
            mismatch = Some((recorded.seq, d));
            break;
        }
        compared += 1;
    }
    if let Some(n) = &truncated {
        println!("truncated    {n}");
    }
    let left_over = rec.attitudes.len() - compared;
    if let Some((seq, d)) = mismatch {
        println!(
            "compared     {} of {} recorded attitudes: {compared} reproduced, then a mismatch",
            compared + 1,
            rec.attitudes.len()
        );
        bail!(
            "NOT reproduced: first mismatch at seq {seq}, field {}: recorded {}, recomputed {}",
            d.field,
            d.left,
            d.right
        );
    }
    if let Some(seq) = unmatched_from {
        // The sample of an attitude is missing: the filter's history breaks there.
        let why = if rec.complete {
            "the recording lacks its sample"
        } else {
            "its sample was lost with the end of the file"
        };
        if rec.complete {
            println!(
                "compared     {compared} of {} recorded attitudes",
                rec.attitudes.len()
            );
            bail!(
                "cannot verify past seq {seq}: {why}, so the {left_over} attitudes from there on \
                 cannot be recomputed"
            );
        }
        println!(
            "compared     {compared} of {} recorded attitudes; the last {left_over} not \
             (from seq {seq}: {why})",
            rec.attitudes.len()
        );
    } else {
        println!(
            "compared     {compared} of {} recorded attitudes",
            rec.attitudes.len()
        );
    }
    println!(
        "reproduced   bit for bit: all {compared} compared attitudes (every field but the host times)"
    );
    Ok(())
}
