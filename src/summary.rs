//! The summary `attitude run` prints: computed from the recording itself, so it states what was
//! really recorded, not what the processes believe they sent. Streamed: the recording is read
//! chunk by chunk and every figure is a running sum, a counter or a fixed-size histogram, so
//! the memory does not grow with the length of the recording.

use fuser::baselines::{accelerometer_rpy, GyroIntegrator};
use fuser::eval::{AttitudeErrors, RunningErrors};
use recording::reader::{Batch, Recording};
use recording::stream::{Join, Joined};
use serde::Serialize;
use shared::seq::SeqTracker;
use shared::{Attitude, AttitudeStatus, Health, ImuSample, ProcessRole, SampleFlags};
use std::fmt::Write as _;

pub use recording::stream::MatchBy;

/// Gap accounting of one recorded stream.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StreamGaps {
    /// Messages recorded.
    pub recorded: u64,
    /// Jumps in `seq`.
    pub gaps: u64,
    /// Messages those jumps skipped.
    pub lost: u64,
}

impl StreamGaps {
    fn of(t: &SeqTracker) -> Self {
        Self {
            recorded: t.received(),
            gaps: t.gaps(),
            lost: t.lost(),
        }
    }
}

/// End-to-end latency from sample read to attitude published, µs.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Latency {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Maximum.
    pub max_us: f64,
}

/// Latencies in a fixed-size log histogram: 128 buckets per power of two, so a percentile is
/// the lower edge of the bucket the nearest rank falls in, at most 0.8 % below the exact
/// nearest-rank value (exact below 128 ns); the maximum is exact. 7424 counters, 58 KiB.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    total: u64,
    max: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; 128 + 57 * 128],
            total: 0,
            max: 0,
        }
    }
}

impl LatencyHistogram {
    fn index(v: u64) -> usize {
        if v < 128 {
            return v as usize;
        }
        let e = 63 - v.leading_zeros() as usize; // ≥ 7
        let m = ((v >> (e - 7)) & 127) as usize;
        128 + (e - 7) * 128 + m
    }

    fn lower_edge(index: usize) -> u64 {
        if index < 128 {
            return index as u64;
        }
        let (e, m) = ((index - 128) / 128 + 7, (index - 128) % 128);
        (128 + m as u64) << (e - 7)
    }

    /// Adds one latency, ns.
    pub fn push(&mut self, ns: u64) {
        self.counts[Self::index(ns)] += 1;
        self.total += 1;
        self.max = self.max.max(ns);
    }

    /// Nearest-rank percentile `p` (0–100), ns, within the bound above; 0 when empty.
    pub fn percentile(&self, p: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((p / 100.0) * self.total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &n) in self.counts.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Self::lower_edge(i).min(self.max);
            }
        }
        self.max
    }

    /// The largest latency, ns.
    pub fn max(&self) -> u64 {
        self.max
    }
}

/// What the MAVLink output did (`--mavlink`), from its health reports in `/diagnostics`.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MavlinkSummary {
    /// Attitudes it received.
    pub attitudes_in: u64,
    /// `ATTITUDE_QUATERNION`s it sent.
    pub sent: u64,
    /// MAVLink frames the link dropped (full buffer, no peer, link down).
    pub frames_dropped: u64,
    /// Sample read → `ATTITUDE_QUATERNION` sent: the medians of the per-report percentiles
    /// (one report a second) and the largest maximum.
    pub latency: Latency,
}

/// Errors of the filter and of the two single-sensor solutions against the reference.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Accuracy {
    /// The fused attitude.
    pub filter: AttitudeErrors,
    /// Accelerometer alone (roll and pitch; yaw is not observed).
    pub accelerometer_only: AttitudeErrors,
    /// Gyro alone, integrated from level without bias correction.
    pub gyro_only: AttitudeErrors,
}

/// Whether a sample carries a reference orientation that can be scored against: flagged, finite
/// and of (nearly) unit norm, and not left out of the data set's metric
/// ([`SampleFlags::UNSCORED`]). An all-zero or NaN quaternion is no truth, whatever the flag
/// says.
fn has_usable_reference(s: &ImuSample) -> bool {
    let n2: f64 = s.reference_q.iter().map(|v| v * v).sum();
    s.has(SampleFlags::REFERENCE)
        && !s.has(SampleFlags::UNSCORED)
        && n2.is_finite()
        && (0.81..=1.21).contains(&n2)
}

