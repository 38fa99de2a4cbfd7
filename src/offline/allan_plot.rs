//! `attitude tune --plot allan.png`: the Allan deviation curves of the six axes, log-log, one
//! panel for the gyro and one for the accelerometer, each with its fitted lines dashed (white
//! noise −1/2, bias-instability floor 0.664·B, rate random walk +1/2). Drawn as `attitude plot`
//! draws (bitmap backend, compiled-in font).

use super::plot::{draw_err, register_font, FONT_FAMILY};
use super::tune::{AxisNoise, Tuning};
use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use std::path::Path;

const WIDTH: u32 = 1400;
const HEIGHT: u32 = 700;
const COLORS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(31, 119, 180),
];

/// Refuses an output name that is not a PNG before any work is done.
pub fn check_png_name(output: &Path) -> Result<()> {
    if !output
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        bail!(
            "the plot is a PNG: the name given to --plot must end in .png, not {}",
            output.display()
        );
    }
    Ok(())
}

/// Draws both panels into `output`.
pub fn draw(t: &Tuning, output: &Path) -> Result<()> {
    register_font()?;
    let root = BitMapBackend::new(output, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let (left, right) = root.split_horizontally(WIDTH / 2);
    panel(&left, "gyro Allan deviation", "σ(τ) (rad/s)", &t.gyro)?;
    panel(
        &right,
        "accelerometer Allan deviation",
        "σ(τ) (m/s²)",
        &t.acc,
    )?;
    root.present()
        .map_err(draw_err)
        .with_context(|| format!("cannot write {}", output.display()))
}

/// The fitted lines of one axis as (τ, σ) segments over their useful span.
fn fit_lines(a: &AxisNoise, tau0: f64, tau1: f64) -> Vec<Vec<(f64, f64)>> {
    let mut lines = Vec::new();
    let span = |from: f64, to: f64, f: &dyn Fn(f64) -> f64| {
        // 20 points per line: straight on log-log axes whatever the spacing.
        (0..=20)
            .map(|k| {
                let tau = from * (to / from).powf(k as f64 / 20.0);
                (tau, f(tau))
            })
            .collect::<Vec<_>>()
    };
    let w = a.fit.white;
    lines.push(span(tau0, tau1, &|tau| w.adev_at(tau)));
    if let Some(b) = a.fit.bias_instability {
        lines.push(span(tau0, tau1, &|tau| b.adev_at(tau)));
    }
    if let Some(k) = a.fit.rate_random_walk {
        lines.push(span(k.tau_from_s / 8.0, tau1, &|tau| k.adev_at(tau)));
    }
    lines
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    axes: &[AxisNoise],
) -> Result<()> {
    let points = || axes.iter().flat_map(|a| a.curve.iter());
    let (mut t0, mut t1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in points().filter(|p| p.adev > 0.0) {
        (t0, t1) = (t0.min(p.tau_s), t1.max(p.tau_s));
        (y0, y1) = (y0.min(p.adev), y1.max(p.adev));
    }
    if t0 > t1 {
        (t0, t1, y0, y1) = (1e-2, 1.0, 1e-4, 1e-2);
    }
    let (t0, t1) = (t0 / 1.3, t1 * 1.3);
    let (y0, y1) = (y0 / 2.0, y1 * 2.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT_FAMILY, 24))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(80)
        .build_cartesian_2d((t0..t1).log_scale(), (y0..y1).log_scale())
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("τ (s)")
        .y_desc(y_label)
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT_FAMILY, 15))
        .axis_desc_style((FONT_FAMILY, 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    let inside = |&(t, y): &(f64, f64)| t >= t0 && t <= t1 && y >= y0 && y <= y1;
    for (a, &color) in axes.iter().zip(&COLORS) {
        let curve: Vec<(f64, f64)> = a
            .curve
            .iter()
            .filter(|p| p.adev > 0.0)
            .map(|p| (p.tau_s, p.adev))
            .collect();
        chart
            .draw_series(LineSeries::new(
                curve.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(format!("{} axis", a.axis))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
        chart
            .draw_series(curve.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(draw_err)?;
        for line in fit_lines(a, t0, t1) {
            chart
                .draw_series(DashedLineSeries::new(
                    line.into_iter().filter(inside),
                    6,
                    4,
                    color.mix(0.7).stroke_width(1),
                ))
                .map_err(draw_err)?;
        }
    }
    chart
        .configure_series_labels()
        .label_font((FONT_FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err)?;
    area.draw_text(
        "dashed: fitted white noise (−1/2), 0.664·B floor, rate random walk (+1/2)",
        &(FONT_FAMILY, 14).into_font().color(&RGBColor(90, 90, 90)),
        (100, 40),
    )
    .map_err(draw_err)?;
    Ok(())
}
