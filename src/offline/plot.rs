//! `attitude plot FILE -o plot.png [--angle roll|pitch|yaw]`: the paper's Figure 1/2 view. Top:
//! one angle over time for the accelerometer-only solution, the gyro-only solution, the filter
//! and the reference; bottom: each solution's error over time.
//!
//! Streamed in constant memory: each line is decimated by min/max per pixel column as the
//! samples go by, so a 10 M-sample flight plots in seconds and every spike still shows.
//!
//! Drawn with `plotters` into a bitmap and encoded as PNG in pure Rust; the font (DejaVu Sans,
//! `assets/fonts/`) is compiled in, so no system font library is needed.

use super::{filter_config, report_input};
use anyhow::{anyhow, bail, Context, Result};
use fuser::baselines::{accelerometer_rpy, GyroIntegrator};
use plotters::prelude::*;
use plotters::style::FontStyle;
use recording::stream::{Join, Joined, MatchBy};
use shared::frames::{rpy_from_quat, wrap_pi};
use shared::{Attitude, AttitudeStatus, ImuSample, SampleFlags};
use std::path::Path;

/// The font every label is drawn with.
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// The family every label is drawn in (after [`register_font`]).
pub(super) const FONT_FAMILY: &str = "sans-serif";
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

/// Buckets of a decimated line: two per pixel column of the plot or more.
const BUCKETS: usize = 2 * WIDTH as usize;

/// A point of a line: (t s, value).
type Point = (f64, f64);
/// The lowest and the highest point of a bucket.
type Extremes = (Point, Point);

/// One line decimated by min/max per bucket of time, in constant memory: every point falls in
/// a bucket of `width_s` seconds, which keeps its lowest and its highest point; when a point
/// falls past the last bucket the width doubles and pairs of buckets merge. At the end at
/// least half of the [`BUCKETS`] are in use, so a bucket is at most one pixel column wide and
/// every spike still shows.
#[derive(Debug, Clone)]
struct MinMax {
    width_s: f64,
    /// Per bucket: the lowest and the highest point.
    buckets: Vec<Option<Extremes>>,
    count: u64,
}

impl MinMax {
    fn new() -> Self {
        Self {
            width_s: 1e-4,
            buckets: vec![None; BUCKETS],
            count: 0,
        }
    }

    fn push(&mut self, t: f64, v: f64) {
        if !(t.is_finite() && v.is_finite()) {
            return;
        }
        self.count += 1;
        let mut index = (t.max(0.0) / self.width_s) as usize;
        while index >= BUCKETS {
            self.merge();
            index = (t.max(0.0) / self.width_s) as usize;
        }
        let p = (t, v);
        let b = &mut self.buckets[index];
        *b = Some(match *b {
            None => (p, p),
            Some((lo, hi)) => (if v < lo.1 { p } else { lo }, if v > hi.1 { p } else { hi }),
        });
    }

    /// Doubles the width: bucket i takes buckets 2i and 2i+1.
    fn merge(&mut self) {
        let join =
            |a: Option<((f64, f64), (f64, f64))>, b: Option<((f64, f64), (f64, f64))>| match (a, b)
            {
                (Some((alo, ahi)), Some((blo, bhi))) => Some((
                    if blo.1 < alo.1 { blo } else { alo },
                    if bhi.1 > ahi.1 { bhi } else { ahi },
                )),
                (a, None) => a,
                (None, b) => b,
            };
        let merged: Vec<_> = (0..BUCKETS)
            .map(|i| {
                if 2 * i + 1 < BUCKETS {
                    join(self.buckets[2 * i], self.buckets[2 * i + 1])
                } else {
                    None
                }
            })
            .collect();
        self.buckets = merged;
        self.width_s *= 2.0;
    }

    /// The points to draw: each bucket's lowest and highest, in time order.
    fn points(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::with_capacity(2 * BUCKETS);
        for (lo, hi) in self.buckets.iter().flatten() {
            if lo == hi {
                out.push(*lo);
            } else if lo.0 <= hi.0 {
                out.extend([*lo, *hi]);
            } else {
                out.extend([*hi, *lo]);
            }
        }
        out
    }
}

/// The lines of both panels, built as the samples stream by.
struct Collected {
    reference: MinMax,
    acc: MinMax,
    gyro: MinMax,
    filter: MinMax,
    acc_err: MinMax,
    gyro_err: MinMax,
    filter_err: MinMax,
    integrator: GyroIntegrator,
    t0: Option<u64>,
    samples: u64,
    estimates: u64,
    heading_observed: u64,
}

impl Collected {
    fn new() -> Self {
        Self {
            reference: MinMax::new(),
            acc: MinMax::new(),
            gyro: MinMax::new(),
            filter: MinMax::new(),
            acc_err: MinMax::new(),
            gyro_err: MinMax::new(),
            filter_err: MinMax::new(),
            integrator: GyroIntegrator::default(),
            t0: None,
            samples: 0,
            estimates: 0,
            heading_observed: 0,
        }
    }