/// The errors of the filter and of the two single-sensor solutions, accumulated as the samples
/// (each with its estimate, if it has one) stream by, in constant memory.
#[derive(Debug, Clone, Default)]
pub struct AccuracyRun {
    /// The estimate's errors, for every estimate whose sample has a reference.
    pub filter: RunningErrors,
    /// The accelerometer alone.
    pub accelerometer_only: RunningErrors,
    /// The gyro alone, integrated over every sample from level.
    pub gyro_only: RunningErrors,
    /// Estimates without a matching sample with a reference.
    pub unmatched: usize,
    /// Samples with a usable reference.
    pub references: u64,
    integrator: GyroIntegrator,
    /// Estimates seen, and those flagged HEADING_OBSERVED.
    estimates: u64,
    heading_observed: u64,
}

impl AccuracyRun {
    /// An empty run; with `window_s`, the filter's errors are also kept per window.
    pub fn new(window_s: Option<f64>) -> Self {
        Self {
            filter: window_s.map_or_else(RunningErrors::new, RunningErrors::with_windows),
            ..Self::default()
        }
    }

    /// One item of the join of the reference samples with the estimates.
    pub fn push(&mut self, item: &Joined) {
        match item {
            Joined::Pair(s, a) => self.sample(s, Some(a)),
            Joined::Sample(s) => self.sample(s, None),
            Joined::Attitude(a) => {
                self.estimate(a);
                self.unmatched += 1;
            }
        }
    }

    fn estimate(&mut self, a: &Attitude) {
        self.estimates += 1;
        if a.status.contains(AttitudeStatus::HEADING_OBSERVED) {
            self.heading_observed += 1;
        }
    }

    fn sample(&mut self, s: &ImuSample, estimate: Option<&Attitude>) {
        let usable = has_usable_reference(s);
        if let Some(a) = estimate {
            self.estimate(a);
            if usable {
                self.filter
                    .push_rpy(a.t_device_ns, a.rpy_rad, s.reference_q);
            } else {
                self.unmatched += 1;
            }
        }
        let g = self.integrator.step(s);
        if usable {
            self.references += 1;
            self.gyro_only.push_rpy(s.t_device_ns, g, s.reference_q);
            if let Some(rpy) = accelerometer_rpy(s) {
                self.accelerometer_only
                    .push_rpy(s.t_device_ns, rpy, s.reference_q);
            }
        }
    }

    /// Estimates seen.
    pub fn estimates(&self) -> u64 {
        self.estimates
    }

    /// Whether the filter has a heading reference (at least half of its estimates flagged
    /// HEADING_OBSERVED, as [`fuser::filter::heading_observed`] decides).
    pub fn heading_observed(&self) -> bool {
        self.estimates > 0 && self.heading_observed * 2 >= self.estimates
    }

    /// The statistics; `None` when no sample had a usable reference.
    pub fn stats(&self) -> Option<Accuracy> {
        (self.references > 0).then(|| Accuracy {
            filter: self.filter.stats(),
            accelerometer_only: self.accelerometer_only.stats(),
            gyro_only: self.gyro_only.stats(),
        })
    }
}

/// What `attitude run` reports.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    /// The recording.
    pub output: String,
    /// Samples the imu-reader published (its final health report), if recorded.
    pub samples_read: Option<u64>,
    /// Attitudes the fuser published (its final health report), if recorded.
    pub samples_fused: Option<u64>,
    /// Gaps the fuser saw in its input.
    pub fuser_input_gaps: Option<u64>,
    /// Samples the fuser rejected.
    pub fuser_rejected: Option<u64>,
    /// New time bases the fuser took (its device time jumped), per its final report.
    pub fuser_time_jumps: Option<u64>,
    /// `/imu/sample` as recorded.
    pub imu_logged: StreamGaps,
    /// `/attitude/detail` as recorded.
    pub attitude_logged: StreamGaps,
    /// Latency of the recorded attitudes.
    pub latency: Latency,
    /// The MAVLink output, when one ran and reported.
    pub mavlink: Option<MavlinkSummary>,
    /// Accuracy against the samples' reference orientation (`None` without a reference).
    pub accuracy: Option<Accuracy>,
    /// Whether the recorded filter has a heading reference, so that its yaw error is an
    /// accuracy figure (false: its yaw is the integrated gyro, shown in brackets).
    pub yaw_observed: bool,
    /// Whether the file was closed properly.
    pub complete: bool,
    /// Services that died and were restarted (or given up) during the run, one line each.
    pub incidents: Vec<String>,
    /// Files the recording went on in after the first one (a restarted logger, a recording
    /// resumed after a full disk), in order.
    pub continued_in: Vec<String>,
}

