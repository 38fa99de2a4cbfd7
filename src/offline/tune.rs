//! `attitude tune static.mcap|static.csv [--plot allan.png] [--json]`: the sensor's noise
//! parameters from a recording at rest, by Allan deviation on each gyro and accelerometer axis
//! (`fuser::allan`), and the `[fuser.keel]` / `[fuser.mekf]` settings that follow from them.
//!
//! Before any Allan point the recording is checked: device time (the median interval is the
//! sample time; jitter, gaps and time not advancing are reported), and rest (per-second means
//! of the gyro and of the accelerometer's direction and size must not move beyond fixed
//! limits). A recording that is not at rest, or too short for the bias-instability floor, is
//! refused with the reason and, for the length, what is needed.

use super::{load, truncation_note};
use anyhow::{bail, Result};
use fuser::allan::{self, AllanPoint, NoiseFit, MIN_CLUSTERS};
use serde::Serialize;
use shared::SampleFlags;
use std::fmt::Write as _;
use std::path::Path;

/// A gyro whose per-second mean moves more than this from its median is turning, rad/s
/// (2.9 °/s: far above any bias drift at rest, far below a hand moving the sensor).
const GYRO_REST_LIMIT_RADPS: f64 = 0.05;
/// An accelerometer whose per-second mean turns more than this from the mean direction was
/// tilted or pushed, rad (2°).
const ACC_TILT_LIMIT_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// An accelerometer whose per-second mean changes size by more than this was accelerated
/// along gravity, m/s².
const ACC_NORM_LIMIT_MPS2: f64 = 0.3;
/// Standard gravity, m/s².
const G: f64 = shared::frames::STANDARD_GRAVITY_MPS2;
/// Device-time jitter worth a note: the 5–95 % spread of the interval, as a share of its
/// median.
const JITTER_NOTE_SHARE: f64 = 0.10;
/// An interval longer than this many medians is a gap.
const GAP_FACTOR: f64 = 1.5;

/// The axes, in order.
const AXES: [&str; 3] = ["x", "y", "z"];

/// How the recording's device time behaves.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    /// Median interval between samples, s: the sample time every τ is a multiple of.
    pub median_dt_s: f64,
    /// 1 / median interval, Hz.
    pub rate_hz: f64,
    /// Spread of the intervals between their 5th and 95th percentile (gaps excluded), as a
    /// share of the median.
    pub jitter_share: f64,
    /// Intervals longer than 1.5 medians.
    pub gaps: usize,
    /// Samples those gaps would have held at the median interval.
    pub missing_samples: u64,
    /// Longest interval, s.
    pub longest_dt_s: f64,
    /// Intervals of zero or negative length (time not advancing).
    pub not_advancing: usize,
}

/// The noise terms of one axis.
#[derive(Debug, Clone, Serialize)]
pub struct AxisNoise {
    /// `x`, `y` or `z` (body frame).
    pub axis: &'static str,
    /// Mean over the recording (the bias for a gyro, gravity's share for an accelerometer).
    pub mean: f64,
    /// White-noise density: angle random walk (rad/s/√Hz) or velocity random walk
    /// (m/s²/√Hz).
    pub white_density: f64,
    /// Bias instability, rad/s or m/s²; `None` where the floor is not reached.
    pub bias_instability: Option<f64>,
    /// Rate random walk, rad/s/√s or m/s²/√s; `None` where not visible.
    pub rate_random_walk: Option<f64>,
    /// The lines as fitted, with the τ stretches they were fitted on.
    pub fit: NoiseFit,
    /// The Allan deviation curve.
    pub curve: Vec<AllanPoint>,
}

/// The filter settings `tune` proposes (the same for every filter that takes them).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct NoiseSettings {
    /// Gyro angle random walk, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Gyro bias instability, rad/s.
    pub gyro_bias_instability: f64,
    /// Accelerometer velocity random walk, m/s²/√Hz.
    pub acc_noise_density: f64,
}

/// The filters whose `[fuser.NAME]` tables take [`NoiseSettings`].
pub const TUNED_FILTERS: [&str; 2] = ["keel", "mekf"];

