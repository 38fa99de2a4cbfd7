//! `attitude bench [--filter NAME]… [--samples N] [--json]`: each filter's in-memory
//! throughput on one thread, so that a user sees what a companion computer can afford.
//!
//! The motion is made once, in memory, by the synthetic source (the `synthetic` crate, the
//! `custom` profile): 1 kHz, several sinusoids on every angle (up to 60° of roll, yaw turning
//! through ±150°), rotor vibration, white noise and a gyro bias, so that the accelerometer's
//! size varies as on a flying vehicle and the filters take the branches real data makes them
//! take. Each filter is built as the fuser builds it (`FilterConfig { filter, .. }.build()`)
//! and stepped through `Filter::step` once per sample, its output passed through
//! `std::hint::black_box`. One warm-up pass, then `--repeats` timed passes, each from a fresh
//! filter; the median pass is reported.

use anyhow::{anyhow, bail, Context, Result};
use fuser::filter::{FilterConfig, FilterKind};
use serde::Serialize;
use shared::ImuSample;
use std::fmt::Write as _;
use std::hint::black_box;
use std::time::Instant;
use synthetic::{Axis, MotionSpec, Profile, Sinusoid, Synthetic, SyntheticConfig};

/// Rate of the motion, Hz.
const MOTION_RATE_HZ: f64 = 1000.0;
/// The rate a user asks about: what share of a core one filter takes at 2 kHz.
const REFERENCE_RATE_HZ: f64 = 2000.0;
/// The build profile this binary was made with.
const BUILD: &str = if cfg!(debug_assertions) {
    "debug"
} else {
    "release"
};
/// Seed of the motion's noise: every run steps the same samples.
const MOTION_SEED: u64 = 8;

/// The standard motion: a quad-rotor's slow manoeuvres, a faster wobble, vibration and noise.
pub fn motion_spec() -> MotionSpec {
    let sine = |axis, amplitude_deg, frequency_hz, phase_deg| Sinusoid {
        axis,
        amplitude_deg,
        frequency_hz,
        phase_deg,
    };
    MotionSpec {
        rate_hz: MOTION_RATE_HZ,
        motion: vec![
            sine(Axis::Roll, 45.0, 0.11, 0.0),
            sine(Axis::Roll, 15.0, 1.3, 40.0),
            sine(Axis::Pitch, 35.0, 0.07, 90.0),
            sine(Axis::Pitch, 8.0, 2.1, 10.0),
            sine(Axis::Yaw, 150.0, 0.02, 0.0),
            sine(Axis::Yaw, 10.0, 0.9, 70.0),
        ],
        acc_noise_std_mps2: 0.05,
        gyro_noise_std_radps: 0.004,
        gyro_bias_radps: [0.02, -0.015, 0.01],
        vibration_amplitude_mps2: 1.5,
        vibration_frequency_hz: 137.0,
        gravity_mps2: shared::frames::STANDARD_GRAVITY_MPS2,
    }
}

/// `n` samples of the standard motion.
pub fn standard_motion(n: usize) -> Result<Vec<ImuSample>> {
    let cfg = SyntheticConfig {
        profile: Profile::Custom,
        seed: MOTION_SEED,
        duration_s: n as f64 / MOTION_RATE_HZ,
        realtime: false,
        custom: motion_spec(),
        ..SyntheticConfig::default()
    };
    let samples: Vec<ImuSample> = Synthetic::new(&cfg)
        .context("the standard motion's configuration")?
        .take(n)
        .collect();
    if samples.len() != n {
        bail!("the synthetic source gave {} of {n} samples", samples.len());
    }
    Ok(samples)
}

/// One filter's figures.
#[derive(Debug, Clone, Serialize)]
pub struct FilterBench {
    /// The filter's configuration name.
    pub filter: &'static str,
    /// Median of the timed passes, samples per second.
    pub samples_per_s: f64,
    /// Median of the timed passes, ns per `step`.
    pub ns_per_step: f64,
    /// Fastest and slowest pass, ns per step.
    pub ns_per_step_min: f64,
    /// Slowest pass, ns per step.
    pub ns_per_step_max: f64,
    /// Share of one core the filter alone takes at 2 kHz, %.
    pub core_percent_at_2khz: f64,
    /// Every pass, ns per step, in the order run.
    pub passes_ns_per_step: Vec<f64>,
}

/// What `attitude bench` reports (`--json` prints this).
#[derive(Debug, Clone, Serialize)]
pub struct Bench {
    /// Samples per pass.
    pub samples: usize,
    /// Timed passes per filter (after one warm-up pass).
    pub repeats: usize,
    /// The motion's sample rate, Hz.
    pub motion_rate_hz: f64,
    /// The processor, as `/proc/cpuinfo` names it (empty when unknown).
    pub cpu: String,
    /// `release` or `debug`: a debug build's figures say nothing of the filters' speed.
    pub build: &'static str,
    /// One entry per filter, in the order asked.
    pub filters: Vec<FilterBench>,
}