/// The summary of a recording, built as its batches stream by.
#[derive(Debug)]
pub struct SummaryBuilder {
    join: Join,
    accuracy: AccuracyRun,
    imu: SeqTracker,
    attitude: SeqTracker,
    latency: LatencyHistogram,
    final_reader: Option<Health>,
    final_fuser: Option<Health>,
    final_mavlink: Option<Health>,
    /// The MAVLink output's per-report latency percentiles, ns: one pair a second, so a 2 h
    /// flight holds 7200 of them (115 kB); their medians are the summary's.
    mavlink_p50_ns: Vec<u64>,
    mavlink_p99_ns: Vec<u64>,
    mavlink_max_ns: u64,
    /// Attitudes flagged `REJECTED_INPUT`: the fuser's rejections where no fuser reported
    /// (a recording made by the offline `fuse`).
    attitudes_rejected: u64,
}

impl Default for SummaryBuilder {
    fn default() -> Self {
        Self {
            join: Join::new(MatchBy::Seq),
            accuracy: AccuracyRun::new(None),
            imu: SeqTracker::default(),
            attitude: SeqTracker::default(),
            latency: LatencyHistogram::default(),
            final_reader: None,
            final_fuser: None,
            final_mavlink: None,
            mavlink_p50_ns: Vec::new(),
            mavlink_p99_ns: Vec::new(),
            mavlink_max_ns: 0,
            attitudes_rejected: 0,
        }
    }
}

impl SummaryBuilder {
    /// Takes one batch of the recording (in file order).
    pub fn push(&mut self, batch: Batch) {
        for s in &batch.samples {
            self.imu.observe(s.seq);
        }
        for a in &batch.attitudes {
            self.attitude.observe(a.seq);
            self.attitudes_rejected +=
                u64::from(a.status.contains(shared::AttitudeStatus::REJECTED_INPUT));
            self.latency
                .push(a.t_host_publish_ns.saturating_sub(a.t_host_read_ns));
        }
        for h in &batch.health {
            if h.role == ProcessRole::Mavlink as u32 && h.latency_p50_ns > 0 {
                self.mavlink_p50_ns.push(h.latency_p50_ns);
                self.mavlink_p99_ns.push(h.latency_p99_ns);
                self.mavlink_max_ns = self.mavlink_max_ns.max(h.latency_max_ns);
            }
            if h.final_report == 1 && h.role == ProcessRole::Mavlink as u32 {
                self.final_mavlink = Some(*h);
            }
            if h.final_report == 1 {
                if h.role == ProcessRole::ImuReader as u32 {
                    self.final_reader = Some(*h);
                } else if h.role == ProcessRole::Fuser as u32 {
                    self.final_fuser = Some(*h);
                }
            }
        }
        let accuracy = &mut self.accuracy;
        self.join
            .push(batch.samples, batch.attitudes, &mut |j| accuracy.push(&j));
    }

