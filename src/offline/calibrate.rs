//! `attitude calibrate mag|imu RECORDING`: the sensors' calibration from a recording (MCAP, or
//! CSV with the columns `fuse` reads), printed as the `[fuser.calibration]` section to use and,
//! with `--write FILE`, written into a configuration file (an atomic edit that keeps the rest
//! of the file, its comments and its layout). The fuser applies that section to every raw
//! sample before its filter (`fuser::calibration`); the recording keeps the raw values.
//!
//! - `mag`: hard and soft iron by a robust ellipsoid fit ([`calibration::ellipsoid`]); the
//!   recording must turn the sensor through enough of the sphere of directions
//!   ([`calibration::coverage`]), else it is refused with the figure. `--plot` draws the raw
//!   and the calibrated samples in three projections with the fitted ellipsoid.
//! - `imu`: the six-position test (or more poses) for the accelerometer's bias, scale and
//!   misalignment, and the gyro's bias ([`calibration::six_position`]).

use super::{load, report_input};
use anyhow::{bail, Context, Result};
use calibration::coverage::{coverage, Coverage};
use calibration::ellipsoid::{self, EllipsoidFit, FitOptions};
use calibration::six_position::{self, ImuCalibration};
use calibration::{M3, V3};
use serde_json::json;
use shared::SampleFlags;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `attitude calibrate`'s sensors.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Magnetometer hard and soft iron from a recording that turned the vehicle through every
    /// orientation (by hand, away from steel, motors off).
    ///
    /// A robust ellipsoid fit (algebraic, then reweighted against outliers, then refined on
    /// the geometric residual). Prints the coverage of the sphere of directions (a recording
    /// below --min-coverage is refused: rotate the vehicle through every orientation), the
    /// field strength, the residual of |field| before and after (the fitness; above
    /// --max-residual refused), and the [fuser.calibration] lines to use.
    Mag {
        /// Recording (.mcap) or samples (.csv with mag_x, mag_y, mag_z).
        file: PathBuf,
        /// Write the calibration into this configuration file (TOML; created if missing; the
        /// rest of the file kept as it is).
        #[arg(long, value_name = "FILE")]
        write: Option<PathBuf>,
        /// Draw the raw and the calibrated samples (xy, xz, yz) with the fitted ellipsoid (PNG).
        #[arg(long, value_name = "PNG")]
        plot: Option<PathBuf>,
        /// Least coverage of the sphere of directions accepted, 0 to 1.
        #[arg(long, value_name = "FRACTION", default_value_t = 0.5, value_parser = parse_fraction)]
        min_coverage: f64,
        /// Largest residual accepted (RMS of |calibrated| − field strength, as a fraction of
        /// the field strength), 0 to 1.
        #[arg(long, value_name = "FRACTION", default_value_t = 0.05, value_parser = parse_fraction)]
        max_residual: f64,
        /// Print JSON (for scripts) instead of a table.
        #[arg(long)]
        json: bool,
        /// Accept an input with damaged chunks: use what could be read.
        #[arg(long)]
        allow_damaged: bool,
    },
    /// Accelerometer bias, scale and misalignment, and gyro bias, from static poses: each axis
    /// up and then down, 2 s or more still each (the six-position test); misalignment is fitted
    /// from 9 poses or more, when they determine it.
    Imu {
        /// Recording (.mcap) or samples (.csv).
        file: PathBuf,
        /// Write the calibration into this configuration file (TOML; created if missing; the
        /// rest of the file kept as it is).
        #[arg(long, value_name = "FILE")]
        write: Option<PathBuf>,
        /// Local gravity, m/s² (9.78 at the equator to 9.83 at the poles).
        #[arg(long, value_name = "MPS2", default_value_t = shared::frames::STANDARD_GRAVITY_MPS2, value_parser = parse_gravity)]
        gravity: f64,
        /// Print JSON (for scripts) instead of a table.
        #[arg(long)]
        json: bool,
        /// Accept an input with damaged chunks: use what could be read.
        #[arg(long)]
        allow_damaged: bool,
    },
}

fn parse_fraction(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{text:?} is not a fraction from 0 to 1")),
    }
}

