//! The summary `attitude run` prints: computed from the recording itself, so it states what was
//! really recorded, not what the processes believe they sent.

use fuser::baselines::{accelerometer_rpy, GyroIntegrator};
use fuser::eval::{AttitudeErrors, ErrorSeries};
use recording::reader::Recording;
use serde::Serialize;
use shared::latency::summarize;
use shared::seq::SeqTracker;
use shared::{Attitude, ImuSample, ProcessRole, SampleFlags};
use std::collections::HashMap;
use std::fmt::Write as _;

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
    fn of(seqs: impl Iterator<Item = u64>) -> Self {
        let mut t = SeqTracker::default();
        seqs.for_each(|s| {
            t.observe(s);
        });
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

/// How an estimate is paired with the sample that holds its reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatchBy {
    /// The same `seq` (estimate and samples from one recording).
    Seq,
    /// The same device time `t_device_ns` (samples from another file).
    DeviceTime,
}

/// Per-sample errors of the filter and of the two single-sensor solutions.
#[derive(Debug, Clone, Default)]
pub struct AccuracySeries {
    /// The estimate's errors, for every estimate whose sample has a reference.
    pub filter: ErrorSeries,
    /// The accelerometer alone.
    pub accelerometer_only: ErrorSeries,
    /// The gyro alone, integrated over every sample from level.
    pub gyro_only: ErrorSeries,
    /// Estimates without a matching sample with a reference.
    pub unmatched: usize,
}

/// Whether a sample carries a reference orientation that can be scored against: flagged, finite
/// and of (nearly) unit norm. An all-zero or NaN quaternion is no truth, whatever the flag says.
fn has_usable_reference(s: &ImuSample) -> bool {
    let n2: f64 = s.reference_q.iter().map(|v| v * v).sum();
    s.has(SampleFlags::REFERENCE) && n2.is_finite() && (0.81..=1.21).contains(&n2)
}

impl AccuracySeries {
    /// Errors against the reference orientation of `samples` (`None` when no sample has one).
    pub fn compute(samples: &[ImuSample], attitudes: &[Attitude], by: MatchBy) -> Option<Self> {
        if !samples.iter().any(has_usable_reference) {
            return None;
        }
        let key = |seq: u64, t: u64| match by {
            MatchBy::Seq => seq,
            MatchBy::DeviceTime => t,
        };
        let index: HashMap<u64, usize> = samples
            .iter()
            .enumerate()
            .map(|(i, s)| (key(s.seq, s.t_device_ns), i))
            .collect();
        let mut out = Self::default();
        for a in attitudes {
            match index.get(&key(a.seq, a.t_device_ns)).map(|&i| &samples[i]) {
                Some(s) if has_usable_reference(s) => {
                    out.filter.push_rpy(a.t_device_ns, a.rpy_rad, s.reference_q)
                }
                _ => out.unmatched += 1,
            }
        }
        let mut integrator = GyroIntegrator::default();
        for s in samples {
            let g = integrator.step(s);
            if has_usable_reference(s) {
                out.gyro_only.push_rpy(s.t_device_ns, g, s.reference_q);
                if let Some(rpy) = accelerometer_rpy(s) {
                    out.accelerometer_only
                        .push_rpy(s.t_device_ns, rpy, s.reference_q);
                }
            }
        }
        Some(out)
    }

    /// The statistics.
    pub fn stats(&self) -> Accuracy {
        Accuracy {
            filter: self.filter.stats(),
            accelerometer_only: self.accelerometer_only.stats(),
            gyro_only: self.gyro_only.stats(),
        }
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
}

/// Computes the summary of a recording.
pub fn summarize_recording(rec: &Recording) -> Summary {
    let final_of = |role: ProcessRole| {
        rec.health
            .iter()
            .rev()
            .find(|h| h.role == role as u32 && h.final_report == 1)
    };
    let reader = final_of(ProcessRole::ImuReader);
    let fuser = final_of(ProcessRole::Fuser);

    let mut latencies: Vec<u64> = rec
        .attitudes
        .iter()
        .map(|a| a.t_host_publish_ns.saturating_sub(a.t_host_read_ns))
        .collect();
    let l = summarize(&mut latencies);
    let us = |ns: u64| ns as f64 / 1000.0;

    let accuracy =
        AccuracySeries::compute(&rec.samples, &rec.attitudes, MatchBy::Seq).map(|a| a.stats());
    let yaw_observed = fuser::filter::heading_observed(&rec.attitudes);
    let mavlink = final_of(ProcessRole::Mavlink).map(|last| {
        let reports: Vec<_> = rec
            .health
            .iter()
            .filter(|h| h.role == ProcessRole::Mavlink as u32 && h.latency_p50_ns > 0)
            .collect();
        let median = |mut v: Vec<u64>| summarize(&mut v).p50_ns;
        MavlinkSummary {
            attitudes_in: last.samples_in,
            sent: last.samples_out,
            frames_dropped: last.overruns,
            latency: Latency {
                p50_us: us(median(reports.iter().map(|h| h.latency_p50_ns).collect())),
                p99_us: us(median(reports.iter().map(|h| h.latency_p99_ns).collect())),
                max_us: us(reports.iter().map(|h| h.latency_max_ns).max().unwrap_or(0)),
            },
        }
    });

    Summary {
        output: rec.path.display().to_string(),
        samples_read: reader.map(|h| h.samples_out),
        samples_fused: fuser.map(|h| h.samples_out),
        fuser_input_gaps: fuser.map(|h| h.gaps),
        fuser_rejected: fuser.map(|h| h.rejected),
        imu_logged: StreamGaps::of(rec.samples.iter().map(|s| s.seq)),
        attitude_logged: StreamGaps::of(rec.attitudes.iter().map(|a| a.seq)),
        latency: Latency {
            p50_us: us(l.p50_ns),
            p99_us: us(l.p99_ns),
            max_us: us(l.max_ns),
        },
        mavlink,
        accuracy,
        yaw_observed,
        complete: rec.complete,
    }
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
        "gaps         imu {} ({} lost)  attitude {} ({} lost)  at fuser input {}  rejected {}",
        s.imu_logged.gaps,
        s.imu_logged.lost,
        s.attitude_logged.gaps,
        s.attitude_logged.lost,
        opt(s.fuser_input_gaps),
        opt(s.fuser_rejected)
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

    #[test]
    fn an_all_zero_or_nan_reference_is_no_truth_to_score_against() {
        let attitudes: Vec<Attitude> = (0..4)
            .map(|seq| Attitude {
                seq,
                ..Attitude::default()
            })
            .collect();
        let zero = [sample(0, [0.0; 4]), sample(1, [f64::NAN, 0.0, 0.0, 0.0])];
        assert!(AccuracySeries::compute(&zero, &attitudes, MatchBy::Seq).is_none());
        let mixed = [
            sample(0, [0.0; 4]),
            sample(1, [1.0, 0.0, 0.0, 0.0]),
            sample(2, [f64::NAN; 4]),
            sample(3, [1.0, 0.0, 0.0, 0.0]),
        ];
        let series = AccuracySeries::compute(&mixed, &attitudes, MatchBy::Seq).unwrap();
        assert_eq!(series.filter.len(), 2);
        assert_eq!(series.unmatched, 2);
    }
}