/// What `attitude tune` reports (`--json` prints this).
#[derive(Debug, Clone, Serialize)]
pub struct Tuning {
    /// The recording.
    pub file: String,
    /// Samples analysed (those with a finite gyro and accelerometer).
    pub samples: usize,
    /// Samples × median interval, s.
    pub duration_s: f64,
    /// Device time.
    pub timing: Timing,
    /// Things worth knowing about the recording, for people.
    pub notes: Vec<String>,
    /// Gyro x, y, z.
    pub gyro: Vec<AxisNoise>,
    /// Accelerometer x, y, z.
    pub acc: Vec<AxisNoise>,
    /// How the three axes become one setting: `worst` (the largest).
    pub axis_choice: &'static str,
    /// The settings, keyed like the TOML: `fuser.keel`, `fuser.mekf`.
    pub fuser: std::collections::BTreeMap<&'static str, NoiseSettings>,
}

/// Runs `attitude tune`.
pub fn run(file: &Path, plot: Option<&Path>, json: bool) -> Result<()> {
    if let Some(plot) = plot {
        super::allan_plot::check_png_name(plot)?;
    }
    let tuning = analyse(file)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&tuning)?);
    } else {
        print!("{}", render(&tuning));
    }
    if let Some(plot) = plot {
        super::allan_plot::draw(&tuning, plot)?;
        if !json {
            println!("Allan deviation plot → {}", plot.display());
        }
    }
    Ok(())
}

/// The samples of a recording as six series and device times.
struct Series {
    t_ns: Vec<u64>,
    gyro: [Vec<f64>; 3],
    acc: [Vec<f64>; 3],
}

fn series(rec: &recording::Recording, notes: &mut Vec<String>) -> Result<Series> {
    let mut s = Series {
        t_ns: Vec::with_capacity(rec.samples.len()),
        gyro: Default::default(),
        acc: Default::default(),
    };
    let (mut without, mut non_finite) = (0usize, 0usize);
    for x in &rec.samples {
        if !(x.has(SampleFlags::GYRO) && x.has(SampleFlags::ACC)) {
            without += 1;
            continue;
        }
        if !x
            .gyro_radps
            .iter()
            .chain(&x.acc_mps2)
            .all(|v| v.is_finite())
        {
            non_finite += 1;
            continue;
        }
        s.t_ns.push(x.t_device_ns);
        for i in 0..3 {
            s.gyro[i].push(x.gyro_radps[i]);
            s.acc[i].push(x.acc_mps2[i]);
        }
    }
    if without > 0 {
        notes.push(format!(
            "{without} samples without both a gyro and an accelerometer reading were left out"
        ));
    }
    if non_finite > 0 {
        notes.push(format!(
            "{non_finite} samples with a non-finite value were left out"
        ));
    }
    if s.t_ns.len() < 2 {
        bail!(
            "{} holds {} samples with a gyro and an accelerometer reading: nothing to analyse",
            rec.path.display(),
            s.t_ns.len()
        );
    }
    Ok(s)
}