    /// The summary, once every batch was pushed; `rec` describes the file.
    pub fn finish(mut self, rec: &Recording) -> Summary {
        let accuracy = &mut self.accuracy;
        self.join.finish(&mut |j| accuracy.push(&j));
        let us = |ns: u64| ns as f64 / 1000.0;
        let (reader, fuser) = (self.final_reader, self.final_fuser);
        let median = |v: &mut Vec<u64>| {
            v.sort_unstable();
            v.get(v.len() / 2).copied().unwrap_or(0)
        };
        let (mut p50, mut p99) = (
            std::mem::take(&mut self.mavlink_p50_ns),
            std::mem::take(&mut self.mavlink_p99_ns),
        );
        let mavlink = self.final_mavlink.map(|last| MavlinkSummary {
            attitudes_in: last.samples_in,
            sent: last.samples_out,
            frames_dropped: last.overruns,
            latency: Latency {
                p50_us: us(median(&mut p50)),
                p99_us: us(median(&mut p99)),
                max_us: us(self.mavlink_max_ns),
            },
        });
        Summary {
            output: rec.path.display().to_string(),
            samples_read: reader.map(|h| h.samples_out),
            samples_fused: fuser.map(|h| h.samples_out),
            fuser_input_gaps: fuser.map(|h| h.gaps),
            // Without a fuser's report (offline `fuse` wrote the file) the attitudes say it.
            fuser_rejected: fuser
                .map(|h| h.rejected)
                .or_else(|| (self.attitude.received() > 0).then_some(self.attitudes_rejected)),
            fuser_time_jumps: fuser.map(|h| h.time_jumps),
            imu_logged: StreamGaps::of(&self.imu),
            attitude_logged: StreamGaps::of(&self.attitude),
            latency: Latency {
                p50_us: us(self.latency.percentile(50.0)),
                p99_us: us(self.latency.percentile(99.0)),
                max_us: us(self.latency.max()),
            },
            mavlink,
            accuracy: self.accuracy.stats(),
            yaw_observed: self.accuracy.heading_observed(),
            complete: rec.complete,
            incidents: Vec::new(),
            continued_in: Vec::new(),
        }
    }
}

/// Computes the summary of a recording read whole (its samples, attitudes and health).
pub fn summarize_recording(rec: &Recording) -> Summary {
    let mut b = SummaryBuilder::default();
    b.push(Batch {
        samples: rec.samples.clone(),
        attitudes: rec.attitudes.clone(),
        health: rec.health.clone(),
    });
    b.finish(rec)
}

/// Streams the recording (or its parts) at `path` into a summary, in bounded memory; also
/// returns what describes the file (its damage, say).
pub fn summarize_file(
    path: &std::path::Path,
) -> Result<(Summary, Recording), recording::ReadError> {
    let mut b = SummaryBuilder::default();
    let rec = recording::split::visit_recording_or_parts(
        path,
        recording::ReadOptions::default(),
        &mut |batch| {
            b.push(batch);
            std::ops::ControlFlow::Continue(())
        },
    )?;
    let summary = b.finish(&rec);
    Ok((summary, rec))
}

/// The summary for people.
pub fn render(s: &Summary) -> String {
    let opt = |v: Option<u64>| v.map_or("?".to_owned(), |v| v.to_string());
    let mut out = String::new();
    let _ = writeln!(
        out,
        "recording    {}{}",
        s.output,
        if s.complete {
            ""
        } else {
            " (NOT closed properly)"
        }
    );
    let _ = writeln!(
        out,
        "samples      read {}  fused {}  logged {} (imu) / {} (attitude)",
        opt(s.samples_read),
        opt(s.samples_fused),
        s.imu_logged.recorded,
        s.attitude_logged.recorded
    );
    let _ = writeln!(
        out,
        "gaps         imu {} ({} lost)  attitude {} ({} lost)  at fuser input {}  rejected {}  \
         time jumps {}",
        s.imu_logged.gaps,
        s.imu_logged.lost,
        s.attitude_logged.gaps,
        s.attitude_logged.lost,
        opt(s.fuser_input_gaps),
        opt(s.fuser_rejected),
        opt(s.fuser_time_jumps)
    );
    let _ = writeln!(
        out,
        "latency      read → attitude published: p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs",
        s.latency.p50_us, s.latency.p99_us, s.latency.max_us
    );
    if let Some(m) = &s.mavlink {
        let _ = writeln!(
            out,
            "mavlink      sent {} of {} attitudes, {} frames dropped; read → sent: p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs",
            m.sent, m.attitudes_in, m.frames_dropped, m.latency.p50_us, m.latency.p99_us, m.latency.max_us
        );
    }
    match &s.accuracy {
        None => {
            let _ = writeln!(
                out,
                "accuracy     no reference orientation in the recording"
            );
        }
        Some(a) => {
            render_accuracy(&mut out, a, s.yaw_observed);
            if !s.yaw_observed {
                let _ = writeln!(
                    out,
                    "             (yaw): the filter has no heading reference; its yaw is the integrated gyro"
                );
            }
        }
    }
    for line in &s.incidents {
        let _ = writeln!(out, "incident     {line}");
    }
    for path in &s.continued_in {
        let _ = writeln!(out, "continued in {path}");
    }
    out
}

