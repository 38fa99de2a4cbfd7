//! `attitude plot FILE -o plot.png [--angle roll|pitch|yaw]`: the paper's Figure 1/2 view. Top:
//! one angle over time for the accelerometer-only solution, the gyro-only solution, the filter
//! and the reference; bottom: each solution's error over time.
//!
//! Drawn with `plotters` into a bitmap and encoded as PNG in pure Rust; the font (DejaVu Sans,
//! `assets/fonts/`) is compiled in, so no system font library is needed.

use super::{filter_config, load, truncation_note};
use anyhow::{anyhow, bail, Context, Result};
use fuser::baselines::{accelerometer_rpy, GyroIntegrator};
use plotters::prelude::*;
use plotters::style::FontStyle;
use shared::frames::{rpy_from_quat, wrap_pi};
use shared::{Attitude, SampleFlags};
use std::collections::HashMap;
use std::path::Path;

/// The font every label is drawn with.
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// The family every label is drawn in (after [`register_font`]).
pub(super) const FONT_FAMILY: &str = "sans-serif";
/// At most this many points per line: more do not show at this width and slow the drawing.
const MAX_POINTS: usize = 4000;
const WIDTH: u32 = 1400;
const HEIGHT: u32 = 900;

/// Which angle to draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Angle {
    /// Roll (about x, forward).
    Roll,
    /// Pitch (about y, left).
    Pitch,
    /// Yaw (about z, up); the accelerometer alone has none.
    Yaw,
}

impl Angle {
    fn index(self) -> usize {
        self as usize
    }
    fn name(self) -> &'static str {
        match self {
            Angle::Roll => "roll",
            Angle::Pitch => "pitch",
            Angle::Yaw => "yaw",
        }
    }
}

/// One line: its name, colour and (t s, value °) points.
struct Line {
    name: &'static str,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

/// Runs `attitude plot`.
pub fn run(file: &Path, output: &Path, angle: Angle) -> Result<()> {
    if !output
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        bail!(
            "the plot is a PNG: the output name must end in .png, not {}",
            output.display()
        );
    }
    let rec = load(file)?;
    if let Some(note) = truncation_note(&rec) {
        eprintln!("note: {note}");
    }
    if rec.samples.is_empty() {
        bail!("{} has no IMU samples to plot", file.display());
    }
    // The estimate: as recorded, or computed now with the recorded (or default) filter.
    let attitudes: Vec<Attitude> = if rec.attitudes.is_empty() {
        let (cfg, _) = filter_config(&rec, &super::FilterChoice::default())?;
        eprintln!(
            "note: {} holds no estimate: plotting the {} filter run now",
            file.display(),
            cfg.filter.name()
        );
        let mut f = cfg
            .build()
            .map_err(|e| anyhow!("invalid filter configuration: {e}"))?;
        fuser::fuse_offline(f.as_mut(), &rec.samples)
    } else {
        rec.attitudes.clone()
    };
    let by_seq: HashMap<u64, &Attitude> = attitudes.iter().map(|a| (a.seq, a)).collect();
    let t0 = rec.samples[0].t_device_ns;
    let t_s = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    let k = angle.index();
    let deg = |rad: f64| rad.to_degrees();