fn parse_gravity(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (9.7..=9.9).contains(&v) => Ok(v),
        _ => Err(format!("{text:?} is not a gravity from 9.7 to 9.9 m/s²")),
    }
}

/// A calibration the recording does not support (too little coverage, a poor fit).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

/// Runs `attitude calibrate`.
pub fn run(what: &What) -> Result<()> {
    match what {
        What::Mag {
            file,
            write,
            plot,
            min_coverage,
            max_residual,
            json,
            allow_damaged,
        } => {
            if let Some(p) = plot {
                super::allan_plot::check_png_name(p)?;
            }
            let m = calibrate_mag(file, *allow_damaged, *min_coverage, *max_residual)?;
            let entries = mag_entries(&m.fit);
            if *json {
                println!("{}", serde_json::to_string_pretty(&mag_json(&m))?);
            } else {
                print!("{}", render_mag(file, &m, &entries));
            }
            if let Some(p) = plot {
                draw_mag(&m, p)?;
                eprintln!("plot written to {}", p.display());
            }
            if let Some(w) = write {
                write_section(w, &entries)?;
                eprintln!("[fuser.calibration] written to {}", w.display());
            }
        }
        What::Imu {
            file,
            write,
            gravity,
            json,
            allow_damaged,
        } => {
            let c = calibrate_imu(file, *allow_damaged, *gravity)?;
            let entries = imu_entries(&c);
            if *json {
                println!("{}", serde_json::to_string_pretty(&imu_json(&c))?);
            } else {
                print!("{}", render_imu(file, &c, &entries));
            }
            if let Some(w) = write {
                write_section(w, &entries)?;
                eprintln!("[fuser.calibration] written to {}", w.display());
            }
        }
    }
    Ok(())
}

/// What `calibrate mag` found.
#[derive(Debug, Clone)]
pub struct MagResult {
    /// The fit.
    pub fit: EllipsoidFit,
    /// The coverage of the calibrated directions.
    pub coverage: Coverage,
    /// The raw samples (for the plot).
    pub raw: Vec<V3>,
}

/// The field samples of a recording.
fn field_samples(file: &Path, allow_damaged: bool) -> Result<Vec<V3>> {
    let rec = load(file)?;
    report_input(&rec, allow_damaged)?;
    let points: Vec<V3> = rec
        .samples
        .iter()
        .filter(|s| s.has(SampleFlags::MAG) && s.mag_au.iter().all(|v| v.is_finite()))
        .map(|s| s.mag_au)
        .collect();
    if points.is_empty() {
        bail!(
            "{} has no magnetometer samples (a CSV needs mag_x, mag_y, mag_z)",
            file.display()
        );
    }
    Ok(points)
}

/// The magnetometer calibration of `file`, refused below `min_coverage` or above
/// `max_residual`.
pub fn calibrate_mag(
    file: &Path,
    allow_damaged: bool,
    min_coverage: f64,
    max_residual: f64,
) -> Result<MagResult> {
    let raw = field_samples(file, allow_damaged)?;
    let fit = match ellipsoid::fit(&raw, &FitOptions::default()) {
        Ok(f) => f,
        Err(e) => {
            // Without an ellipsoid there is no centre to see the directions from: the raw
            // directions say how little the sensor was turned (a small hard iron aside).
            let c = coverage(&raw);
            return Err(Refused(format!(
                "{}: {e}; the raw field directions cover {:.0} % of the sphere",
                file.display(),
                100.0 * c.fraction
            ))
            .into());
        }
    };
    let calibrated: Vec<V3> = raw.iter().map(|p| fit.apply(*p)).collect();
    let cov = coverage(&calibrated);
    if cov.fraction < min_coverage {
        return Err(Refused(format!(
            "{}: the field samples cover {:.0} % of the sphere of directions ({} of {} cells; \
             all within {:.0}° of one direction), at least {:.0} % is needed: rotate the vehicle \
             through every orientation (each axis up and down, and turned about it) and record \
             again",
            file.display(),
            100.0 * cov.fraction,
            cov.cells_covered,
            calibration::coverage::CELLS,
            cov.cone_half_angle_rad.to_degrees(),
            100.0 * min_coverage
        ))
        .into());
    }
    if fit.residual_after > max_residual {
        return Err(Refused(format!(
            "{}: the fit leaves a residual of {:.2} % of the field (at most {:.2} % accepted): \
             the field was not steady (steel or motors nearby, a disturbance), record again \
             away from it",
            file.display(),
            100.0 * fit.residual_after,
            100.0 * max_residual
        ))
        .into());
    }
    Ok(MagResult {
        fit,
        coverage: cov,
        raw,
    })
}