/// The `q`-quantile (0..=1) of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Device-time statistics; an error when time never advances.
fn timing(t_ns: &[u64], notes: &mut Vec<String>) -> Result<Timing> {
    let mut positive: Vec<f64> = Vec::with_capacity(t_ns.len());
    let mut not_advancing = 0;
    for w in t_ns.windows(2) {
        if w[1] > w[0] {
            positive.push((w[1] - w[0]) as f64 * 1e-9);
        } else {
            not_advancing += 1;
        }
    }
    if positive.is_empty() {
        bail!("the device time never advances: no sample interval to analyse at");
    }
    positive.sort_by(f64::total_cmp);
    let median = quantile(&positive, 0.5);
    let regular: Vec<f64> = positive
        .iter()
        .copied()
        .filter(|&dt| dt <= GAP_FACTOR * median)
        .collect();
    let jitter_share = (quantile(&regular, 0.95) - quantile(&regular, 0.05)) / median;
    let gap_dts = &positive[regular.len()..];
    let missing_samples: u64 = gap_dts
        .iter()
        .map(|dt| ((dt / median).round() as u64).saturating_sub(1))
        .sum();
    let longest_dt_s = positive[positive.len() - 1];
    let t = Timing {
        median_dt_s: median,
        rate_hz: 1.0 / median,
        jitter_share,
        gaps: gap_dts.len(),
        missing_samples,
        longest_dt_s,
        not_advancing,
    };
    if jitter_share > JITTER_NOTE_SHARE {
        notes.push(format!(
            "the device time jitters: the 5–95 % spread of the sample interval is {:.0} % of \
             its median {:.4} ms; every τ assumes uniform sampling at the median, so the \
             shortest-τ points are approximate",
            100.0 * jitter_share,
            median * 1e3
        ));
    }
    if t.gaps > 0 {
        notes.push(format!(
            "{} gaps in the device time (longest {:.3} s, about {} samples missing, {:.2} % of \
             the recording): the samples are analysed as one contiguous series at the median \
             interval",
            t.gaps,
            longest_dt_s,
            missing_samples,
            100.0 * missing_samples as f64 / (t_ns.len() as f64 + missing_samples as f64)
        ));
    }
    if not_advancing > 0 {
        notes.push(format!(
            "{not_advancing} samples whose device time does not advance past the one before"
        ));
    }
    Ok(t)
}

/// Means over consecutive windows of `window` samples (a shorter last one dropped).
fn window_means(v: &[f64], window: usize) -> Vec<f64> {
    v.chunks_exact(window)
        .map(|c| c.iter().sum::<f64>() / window as f64)
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    quantile(&s, 0.5)
}

/// Refuses a recording that is not at rest, naming what moved, where and by how much. One
/// shorter than a window is left to the length checks.
fn check_static(s: &Series, dt_s: f64) -> Result<()> {
    let window = ((1.0 / dt_s).round() as usize).max(1);
    if s.t_ns.len() < window {
        return Ok(());
    }
    let t_of = |w: usize| (w * window) as f64 * dt_s;
    for (i, axis) in AXES.iter().enumerate() {
        let means = window_means(&s.gyro[i], window);
        let rest = median(&means);
        if let Some((w, dev)) = means
            .iter()
            .map(|m| (m - rest).abs())
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|(_, dev)| *dev > GYRO_REST_LIMIT_RADPS)
        {
            bail!(
                "not a static recording: the gyro's {axis} axis reads {:.2} °/s away from its \
                 rest value at t ≈ {:.0} s (1-s means; at rest they stay within {:.1} °/s): the \
                 sensor turned. Record with the sensor still on a steady support",
                dev.to_degrees(),
                t_of(w),
                GYRO_REST_LIMIT_RADPS.to_degrees()
            );
        }
    }
    let means: Vec<Vec<f64>> = (0..3).map(|i| window_means(&s.acc[i], window)).collect();
    let n = s.acc[0].len() as f64;
    let mean: Vec<f64> = (0..3).map(|i| s.acc[i].iter().sum::<f64>() / n).collect();
    let norm = |v: &[f64]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let g_norm = norm(&mean);
    if !(0.5 * G..=1.5 * G).contains(&g_norm) {
        bail!(
            "not a static recording: the mean specific force is {g_norm:.3} m/s², not gravity \
             ({G} m/s²): the sensor was not at rest, or its accelerometer is not in m/s²"
        );
    }
    let windows = means[0].iter().zip(&means[1]).zip(&means[2]);
    for (w, ((&x, &y), &z)) in windows.enumerate() {
        let v = [x, y, z];
        let n_w = norm(&v);
        let cos = (v[0] * mean[0] + v[1] * mean[1] + v[2] * mean[2]) / (n_w * g_norm);
        let angle = cos.clamp(-1.0, 1.0).acos();
        if angle > ACC_TILT_LIMIT_RAD {
            bail!(
                "not a static recording: the accelerometer's direction of gravity moved {:.1}° \
                 from its mean at t ≈ {:.0} s (1-s means; at rest it stays within {:.0}°): the \
                 sensor was tilted or pushed",
                angle.to_degrees(),
                t_of(w),
                ACC_TILT_LIMIT_RAD.to_degrees()
            );
        }
        if (n_w - g_norm).abs() > ACC_NORM_LIMIT_MPS2 {
            bail!(
                "not a static recording: the specific force changed by {:.2} m/s² at t ≈ {:.0} \
                 s (1-s means; at rest within {ACC_NORM_LIMIT_MPS2} m/s²): the sensor was \
                 accelerated",
                n_w - g_norm,
                t_of(w)
            );
        }
    }
    Ok(())
}

