//! `attitude import csv FILE -o session.mcap` and `attitude export FILE.mcap -o FILE.csv|.mcap`.
//!
//! An import makes a recording of the CSV's samples (and of its `est_…` estimates, if any); an
//! export writes one row per sample with the input columns and, where an attitude was recorded
//! for it, the estimate columns, so the CSV can be fused or imported again. An export to
//! `.mcap` writes every channel at full rate (the `ros` profile: `/imu/data` as
//! `sensor_msgs/msg/Imu`, `/attitude`, `/attitude/pose`, …) from a compact recording.
//!
//! An export brings back what a compact recording keeps only at a lower rate: the filter's
//! internal state (gyro bias, covariance, vibration) of every attitude recorded as an estimate
//! alone, recomputed by the recorded filter and checked against every recorded field on the way
//! ([`Completion`]).
//!
//! Both stream in bounded memory. A CSV export reads the recording twice: once for the columns
//! its header needs (which optional fields any sample has), once for the rows.

use super::fuse::{offline_options, refuse_overwriting_input};
use super::output::Pending;
use super::reproduce::Reproducer;
use super::{filter_config, input_metadata, report_input, stream_input, FilterChoice, Format};
use anyhow::{bail, Context, Result};
use recording::csv::{SampleColumns, SamplesCsvWriter};
use recording::estimate::has_detail;
use recording::offline_writer::OfflineWriter;
use recording::stream::{Join, Joined, MatchBy};
use recording::{ChannelPlan, ReadOptions};
use shared::{Attitude, ImuSample};
use std::collections::BTreeMap;
use std::ops::ControlFlow;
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
    let session: BTreeMap<String, String> = [
        ("tool", "attitude import csv".to_owned()),
        ("version", env!("CARGO_PKG_VERSION").to_owned()),
        ("input", input.display().to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    let pending = Pending::new(output);
    let mut w = OfflineWriter::create(pending.path(), &offline_options())
        .with_context(|| format!("cannot write {}", output.display()))?;
    w.write_metadata("session", &session)?;
    let (mut samples, mut estimates) = (0u64, 0u64);
    let mut failed = None;
    recording::csv::visit_csv(input, 4096, &mut |batch, attitudes| {
        samples += batch.len() as u64;
        estimates += attitudes.len() as u64;
        match write_in_file_order(&mut w, &batch, &attitudes) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                failed = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    if let Some(e) = failed {
        return Err(e).with_context(|| format!("cannot write {}", output.display()));
    }
    if samples == 0 {
        bail!(
            "{} has no IMU samples (no gyr_*/acc_* columns): nothing to import",
            input.display()
        );
    }
    w.finish()
        .with_context(|| format!("cannot write {}", output.display()))?;
    pending.commit()?;
    println!(
        "imported {samples} samples and {estimates} estimates from {} → {}",
        input.display(),
        output.display()
    );
    Ok(())
}

/// Writes each sample followed by the attitudes of its `seq`, then any attitudes left over,
/// logged at their device times (as `recording::write_session` orders a session).
fn write_in_file_order(
    w: &mut OfflineWriter,
    samples: &[ImuSample],
    attitudes: &[Attitude],
) -> Result<(), recording::WriteError> {
    let mut next = attitudes.iter().peekable();
    for s in samples {
        w.write_imu(s, s.t_device_ns)?;
        while let Some(a) = next.next_if(|a| a.seq == s.seq) {
            w.write_attitude(a, a.t_device_ns)?;
        }
    }
    next.try_for_each(|a| w.write_attitude(a, a.t_device_ns))
}

/// The internal state of the attitudes a recording holds as estimates alone, recomputed as
/// they are exported (see the module documentation).
struct Completion {
    /// `None` without a recorded filter, or once its history broke (an attitude without its
    /// sample) or it diverged.
    reproducer: Option<Reproducer>,
    /// Estimates written as recorded, without an internal state.
    incomplete: u64,
    /// Why some were not completed, for people.
    why_not: Option<String>,
}

impl Completion {
    fn new(input: &Path, metadata: &BTreeMap<String, BTreeMap<String, String>>) -> Self {
        let head = recording::Recording {
            path: input.to_owned(),
            metadata: metadata.clone(),
            ..recording::Recording::default()
        };
        let filter = if metadata.contains_key("fuser") {
            filter_config(&head, &FilterChoice::default())
                .and_then(|(cfg, _)| super::build_recorded_filter(&cfg, metadata))
        } else {
            Err(anyhow::anyhow!(
                "the recording does not say which filter made it"
            ))
        };
        let (reproducer, why_not) = match filter {
            Ok(f) => (Some(Reproducer::new(f)), None),
            Err(e) => (None, Some(format!("{e:#}"))),
        };
        Self {
            reproducer,
            incomplete: 0,
            why_not,
        }
    }

    /// `a`, the attitude of sample `s`, with its internal state when it can be had.
    fn complete(&mut self, s: &ImuSample, a: Attitude) -> Attitude {
        let Some(reproducer) = self.reproducer.as_mut() else {
            self.incomplete += u64::from(!has_detail(&a));
            return a;
        };
        match reproducer.step(s, &a) {
            Some(r) => r.attitude,
            None => {
                if let Some((seq, d)) = reproducer.divergence() {
                    self.why_not = Some(format!(
                        "the recorded filter does not reproduce the recording from seq {seq} \
                         (field {}: recorded {}, recomputed {})",
                        d.field, d.left, d.right
                    ));
                }
                self.reproducer = None;
                self.incomplete += u64::from(!has_detail(&a));
                a
            }
        }
    }

    /// An attitude without its sample: the filter's history breaks there.
    fn unpaired(&mut self, a: &Attitude) {
        if self.reproducer.take().is_some() {
            self.why_not = Some(format!(
                "the sample of the attitude at seq {} is not in the recording",
                a.seq
            ));
        }
        self.incomplete += u64::from(!has_detail(a));
    }

    /// Says on stderr what was left without its internal state, if anything.
    fn report(&self) {
        if self.incomplete > 0 {
            eprintln!(
                "warning: {} attitudes were recorded without the filter's internal state and \
                 are exported without it (bias, covariance and vibration NaN; no \
                 /attitude/detail): {}",
                self.incomplete,
                self.why_not.as_deref().unwrap_or("unknown reason")
            );
        }
    }
}

/// Runs `attitude export`; `allow_damaged` accepts an input with damaged chunks.
pub fn export(input: &Path, output: &Path, allow_damaged: bool) -> Result<()> {
    let format = Format::of(output)?;
    if Format::of(input)? != Format::Mcap {
        bail!(
            "the input of an export must be an .mcap recording, not {}",
            input.display()
        );
    }
    refuse_overwriting_input(input, output)?;
    match format {
        Format::Csv => export_csv(input, output, allow_damaged),
        Format::Mcap => export_mcap(input, output, allow_damaged),
    }
}

/// The first pass of a CSV export: the columns the samples need, and whether there are
/// estimates; fails on a damaged input (unless allowed) before anything is written.
fn columns_of(input: &Path, allow_damaged: bool) -> Result<SampleColumns> {
    let mut columns = SampleColumns::default();
    let mut samples = 0u64;
    let rec = stream_input(input, ReadOptions { attitudes: false }, &mut |b| {
        samples += b.samples.len() as u64;
        b.samples.iter().for_each(|s| columns.include(s));
        ControlFlow::Continue(())
    })?;
    report_input(&rec, allow_damaged)?;
    if samples == 0 {
        bail!("{} has no IMU samples to export", input.display());
    }
    columns.estimate = rec.attitude_count() > 0;
    columns.realtime_minus_monotonic_ns = realtime_minus_monotonic_ns(&input_metadata(input)?);
    Ok(columns)
}

/// How the recording host's realtime clock stood to its monotonic one, as the imu-reader
/// recorded it in its session record (recordings made before it say nothing).
fn realtime_minus_monotonic_ns(
    metadata: &std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>,
) -> Option<i64> {
    metadata
        .get("imu-reader")?
        .get("realtime_minus_monotonic_ns")?
        .parse()
        .ok()
}

fn export_csv(input: &Path, output: &Path, allow_damaged: bool) -> Result<()> {
    let columns = columns_of(input, allow_damaged)?;
    let mut completion = Completion::new(input, &input_metadata(input)?);
    let pending = Pending::new(output);
    let mut w = SamplesCsvWriter::create(pending.path(), columns)?;
    let (mut rows, mut with_estimate) = (0u64, 0u64);
    let mut failed = None;
    let mut write = |j: Joined, w: &mut SamplesCsvWriter| {
        let result = match j {
            Joined::Pair(s, a) => {
                with_estimate += 1;
                let a = completion.complete(&s, a);
                w.write(&s, Some(&a))
            }
            Joined::Sample(s) => w.write(&s, None),
            // An estimate without its sample has no row.
            Joined::Attitude(a) => {
                completion.unpaired(&a);
                return;
            }
        };
        rows += 1;
        if let Err(e) = result {
            failed.get_or_insert(e);
        }
    };
    let mut join = Join::new(MatchBy::Seq);
    stream_input(input, ReadOptions::default(), &mut |b| {
        join.push(b.samples, b.attitudes, &mut |j| write(j, &mut w));
        ControlFlow::Continue(())
    })?;
    join.finish(&mut |j| write(j, &mut w));
    if let Some(e) = failed {
        return Err(e.into());
    }
    w.finish()?;
    pending.commit()?;
    completion.report();
    println!(
        "exported {rows} samples ({with_estimate} with an estimate) from {} → {}",
        input.display(),
        output.display()
    );
    Ok(())
}

/// An export to MCAP: every channel at full rate, the input's metadata, a `session` record
/// saying so.
fn export_mcap(input: &Path, output: &Path, allow_damaged: bool) -> Result<()> {
    let metadata = input_metadata(input)?;
    let plan = ChannelPlan::everything();
    let options = recording::RecorderOptions {
        plan: plan.clone(),
        ..offline_options()
    };
    let pending = Pending::new(output);
    let mut w = OfflineWriter::create(pending.path(), &options)
        .with_context(|| format!("cannot write {}", output.display()))?;
    w.set_realtime_minus_monotonic_ns(realtime_minus_monotonic_ns(&metadata));
    for (name, values) in metadata.iter().filter(|(n, _)| n.as_str() != "session") {
        w.write_metadata(name, values)?;
    }
    let mut completion = Completion::new(input, &metadata);
    let (mut samples, mut attitudes) = (0u64, 0u64);
    let mut failed = None;
    let mut write = |j: Joined, w: &mut OfflineWriter| {
        let result = match j {
            Joined::Pair(s, a) => {
                samples += 1;
                attitudes += 1;
                let a = completion.complete(&s, a);
                w.write_imu(&s, s.t_device_ns)
                    .and_then(|()| w.write_attitude(&a, a.t_device_ns))
            }
            Joined::Sample(s) => {
                samples += 1;
                w.write_imu(&s, s.t_device_ns)
            }
            Joined::Attitude(a) => {
                attitudes += 1;
                completion.unpaired(&a);
                w.write_attitude(&a, a.t_device_ns)
            }
        };
        if let Err(e) = result {
            failed.get_or_insert(e);
        }
    };
    let mut join = Join::new(MatchBy::Seq);
    let rec = stream_input(input, ReadOptions::default(), &mut |b| {
        join.push(b.samples, b.attitudes, &mut |j| write(j, &mut w));
        ControlFlow::Continue(())
    })?;
    join.finish(&mut |j| write(j, &mut w));
    report_input(&rec, allow_damaged)?;
    if let Some(e) = failed {
        return Err(e).with_context(|| format!("cannot write {}", output.display()));
    }
    let mut session: BTreeMap<String, String> =
        metadata.get("session").cloned().unwrap_or_default();
    session.insert("tool".to_owned(), "attitude export".to_owned());
    session.insert("export_input".to_owned(), input.display().to_string());
    session.insert(
        "profile".to_owned(),
        recording::Profile::Ros.name().to_owned(),
    );
    session.extend(plan.metadata());
    w.write_metadata("session", &session)?;
    w.finish()
        .with_context(|| format!("cannot write {}", output.display()))?;
    pending.commit()?;
    completion.report();
    println!(
        "exported {samples} samples and {attitudes} attitudes on every channel at full rate \
         (ros profile) from {} → {}",
        input.display(),
        output.display()
    );
    Ok(())
}