    let (mut reference, mut acc, mut gyro, mut filter) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut acc_err, mut gyro_err, mut filter_err) = (Vec::new(), Vec::new(), Vec::new());
    let mut integrator = GyroIntegrator::default();
    for s in &rec.samples {
        let t = t_s(s.t_device_ns);
        let truth = s
            .has(SampleFlags::REFERENCE)
            .then(|| rpy_from_quat(s.reference_q)[k]);
        let g = integrator.step(s)[k];
        gyro.push((t, deg(g)));
        let a = accelerometer_rpy(s)
            .filter(|_| angle != Angle::Yaw)
            .map(|r| r[k]);
        if let Some(a) = a {
            acc.push((t, deg(a)));
        }
        let f = by_seq.get(&s.seq).map(|e| e.rpy_rad[k]);
        if let Some(f) = f {
            filter.push((t, deg(f)));
        }
        if let Some(truth) = truth {
            reference.push((t, deg(truth)));
            gyro_err.push((t, deg(wrap_pi(g - truth))));
            if let Some(a) = a {
                acc_err.push((t, deg(wrap_pi(a - truth))));
            }
            if let Some(f) = f {
                filter_err.push((t, deg(wrap_pi(f - truth))));
            }
        }
    }
    let lines = |acc, gyro, filter, reference: Option<Vec<(f64, f64)>>| {
        let mut v = vec![
            Line {
                name: "accelerometer only",
                color: RGBColor(150, 150, 150),
                points: acc,
            },
            Line {
                name: "gyro only",
                color: RGBColor(31, 119, 180),
                points: gyro,
            },
        ];
        // The reference under the filter, so that the filter shows where they coincide.
        if let Some(r) = reference {
            v.push(Line {
                name: "reference",
                color: BLACK,
                points: r,
            });
        }
        v.push(Line {
            name: "filter",
            color: RGBColor(214, 39, 40),
            points: filter,
        });
        v.retain(|l| !l.points.is_empty());
        v
    };
    let top = lines(acc, gyro, filter, Some(reference));
    let bottom = lines(acc_err, gyro_err, filter_err, None);

    register_font()?;
    {
        // The bitmap backend encodes the PNG (pure Rust) when the drawing is presented.
        let root = BitMapBackend::new(output, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let (upper, lower) = root.split_vertically(HEIGHT * 58 / 100);
        let heading_observed = fuser::filter::heading_observed(&attitudes);
        let title = format!(
            "{}: {} over time ({}){}",
            file.file_name().map_or("".into(), |n| n.to_string_lossy()),
            angle.name(),
            if rec.attitudes.is_empty() {
                "filter run offline"
            } else {
                "recorded estimate"
            },
            if angle == Angle::Yaw && !heading_observed {
                "; no heading reference: the filter's yaw is integrated gyro"
            } else {
                ""
            }
        );
        panel(&upper, &title, &format!("{} (°)", angle.name()), &top)?;
        if bottom.is_empty() {
            lower
                .draw_text(
                    "no reference orientation in the file: no error to show",
                    &(FONT_FAMILY, 22).into_font().color(&BLACK),
                    (60, 60),
                )
                .map_err(draw_err)?;
        } else {
            panel(
                &lower,
                &format!("{} error against the reference", angle.name()),
                "error (°)",
                &bottom,
            )?;
        }
        root.present()
            .map_err(draw_err)
            .with_context(|| format!("cannot write {}", output.display()))?;
    }
    println!(
        "plotted {} of {} samples ({} over time, {}) → {}",
        angle.name(),
        rec.samples.len(),
        top.iter().map(|l| l.name).collect::<Vec<_>>().join(", "),
        if bottom.is_empty() {
            "no reference"
        } else {
            "with errors"
        },
        output.display()
    );
    Ok(())
}

/// Makes the compiled-in font the one [`FONT_FAMILY`] draws with.
pub(super) fn register_font() -> Result<()> {
    plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("the built-in font cannot be loaded"))
}

pub(super) fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("cannot draw the plot: {e:?}")
}

/// Every `len / MAX_POINTS`-th point.
fn thin(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    let step = points.len().div_ceil(MAX_POINTS).max(1);
    points.iter().copied().step_by(step)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    lines: &[Line],
) -> Result<()> {
    let all = || lines.iter().flat_map(|l| l.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all() {
        if x.is_finite() && y.is_finite() {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, -1.0, 1.0);
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT_FAMILY, 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("device time (s)")
        .y_desc(y_label)
        .label_style((FONT_FAMILY, 16))
        .axis_desc_style((FONT_FAMILY, 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    for line in lines {
        let color = line.color;
        chart
            .draw_series(LineSeries::new(
                thin(&line.points).filter(|(_, y)| y.is_finite()),
                color.stroke_width(if line.name == "reference" { 2 } else { 1 }),
            ))
            .map_err(draw_err)?
            .label(line.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .label_font((FONT_FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err)?;
    Ok(())
}