/// How long a recording must be for the bias-instability floor of an axis whose curve does
/// not reach it yet, s: from the excess of the last point over the white-noise line (how
/// high the floor is at most), else four times the present length.
fn length_needed(fit: &NoiseFit, curve: &[AllanPoint], duration_s: f64) -> f64 {
    let last = curve[curve.len() - 1];
    let white = fit.white.adev_at(last.tau_s);
    let excess = last.adev * last.adev - white * white;
    let fallback = 4.0 * duration_s;
    if excess <= 0.0 {
        return fallback;
    }
    // The floor shows (2× the white line, fuser::allan) once N²/τ ≤ excess/3; one octave
    // further is needed for a point after the minimum, and MIN_CLUSTERS clusters for that.
    let n2 = fit.white.value * fit.white.value;
    let tau_floor = (3.0 * n2 / excess).max(last.tau_s);
    (2.0 * 2.0 * tau_floor * MIN_CLUSTERS as f64).max(2.0 * duration_s)
}

fn axis_noise(axis: &'static str, v: &[f64], dt_s: f64, sensor: &str) -> Result<AxisNoise> {
    let curve = allan::allan_curve(v, dt_s).map_err(|e| match e {
        allan::AllanError::TooShort { needed_samples, .. } => anyhow::anyhow!(
            "the recording is too short: {e}, {:.1} s at this rate (and the bias-instability \
             floor needs far more: typically 30 min to 2 h at rest)",
            needed_samples as f64 * dt_s
        ),
        e => anyhow::anyhow!("{sensor} {axis}: {e}"),
    })?;
    let fit = allan::fit_noise(&curve).map_err(|e| anyhow::anyhow!("{sensor} {axis}: {e}"))?;
    Ok(AxisNoise {
        axis,
        mean: v.iter().sum::<f64>() / v.len() as f64,
        white_density: fit.white.value,
        bias_instability: fit.bias_instability.map(|l| l.value),
        rate_random_walk: fit.rate_random_walk.map(|l| l.value),
        fit,
        curve,
    })
}