/// A TOML-ready value: an array of numbers, or of arrays.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// `[x, y, z]`.
    Vector(V3),
    /// `[[…], […], […]]`.
    Matrix(M3),
}

impl Entry {
    fn text(&self) -> String {
        let v = |v: &V3| format!("[{}, {}, {}]", num(v[0]), num(v[1]), num(v[2]));
        match self {
            Entry::Vector(x) => v(x),
            Entry::Matrix(m) => format!("[{}, {}, {}]", v(&m[0]), v(&m[1]), v(&m[2])),
        }
    }

    fn value(&self) -> toml_edit::Value {
        let arr = |v: &V3| {
            let mut a = toml_edit::Array::new();
            for x in v {
                a.push(*x);
            }
            a
        };
        match self {
            Entry::Vector(x) => toml_edit::Value::Array(arr(x)),
            Entry::Matrix(m) => {
                let mut a = toml_edit::Array::new();
                for row in m {
                    a.push(toml_edit::Value::Array(arr(row)));
                }
                toml_edit::Value::Array(a)
            }
        }
    }
}

/// Shortest round-trip text of a number, always with a decimal point (TOML floats).
fn num(x: f64) -> String {
    let mut b = ryu::Buffer::new();
    b.format(x).to_owned()
}

fn mag_entries(f: &EllipsoidFit) -> Vec<(&'static str, Entry)> {
    // The fit's soft iron is symmetric to rounding; written exactly symmetric, as the fuser
    // checks it.
    let mut s = f.soft_iron;
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        let m = 0.5 * (s[i][j] + s[j][i]);
        s[i][j] = m;
        s[j][i] = m;
    }
    vec![
        ("mag_offset", Entry::Vector(f.offset)),
        ("mag_soft_iron", Entry::Matrix(s)),
    ]
}

fn imu_entries(c: &ImuCalibration) -> Vec<(&'static str, Entry)> {
    vec![
        ("acc_bias", Entry::Vector(c.acc_bias)),
        ("acc_matrix", Entry::Matrix(c.acc_matrix)),
        ("gyro_bias", Entry::Vector(c.gyro_bias)),
    ]
}

fn section_text(entries: &[(&str, Entry)]) -> String {
    let mut out = String::from("[fuser.calibration]\n");
    for (k, v) in entries {
        let _ = writeln!(out, "{k} = {}", v.text());
    }
    out
}

fn render_mag(file: &Path, m: &MagResult, entries: &[(&str, Entry)]) -> String {
    let f = &m.fit;
    let c = &m.coverage;
    let offset_norm = calibration::norm(f.offset);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "magnetometer calibration of {} ({} field samples, {} inliers)",
        file.display(),
        f.points,
        f.inliers
    );
    let _ = writeln!(
        out,
        "coverage        {:.0} % of the sphere of directions ({} of {} cells)",
        100.0 * c.fraction,
        c.cells_covered,
        calibration::coverage::CELLS
    );
    let _ = writeln!(
        out,
        "field strength  {} (the samples' unit)",
        sig(f.field_strength)
    );
    let _ = writeln!(
        out,
        "hard iron       [{}, {}, {}]: {:.1} % of the field",
        sig(f.offset[0]),
        sig(f.offset[1]),
        sig(f.offset[2]),
        100.0 * offset_norm / f.field_strength
    );
    let _ = writeln!(
        out,
        "soft iron       axes {:.3}, {:.3}, {:.3} of the field (1 = none)",
        f.semi_axes[0] / f.field_strength,
        f.semi_axes[1] / f.field_strength,
        f.semi_axes[2] / f.field_strength
    );
    let _ = writeln!(
        out,
        "residual        before {:.2} % of the field, after {:.2} % (fitness; {:.2} % with the \
         {} outliers)",
        100.0 * f.residual_before,
        100.0 * f.residual_after,
        100.0 * f.residual_after_all,
        f.points - f.inliers
    );
    let _ = writeln!(out, "\nadd to the configuration file (or --write FILE):\n");
    out.push_str(&section_text(entries));
    out
}