/// The filters to run: the ones named, else every filter there is.
pub fn filters_to_run(named: &[FilterKind]) -> Vec<FilterKind> {
    if named.is_empty() {
        <FilterKind as clap::ValueEnum>::value_variants().to_vec()
    } else {
        let mut v: Vec<FilterKind> = Vec::with_capacity(named.len());
        for kind in named {
            if !v.contains(kind) {
                v.push(*kind);
            }
        }
        v
    }
}

/// One pass: a fresh filter stepped over every sample; the time taken, s.
fn pass(kind: FilterKind, samples: &[ImuSample]) -> Result<f64> {
    let mut filter = FilterConfig {
        filter: kind,
        ..FilterConfig::default()
    }
    .build()
    .map_err(|e| anyhow!("cannot build the {} filter: {e}", kind.name()))?;
    let start = Instant::now();
    for s in samples {
        black_box(filter.step(black_box(s)));
    }
    Ok(start.elapsed().as_secs_f64())
}

fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

/// Measures `kind` on `samples`: a warm-up pass (at most 100 000 samples), then `repeats`
/// timed ones.
pub fn bench_filter(
    kind: FilterKind,
    samples: &[ImuSample],
    repeats: usize,
) -> Result<FilterBench> {
    pass(kind, &samples[..samples.len().min(100_000)])?;
    let mut passes = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        passes.push(pass(kind, samples)? * 1e9 / samples.len() as f64);
    }
    let mut sorted = passes.clone();
    sorted.sort_by(f64::total_cmp);
    let ns = median(&sorted);
    Ok(FilterBench {
        filter: kind.name(),
        samples_per_s: 1e9 / ns,
        ns_per_step: ns,
        ns_per_step_min: sorted[0],
        ns_per_step_max: sorted[sorted.len() - 1],
        core_percent_at_2khz: 100.0 * ns * 1e-9 * REFERENCE_RATE_HZ,
        passes_ns_per_step: passes,
    })
}

fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, name)| name.trim().to_owned())
        })
        .unwrap_or_default()
}

/// Runs `attitude bench`.
pub fn run(named: &[FilterKind], samples: usize, repeats: usize, json: bool) -> Result<()> {
    if samples == 0 {
        bail!("--samples must be at least 1");
    }
    if repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let kinds = filters_to_run(named);
    if BUILD == "debug" {
        eprintln!(
            "note: this is a debug build, many times slower than a release one: measure with \
             `cargo run --release -- bench` or an installed binary"
        );
    }
    if !json {
        eprintln!("making {samples} samples of the standard motion ({MOTION_RATE_HZ} Hz)…");
    }
    let motion = standard_motion(samples)?;
    let mut filters = Vec::with_capacity(kinds.len());
    for kind in kinds {
        if !json {
            eprintln!("{}: 1 warm-up + {repeats} passes…", kind.name());
        }
        filters.push(bench_filter(kind, &motion, repeats)?);
    }
    let bench = Bench {
        samples,
        repeats,
        motion_rate_hz: MOTION_RATE_HZ,
        cpu: cpu_name(),
        build: BUILD,
        filters,
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&bench)?);
    } else {
        print!("{}", render(&bench));
    }
    Ok(())
}

/// The table, for people.
pub fn render(b: &Bench) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "one thread, {} samples of the standard motion, median of {} passes{}\n",
        b.samples,
        b.repeats,
        if b.cpu.is_empty() {
            String::new()
        } else {
            format!(" on {}", b.cpu)
        }
    );
    let _ = writeln!(
        out,
        "{:<10} {:>14} {:>12} {:>18} {:>20}",
        "filter", "samples/s", "ns/step", "(min … max)", "at 2 kHz (% core)"
    );
    for f in &b.filters {
        let _ = writeln!(
            out,
            "{:<10} {:>14} {:>12.1} {:>18} {:>20.3}",
            f.filter,
            format!("{:.2} M", f.samples_per_s / 1e6),
            f.ns_per_step,
            format!("({:.0} … {:.0})", f.ns_per_step_min, f.ns_per_step_max),
            f.core_percent_at_2khz
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_filter_is_benched_when_none_is_named() {
        let all = filters_to_run(&[]);
        assert_eq!(
            all.len(),
            <FilterKind as clap::ValueEnum>::value_variants().len()
        );
        assert!(all.contains(&FilterKind::default()));
    }

    #[test]
    fn the_standard_motion_is_the_same_every_time() {
        let a = standard_motion(500).unwrap();
        let b = standard_motion(500).unwrap();
        assert_eq!(a.len(), 500);
        assert!(a.iter().zip(&b).all(|(x, y)| x.gyro_radps == y.gyro_radps
            && x.acc_mps2 == y.acc_mps2
            && x.t_device_ns == y.t_device_ns));
        // 1 kHz device time.
        assert_eq!(a[1].t_device_ns - a[0].t_device_ns, 1_000_000);
    }

    #[test]
    fn the_median_of_an_even_count_is_the_middle_mean() {
        assert_eq!(median(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        assert_eq!(median(&[1.0, 2.0, 9.0]), 2.0);
    }
}