/// The accuracy table: RMSE / max per angle and solution, in degrees. Without a heading
/// reference the filter's yaw is gyro-integrated and shown in brackets.
pub fn render_accuracy(out: &mut String, a: &Accuracy, yaw_observed: bool) {
    let _ = writeln!(
        out,
        "accuracy     error against the reference, degrees: RMSE / max"
    );
    let _ = writeln!(
        out,
        "             {:<20} {:>15} {:>15} {:>15} {:>15}",
        "", "roll", "pitch", "yaw", "inclination"
    );
    for (name, e) in [
        ("filter", &a.filter),
        ("accelerometer only", &a.accelerometer_only),
        ("gyro only", &a.gyro_only),
    ] {
        let cell = |x: &fuser::eval::ErrorStats| format!("{:.3} / {:.3}", x.rmse_deg, x.max_deg);
        let yaw = match name {
            "accelerometer only" => "-".to_owned(),
            "filter" if !yaw_observed => format!("({})", cell(&e.yaw)),
            _ => cell(&e.yaw),
        };
        let _ = writeln!(
            out,
            "             {:<20} {:>15} {:>15} {:>15} {:>15}",
            name,
            cell(&e.roll),
            cell(&e.pitch),
            yaw,
            cell(&e.inclination)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u64, reference_q: [f64; 4]) -> ImuSample {
        ImuSample {
            seq,
            t_device_ns: seq * 10_000_000,
            acc_mps2: [0.0, 0.0, 9.80665],
            reference_q,
            flags: SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE,
            ..ImuSample::default()
        }
    }

    fn run(samples: &[ImuSample], attitudes: &[Attitude]) -> AccuracyRun {
        let mut join = Join::new(MatchBy::Seq);
        let mut acc = AccuracyRun::new(None);
        join.push(samples.to_vec(), attitudes.to_vec(), &mut |j| acc.push(&j));
        join.finish(&mut |j| acc.push(&j));
        acc
    }

    #[test]
    fn an_all_zero_or_nan_reference_is_no_truth_to_score_against() {
        let attitudes: Vec<Attitude> = (0..4)
            .map(|seq| Attitude {
                seq,
                ..Attitude::default()
            })
            .collect();
        let zero = [sample(0, [0.0; 4]), sample(1, [f64::NAN, 0.0, 0.0, 0.0])];
        assert!(run(&zero, &attitudes).stats().is_none());
        let mixed = [
            sample(0, [0.0; 4]),
            sample(1, [1.0, 0.0, 0.0, 0.0]),
            sample(2, [f64::NAN; 4]),
            sample(3, [1.0, 0.0, 0.0, 0.0]),
        ];
        let acc = run(&mixed, &attitudes);
        assert_eq!(acc.filter.len(), 2);
        assert_eq!(acc.unmatched, 2);
    }

    #[test]
    fn latency_percentiles_from_the_histogram_are_within_a_percent_of_the_exact_ones() {
        let mut h = LatencyHistogram::default();
        let mut exact: Vec<u64> = (0..100_000u64)
            .map(|i| 20_000 + (i * 7919) % 300_000 + (i % 97) * 1000)
            .collect();
        for &v in &exact {
            h.push(v);
        }
        let s = shared::latency::summarize(&mut exact);
        for (p, want) in [(50.0, s.p50_ns), (99.0, s.p99_ns)] {
            let got = h.percentile(p);
            assert!(
                got <= want && got as f64 >= want as f64 * 0.992,
                "{p}: {got} {want}"
            );
        }
        assert_eq!(h.max(), s.max_ns);
        assert_eq!(LatencyHistogram::default().percentile(50.0), 0);
        let mut small = LatencyHistogram::default();
        small.push(5);
        assert_eq!(small.percentile(99.0), 5);
    }
}