fn render_imu(file: &Path, c: &ImuCalibration, entries: &[(&str, Entry)]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "accelerometer and gyro calibration of {} ({} static poses, {} of 6 faces)",
        file.display(),
        c.poses.len(),
        c.faces_covered
    );
    for (i, p) in c.poses.iter().enumerate() {
        let n = calibration::norm(p.acc_mean);
        let _ = writeln!(
            out,
            "  pose {:>2}  {:5.1} s  gravity along [{:+.3}, {:+.3}, {:+.3}], |a| {:.4} m/s²",
            i + 1,
            p.duration_s,
            p.acc_mean[0] / n,
            p.acc_mean[1] / n,
            p.acc_mean[2] / n,
            n
        );
    }
    let _ = writeln!(
        out,
        "acc bias        [{:+.4}, {:+.4}, {:+.4}] m/s²",
        c.acc_bias[0], c.acc_bias[1], c.acc_bias[2]
    );
    let _ = writeln!(
        out,
        "acc scale error [{:+.3}, {:+.3}, {:+.3}] %",
        100.0 * c.acc_scale_error[0],
        100.0 * c.acc_scale_error[1],
        100.0 * c.acc_scale_error[2]
    );
    let _ = writeln!(
        out,
        "misalignment    {}",
        if c.misalignment_fitted {
            format!(
                "[{:+.5}, {:+.5}, {:+.5}] (xy, xz, yz)",
                c.acc_matrix[0][1], c.acc_matrix[0][2], c.acc_matrix[1][2]
            )
        } else {
            format!(
                "not determined by these poses (fewer than {} or only the faces): left at 0",
                six_position::MIN_POSES_FOR_MISALIGNMENT
            )
        }
    );
    let _ = writeln!(
        out,
        "gyro bias       [{:+.5}, {:+.5}, {:+.5}] rad/s ([{:+.3}, {:+.3}, {:+.3}] °/s)",
        c.gyro_bias[0],
        c.gyro_bias[1],
        c.gyro_bias[2],
        c.gyro_bias[0].to_degrees(),
        c.gyro_bias[1].to_degrees(),
        c.gyro_bias[2].to_degrees()
    );
    let _ = writeln!(
        out,
        "residual        |a| − g RMS over the poses: before {:.4} m/s², after {:.4} m/s²",
        c.residual_before_mps2, c.residual_after_mps2
    );
    let _ = writeln!(out, "\nadd to the configuration file (or --write FILE):\n");
    out.push_str(&section_text(entries));
    out
}

/// Four significant figures.
fn sig(x: f64) -> String {
    format!("{x:.4}")
}

fn mag_json(m: &MagResult) -> serde_json::Value {
    let f = &m.fit;
    json!({
        "points": f.points,
        "inliers": f.inliers,
        "coverage": m.coverage.fraction,
        "cells_covered": m.coverage.cells_covered,
        "field_strength": f.field_strength,
        "offset": f.offset,
        "soft_iron": f.soft_iron,
        "semi_axes": f.semi_axes,
        "residual_before": f.residual_before,
        "residual_after": f.residual_after,
        "residual_after_all": f.residual_after_all,
    })
}

fn imu_json(c: &ImuCalibration) -> serde_json::Value {
    json!({
        "poses": c.poses.iter().map(|p| json!({
            "acc_mean": p.acc_mean, "gyro_mean": p.gyro_mean,
            "duration_s": p.duration_s, "start_index": p.start_index,
        })).collect::<Vec<_>>(),
        "faces_covered": c.faces_covered,
        "acc_bias": c.acc_bias,
        "acc_matrix": c.acc_matrix,
        "acc_scale_error": c.acc_scale_error,
        "misalignment_fitted": c.misalignment_fitted,
        "gyro_bias": c.gyro_bias,
        "residual_before_mps2": c.residual_before_mps2,
        "residual_after_mps2": c.residual_after_mps2,
    })
}