/// Loads and analyses a static recording.
pub fn analyse(file: &Path) -> Result<Tuning> {
    let rec = load(file)?;
    if let Some(note) = truncation_note(&rec) {
        eprintln!("note: {note}");
    }
    let mut notes = Vec::new();
    let s = series(&rec, &mut notes)?;
    let timing = timing(&s.t_ns, &mut notes)?;
    let dt = timing.median_dt_s;
    let samples = s.t_ns.len();
    let duration_s = samples as f64 * dt;
    check_static(&s, dt)?;

    let mut gyro = Vec::with_capacity(3);
    let mut acc = Vec::with_capacity(3);
    for (i, axis) in AXES.iter().enumerate() {
        gyro.push(axis_noise(axis, &s.gyro[i], dt, "gyro")?);
        acc.push(axis_noise(axis, &s.acc[i], dt, "accelerometer")?);
    }
    // The gyro's bias instability is a setting: without its floor there is nothing to give.
    let short: Vec<(&AxisNoise, f64)> = gyro
        .iter()
        .filter(|a| a.bias_instability.is_none())
        .map(|a| (a, length_needed(&a.fit, &a.curve, duration_s)))
        .collect();
    if let Some(needed) = short.iter().map(|(_, n)| *n).max_by(f64::total_cmp) {
        let axes: Vec<&str> = short.iter().map(|(a, _)| a.axis).collect();
        let longest = gyro[0].curve.last().map_or(0.0, |p| p.tau_s);
        bail!(
            "the recording is too short for a bias-instability estimate: {:.0} s at rest, and \
             the gyro's Allan deviation ({} axis) is still falling at the longest τ it gives \
             ({longest:.0} s, 1/{MIN_CLUSTERS} of the recording, no floor yet). Record at least \
             {} at rest (for a MEMS IMU typically 30 min to 2 h)",
            duration_s,
            axes.join(", "),
            human_duration(needed)
        );
    }
    if acc.iter().any(|a| a.bias_instability.is_none()) {
        notes.push(
            "the accelerometer's bias-instability floor is not reached on every axis (not \
             needed for the settings)"
                .into(),
        );
    }
    let worst = |v: &[AxisNoise], f: fn(&AxisNoise) -> Option<f64>| {
        v.iter().filter_map(f).fold(0.0, f64::max)
    };
    let settings = NoiseSettings {
        gyro_noise_density: worst(&gyro, |a| Some(a.white_density)),
        gyro_bias_instability: worst(&gyro, |a| a.bias_instability),
        acc_noise_density: worst(&acc, |a| Some(a.white_density)),
    };
    Ok(Tuning {
        file: file.display().to_string(),
        samples,
        duration_s,
        timing,
        notes,
        gyro,
        acc,
        axis_choice: "worst",
        fuser: TUNED_FILTERS.iter().map(|&f| (f, settings)).collect(),
    })
}

/// `1 h 20 min`, `12 min`, `45 s`, rounded up.
fn human_duration(s: f64) -> String {
    let s = s.ceil() as u64;
    match s {
        0..=119 => format!("{s} s"),
        120..=3599 => format!("{} min", s.div_ceil(60)),
        _ => {
            let min = s.div_ceil(60);
            format!("{} h {} min", min / 60, min % 60)
        }
    }
}

/// `1.23e-3`: three significant digits, a form TOML reads.
fn sci(v: f64) -> String {
    format!("{v:.2e}")
}

/// The τ stretch a line was fitted on: `10–164 s`, or `82 s` for one point.
fn span(line: &fuser::allan::FittedLine) -> String {
    if line.tau_to_s > line.tau_from_s {
        format!("{:.0}–{:.0} s", line.tau_from_s, line.tau_to_s)
    } else {
        format!("{:.0} s", line.tau_from_s)
    }
}

