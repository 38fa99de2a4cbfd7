//! The clock sync's error against the truth for each delay pattern, beside the arrival time's,
//! and its cost per sample: the figures of BENCHMARKS.md ("Clock sync").
//!
//! `cargo run --release -p attitude-shared --example clock_sync_errors`
//!
//! Every run: 400 Hz for 60 s on a device clock 100 ppm fast (and −150 ppm), errors of the
//! samples after the first 10 s, once the smallest delay of those samples (the constant no
//! one-way estimator can observe) is removed (with a step in the delay: from 2 s after it,
//! against the new minimum); 8 seeds each, the worst seed's figures shown.

use shared::clock_sync::simulate::{abs_percentile, errors, pairs, rms, DelayPattern};
use shared::clock_sync::{ClockSync, ClockSyncConfig};
use std::time::Instant;

const MS: u64 = 1_000_000;

/// A pattern's name, the pattern, and a step of the minimum delay (from sample, by ns).
type Case = (&'static str, DelayPattern, Option<(usize, i64)>);

fn main() {
    let patterns: [Case; 7] = [
        (
            "FTDI latency timer 16 ms (+50 µs host jitter)",
            DelayPattern::LatencyTimer {
                period_ns: 16 * MS,
                jitter_ns: 50_000,
            },
            None,
        ),
        (
            "latency timer 1 ms (ASYNC_LOW_LATENCY)",
            DelayPattern::LatencyTimer {
                period_ns: MS,
                jitter_ns: 50_000,
            },
            None,
        ),
        (
            "uniform 0–4 ms, in order",
            DelayPattern::UniformInOrder { max_ns: 4 * MS },
            None,
        ),
        (
            "uniform 0–16 ms, in order (hard: few samples near the minimum)",
            DelayPattern::UniformInOrder { max_ns: 16 * MS },
            None,
        ),
        (
            "exponential, mean 2 ms, a 40 ms stall every 997 samples",
            DelayPattern::HeavyTail {
                mean_ns: 2 * MS,
                stall_every: 997,
                stall_ns: 40 * MS,
            },
            None,
        ),
        (
            "FTDI 16 ms, the minimum delay 3 ms lower from 30 s on",
            DelayPattern::LatencyTimer {
                period_ns: 16 * MS,
                jitter_ns: 50_000,
            },
            Some((30 * 400, -3 * MS as i64)),
        ),
        (
            "FTDI 16 ms, the minimum delay 3 ms higher from 30 s on",
            DelayPattern::LatencyTimer {
                period_ns: 16 * MS,
                jitter_ns: 50_000,
            },
            Some((30 * 400, 3 * MS as i64)),
        ),
    ];
    println!("| delay pattern | skew | estimate RMS | estimate p99 | arrival RMS | arrival p99 |");
    println!("|---|---|---|---|---|---|");
    for (name, pattern, step) in patterns {
        for skew in [100.0, -150.0] {
            let mut worst = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            for seed in 1..=8u64 {
                let p = pairs(
                    60 * 400,
                    2_500_000,
                    7_000_000_000 + seed * 1_234_567,
                    seed * 987_654_321,
                    skew,
                    // A step down needs room below.
                    if step.is_some() { 4 * MS } else { 500_000 },
                    pattern,
                    step,
                    seed,
                );
                let mut sync = ClockSync::new(ClockSyncConfig::default());
                // A step: errors from 2 s after it (a step up is believed after 1 s), against
                // the new minimum delay.
                let from = step.map_or(10 * 400, |(at, _)| at + 2 * 400);
                let (est, arr, _) = errors(&mut sync, &p, from);
                worst.0 = worst.0.max(rms(&est));
                worst.1 = worst.1.max(abs_percentile(&est, 99.0));
                worst.2 = worst.2.max(rms(&arr));
                worst.3 = worst.3.max(abs_percentile(&arr, 99.0));
            }
            println!(
                "| {name} | {skew:+} ppm | {:.0} µs | {:.0} µs | {:.0} µs | {:.0} µs |",
                worst.0 / 1e3,
                worst.1 / 1e3,
                worst.2 / 1e3,
                worst.3 / 1e3
            );
        }
    }
    // Cost per sample: one update per pair, a million pairs at 2 kHz.
    let p = pairs(
        1_000_000,
        500_000,
        1_000_000_000,
        0,
        100.0,
        500_000,
        DelayPattern::LatencyTimer {
            period_ns: 16 * MS,
            jitter_ns: 50_000,
        },
        None,
        3,
    );
    let mut best = f64::INFINITY;
    let mut sink = 0u64;
    for _ in 0..5 {
        let mut sync = ClockSync::new(ClockSyncConfig::default());
        let start = Instant::now();
        for x in &p {
            sink = sink.wrapping_add(sync.update(x.device_ns, x.host_ns).t_host_measured_ns);
        }
        best = best.min(start.elapsed().as_secs_f64() * 1e9 / p.len() as f64);
    }
    println!(
        "\nupdate: {best:.1} ns per sample (best of 5 runs of 1e6 samples at 2 kHz; {sink:x})"
    );
}