/// The accelerometer and gyro calibration of `file`.
pub fn calibrate_imu(file: &Path, allow_damaged: bool, gravity: f64) -> Result<ImuCalibration> {
    let rec = load(file)?;
    report_input(&rec, allow_damaged)?;
    let usable: Vec<&shared::ImuSample> = rec
        .samples
        .iter()
        .filter(|s| s.has(SampleFlags::ACC) && s.has(SampleFlags::GYRO))
        .collect();
    if usable.len() < 2 {
        bail!(
            "{} has {} samples with an accelerometer and a gyro: nothing to calibrate",
            file.display(),
            usable.len()
        );
    }
    let mut dts: Vec<u64> = usable
        .windows(2)
        .filter_map(|w| w[1].t_device_ns.checked_sub(w[0].t_device_ns))
        .filter(|&d| d > 0)
        .collect();
    if dts.is_empty() {
        bail!("{}: the device time never advances", file.display());
    }
    let mid = dts.len() / 2;
    dts.select_nth_unstable(mid);
    let rate_hz = 1e9 / dts[mid] as f64;
    let acc: Vec<V3> = usable.iter().map(|s| s.acc_mps2).collect();
    let gyro: Vec<V3> = usable.iter().map(|s| s.gyro_radps).collect();
    let options = six_position::Options {
        gravity_mps2: gravity,
        ..Default::default()
    };
    let poses = six_position::find_poses(&acc, &gyro, rate_hz, &options)?;
    six_position::calibrate(&poses, &options)
        .map_err(|e| Refused(format!("{}: {e}", file.display())).into())
}

/// Sets `[fuser.calibration]`'s `entries` in the TOML file `path` (created if missing), keeping
/// every other line, and checks that the result is a valid configuration before it replaces
/// the file: written beside it, flushed, renamed over it, the directory flushed.
pub fn write_section(path: &Path, entries: &[(&str, Entry)]) -> Result<()> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .with_context(|| format!("{} is not TOML", path.display()))?;
    let fuser = doc
        .entry("fuser")
        .or_insert_with(|| {
            let mut t = toml_edit::Table::new();
            t.set_implicit(true);
            toml_edit::Item::Table(t)
        })
        .as_table_mut()
        .with_context(|| format!("{}: `fuser` is not a table", path.display()))?;
    let cal = fuser
        .entry("calibration")
        .or_insert_with(|| toml_edit::Item::Table(toml_edit::Table::new()))
        .as_table_mut()
        .with_context(|| format!("{}: `fuser.calibration` is not a table", path.display()))?;
    for (k, v) in entries {
        cal[*k] = toml_edit::Item::Value(v.value());
    }
    let out = doc.to_string();
    // The edited file must still be a configuration `run` accepts.
    let cfg: crate::config::FileConfig = toml::from_str(&out)
        .with_context(|| format!("{} would not be a valid configuration", path.display()))?;
    cfg.fuser
        .filter
        .validate()
        .with_context(|| format!("{} would not be a valid configuration", path.display()))?;
    write_atomically(path, out.as_bytes())
}