    /// One sample, with its estimate when it has one.
    fn sample(&mut self, s: &ImuSample, estimate: Option<&Attitude>, angle: Angle) {
        let k = angle.index();
        let deg = |rad: f64| rad.to_degrees();
        let t0 = *self.t0.get_or_insert(s.t_device_ns);
        let t = s.t_device_ns.saturating_sub(t0) as f64 * 1e-9;
        self.samples += 1;
        let truth = s
            .has(SampleFlags::REFERENCE)
            .then(|| rpy_from_quat(s.reference_q)[k]);
        let g = self.integrator.step(s)[k];
        self.gyro.push(t, deg(g));
        let a = accelerometer_rpy(s)
            .filter(|_| angle != Angle::Yaw)
            .map(|r| r[k]);
        if let Some(a) = a {
            self.acc.push(t, deg(a));
        }
        let f = estimate.map(|e| {
            self.estimates += 1;
            if e.status.contains(AttitudeStatus::HEADING_OBSERVED) {
                self.heading_observed += 1;
            }
            e.rpy_rad[k]
        });
        if let Some(f) = f {
            self.filter.push(t, deg(f));
        }
        if let Some(truth) = truth {
            self.reference.push(t, deg(truth));
            self.gyro_err.push(t, deg(wrap_pi(g - truth)));
            if let Some(a) = a {
                self.acc_err.push(t, deg(wrap_pi(a - truth)));
            }
            if let Some(f) = f {
                self.filter_err.push(t, deg(wrap_pi(f - truth)));
            }
        }
    }
}

/// Streams `file` into the lines: with `filter`, its estimate of every sample; without, the
/// recorded estimates, paired with their samples by `seq`.
fn collect(
    file: &Path,
    mut filter: Option<Box<dyn fuser::filter::Filter>>,
    angle: Angle,
    allow_damaged: bool,
) -> Result<Collected> {
    let mut c = Collected::new();
    let mut join = Join::new(MatchBy::Seq);
    let options = recording::ReadOptions {
        attitudes: filter.is_none(),
    };
    let rec = super::stream_input(file, options, &mut |b| {
        match filter.as_mut() {
            Some(f) => {
                for s in &b.samples {
                    let e = f.step(s);
                    c.sample(s, Some(&e), angle);
                }
            }
            None => join.push(b.samples, b.attitudes, &mut |j| match j {
                Joined::Pair(s, a) => c.sample(&s, Some(&a), angle),
                Joined::Sample(s) => c.sample(&s, None, angle),
                Joined::Attitude(_) => {}
            }),
        }
        std::ops::ControlFlow::Continue(())
    })?;
    join.finish(&mut |j| match j {
        Joined::Pair(s, a) => c.sample(&s, Some(&a), angle),
        Joined::Sample(s) => c.sample(&s, None, angle),
        Joined::Attitude(_) => {}
    });
    if filter.is_none() {
        report_input(&rec, allow_damaged)?;
    }
    Ok(c)
}

/// Runs `attitude plot`; `allow_damaged` accepts an input with damaged chunks.
pub fn run(file: &Path, output: &Path, angle: Angle, allow_damaged: bool) -> Result<()> {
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
    super::output::refuse_overwriting_input(file, output)?;
    let mut c = collect(file, None, angle, allow_damaged)?;
    if c.samples == 0 {
        bail!("{} has no IMU samples to plot", file.display());
    }
    // No recorded estimate: a second pass with the recorded (or default) filter.
    let recorded = c.estimates > 0;
    if !recorded {
        let head = recording::Recording {
            path: file.to_owned(),
            metadata: super::input_metadata(file)?,
            ..recording::Recording::default()
        };
        let (cfg, _) = filter_config(&head, &super::FilterChoice::default())?;
        eprintln!(
            "note: {} holds no estimate: plotting the {} filter run now",
            file.display(),
            cfg.filter.name()
        );
        let f = cfg.build().context("invalid filter configuration")?;
        c = collect(file, Some(f), angle, allow_damaged)?;
    }
    let lines = |acc: &MinMax, gyro: &MinMax, filter: &MinMax, reference: Option<&MinMax>| {
        let mut v = vec![
            Line {
                name: "accelerometer only",
                color: RGBColor(150, 150, 150),
                points: acc.points(),
            },
            Line {
                name: "gyro only",
                color: RGBColor(31, 119, 180),
                points: gyro.points(),
            },
        ];
        // The reference under the filter, so that the filter shows where they coincide.
        if let Some(r) = reference {
            v.push(Line {
                name: "reference",
                color: BLACK,
                points: r.points(),
            });
        }
        v.push(Line {
            name: "filter",
            color: RGBColor(214, 39, 40),
            points: filter.points(),
        });
        v.retain(|l| !l.points.is_empty());
        v
    };
    let top = lines(&c.acc, &c.gyro, &c.filter, Some(&c.reference));
    let bottom = lines(&c.acc_err, &c.gyro_err, &c.filter_err, None);

    register_font()?;
    let pending = super::output::Pending::keeping_extension(output);
    {
        // The bitmap backend encodes the PNG (pure Rust) when the drawing is presented.
        let root = BitMapBackend::new(pending.path(), (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let (upper, lower) = root.split_vertically(HEIGHT * 58 / 100);
        let heading_observed = c.estimates > 0 && c.heading_observed * 2 >= c.estimates;
        let title = format!(
            "{}: {} over time ({}){}",
            file.file_name().map_or("".into(), |n| n.to_string_lossy()),
            angle.name(),
            if recorded {
                "recorded estimate"
            } else {
                "filter run offline"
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
    pending.commit()?;
    println!(
        "plotted {} of {} samples ({} over time, {}; min/max per pixel column) → {}",
        angle.name(),
        c.samples,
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
                line.points.iter().copied().filter(|(_, y)| y.is_finite()),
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