/// Which axis has the largest value of `f`.
fn worst_axis(v: &[AxisNoise], f: fn(&AxisNoise) -> Option<f64>) -> &'static str {
    v.iter()
        .filter_map(|a| f(a).map(|x| (a.axis, x)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map_or("-", |(axis, _)| axis)
}

/// The table and the settings, for people.
pub fn render(t: &Tuning) -> String {
    let mut out = String::new();
    let tm = &t.timing;
    let _ = writeln!(
        out,
        "{}: {} samples at rest, {:.1} s at {:.1} Hz (median dt {:.4} ms)",
        t.file,
        t.samples,
        t.duration_s,
        tm.rate_hz,
        tm.median_dt_s * 1e3
    );
    for note in &t.notes {
        let _ = writeln!(out, "note: {note}");
    }
    let _ = writeln!(
        out,
        "\nAllan deviation, octave-spaced τ from {:.4} s to {:.0} s:\n",
        tm.median_dt_s,
        t.gyro[0].curve.last().map_or(0.0, |p| p.tau_s)
    );
    let _ = writeln!(
        out,
        "{:<8} {:>12}  {:<32} {:<40} rate random walk (K)",
        "axis", "mean", "white noise (N)", "bias instability (B, fitted on τ)"
    );
    for a in &t.gyro {
        let b = a.fit.bias_instability;
        let _ = writeln!(
            out,
            "{:<8} {:>8} °/s  {:<32} {:<40} {}",
            format!("gyro {}", a.axis),
            format!("{:.3}", a.mean.to_degrees()),
            format!(
                "{} rad/s/√Hz ({:.3} °/√h)",
                sci(a.white_density),
                a.white_density.to_degrees() * 60.0
            ),
            b.map_or_else(
                || "— (not reached)".into(),
                |b| format!(
                    "{} rad/s ({:.1} °/h, τ {})",
                    sci(b.value),
                    b.value.to_degrees() * 3600.0,
                    span(&b)
                )
            ),
            a.rate_random_walk.map_or_else(
                || "— (not visible)".into(),
                |k| format!("{} rad/s/√s", sci(k))
            )
        );
    }
    for a in &t.acc {
        let b = a.fit.bias_instability;
        let _ = writeln!(
            out,
            "{:<8} {:>7} m/s²  {:<32} {:<40} {}",
            format!("acc {}", a.axis),
            format!("{:.3}", a.mean),
            format!(
                "{} m/s²/√Hz ({:.0} µg/√Hz)",
                sci(a.white_density),
                a.white_density / G * 1e6
            ),
            b.map_or_else(
                || "— (not reached)".into(),
                |b| format!(
                    "{} m/s² ({:.0} µg, τ {})",
                    sci(b.value),
                    b.value / G * 1e6,
                    span(&b)
                )
            ),
            a.rate_random_walk.map_or_else(
                || "— (not visible)".into(),
                |k| format!("{} m/s²/√s", sci(k))
            )
        );
    }
    let _ = writeln!(
        out,
        "\n# Noise parameters from {} (each the worst of the three axes: one value serves\n\
         # every axis, and a filter told less noise than an axis has is overconfident there).\n\
         # Paste into the configuration file, after its [fuser] table.",
        t.file
    );
    for (name, s) in &t.fuser {
        let _ = writeln!(out, "\n[fuser.{name}]");
        let _ = writeln!(
            out,
            "gyro_noise_density = {:<12} # rad/s/√Hz, angle random walk (gyro {})",
            sci(s.gyro_noise_density),
            worst_axis(&t.gyro, |a| Some(a.white_density))
        );
        let _ = writeln!(
            out,
            "gyro_bias_instability = {:<9} # rad/s (gyro {})",
            sci(s.gyro_bias_instability),
            worst_axis(&t.gyro, |a| a.bias_instability)
        );
        let _ = writeln!(
            out,
            "acc_noise_density = {:<13} # m/s²/√Hz, velocity random walk (acc {})",
            sci(s.acc_noise_density),
            worst_axis(&t.acc, |a| Some(a.white_density))
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_and_jitter_are_reported_and_the_median_interval_is_the_sample_time() {
        // 10 ms steps, one 1-s gap, one repeated time stamp.
        let mut t: Vec<u64> = (0..1000).map(|k| k * 10_000_000).collect();
        for x in t.iter_mut().skip(500) {
            *x += 990_000_000;
        }
        t.insert(200, t[199]);
        let mut notes = Vec::new();
        let tm = timing(&t, &mut notes).unwrap();
        assert!((tm.median_dt_s - 0.01).abs() < 1e-12);
        assert_eq!(tm.gaps, 1);
        assert_eq!(tm.missing_samples, 99);
        assert_eq!(tm.not_advancing, 1);
        assert_eq!(tm.jitter_share, 0.0);
        assert_eq!(notes.len(), 2, "{notes:?}");
    }

    #[test]
    fn time_that_never_advances_is_an_error() {
        assert!(timing(&[5, 5, 5], &mut Vec::new()).is_err());
    }

    #[test]
    fn durations_read_as_people_say_them() {
        assert_eq!(human_duration(45.2), "46 s");
        assert_eq!(human_duration(700.0), "12 min");
        assert_eq!(human_duration(4800.0), "1 h 20 min");
    }

    #[test]
    fn settings_print_in_a_form_toml_reads_back() {
        let v: toml::Value = toml::from_str(&format!("x = {}", sci(1.234_56e-3))).unwrap();
        assert_eq!(v["x"].as_float(), Some(1.23e-3));
    }
}