/// Replaces `path` with `bytes` so that a crash leaves the old file or the new one.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .with_context(|| format!("{} names no file", path.display()))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(".calibrate.tmp");
    let tmp = dir.join(tmp_name);
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        // Keep the old file's permissions (a configuration may be readable by its user only).
        if let Ok(meta) = std::fs::metadata(path) {
            std::fs::set_permissions(&tmp, meta.permissions())?;
        }
        drop(f);
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(&dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// The three projections of the raw and the calibrated samples with the fitted ellipsoid's
/// sections through its centre.
fn draw_mag(m: &MagResult, output: &Path) -> Result<()> {
    use super::plot::{draw_err, register_font, FONT_FAMILY};
    use plotters::prelude::*;
    register_font()?;
    let pending = super::output::Pending::keeping_extension(output);
    {
        let root = BitMapBackend::new(pending.path(), (1500, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let panels = root.split_evenly((1, 3));
        let f = &m.fit;
        // At most 4000 points a cloud: enough to show its shape, quick to draw.
        let step = (m.raw.len() / 4000).max(1);
        let raw: Vec<V3> = m.raw.iter().step_by(step).copied().collect();
        let cal: Vec<V3> = raw.iter().map(|p| f.apply(*p)).collect();
        // The ellipsoid: raw = offset + W⁻¹·R·u for unit u; drawn as its sections.
        let w = nalgebra::Matrix3::from_fn(|i, j| f.soft_iron[i][j]);
        let w_inv = w.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity);
        let extent = raw
            .iter()
            .chain(&cal)
            .flat_map(|p| p.iter())
            .fold(0.0f64, |a, v| a.max(v.abs()))
            * 1.1;
        for (panel, (a, b, name)) in
            panels
                .iter()
                .zip([(0, 1, "x–y"), (0, 2, "x–z"), (1, 2, "y–z")])
        {
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("field, {name}"), (FONT_FAMILY, 22))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(-extent..extent, -extent..extent)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .label_style((FONT_FAMILY, 14))
                .draw()
                .map_err(draw_err)?;
            let grey = RGBColor(150, 150, 150);
            let blue = RGBColor(31, 119, 180);
            chart
                .draw_series(
                    raw.iter()
                        .map(|p| Circle::new((p[a], p[b]), 1, grey.filled())),
                )
                .map_err(draw_err)?
                .label("raw")
                .legend(move |(x, y)| Circle::new((x, y), 4, grey.filled()));
            chart
                .draw_series(
                    cal.iter()
                        .map(|p| Circle::new((p[a], p[b]), 1, blue.filled())),
                )
                .map_err(draw_err)?
                .label("calibrated")
                .legend(move |(x, y)| Circle::new((x, y), 4, blue.filled()));
            let section: Vec<(f64, f64)> = (0..=200)
                .map(|k| {
                    let t = k as f64 * std::f64::consts::TAU / 200.0;
                    let mut u = nalgebra::Vector3::zeros();
                    u[a] = t.cos();
                    u[b] = t.sin();
                    let x = w_inv * u * f.field_strength;
                    (f.offset[a] + x[a], f.offset[b] + x[b])
                })
                .collect();
            chart
                .draw_series(LineSeries::new(section, RED.stroke_width(2)))
                .map_err(draw_err)?
                .label("fitted ellipsoid")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FONT_FAMILY, 14))
                .draw()
                .map_err(draw_err)?;
        }
        root.present()
            .map_err(draw_err)
            .with_context(|| format!("cannot write {}", output.display()))?;
    }
    pending.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writing_the_section_keeps_the_rest_of_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vehicle.toml");
        let before = "# my vehicle\n[fuser]\n# the filter\nfilter = \"keel\"\n\n[logger]\noutput = \"flight.mcap\"\n";
        std::fs::write(&path, before).unwrap();
        let entries = vec![
            ("mag_offset", Entry::Vector([0.1, -0.2, 0.3])),
            ("mag_soft_iron", Entry::Matrix(calibration::IDENTITY)),
        ];
        write_section(&path, &entries).unwrap();
        let after = std::fs::read_to_string(&path).unwrap();
        assert!(
            after.starts_with("# my vehicle\n[fuser]\n# the filter\nfilter = \"keel\"\n"),
            "{after}"
        );
        assert!(after.contains("output = \"flight.mcap\""));
        let cfg: crate::config::FileConfig = toml::from_str(&after).unwrap();
        assert_eq!(cfg.fuser.filter.calibration.mag_offset, [0.1, -0.2, 0.3]);
        // Again: replaced, not repeated.
        write_section(&path, &entries).unwrap();
        let again = std::fs::read_to_string(&path).unwrap();
        assert_eq!(again.matches("mag_offset").count(), 1);
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
    }

    #[test]
    fn a_value_the_fuser_would_refuse_is_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vehicle.toml");
        std::fs::write(&path, "[fuser]\nfilter = \"keel\"\n").unwrap();
        let bad = vec![("gyro_bias", Entry::Vector([9.0, 0.0, 0.0]))];
        assert!(write_section(&path, &bad).is_err());
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "[fuser]\nfilter = \"keel\"\n"
        );
        // Not TOML: left alone.
        std::fs::write(&path, "[fuser\n").unwrap();
        assert!(write_section(&path, &bad).is_err());
    }
}
