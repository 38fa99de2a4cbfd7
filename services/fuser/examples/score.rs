//! Development scorer: fuses the shared data's CSV files with a filter and prints the
//! inclination RMSE (BROAD's metric: only `movement = 1` rows when the file has the column).
//!
//! `cargo run --release -p fuser --example score -- FILE.csv... [-P filter.key=value]...`
use fuser::filter::{FilterConfig, FilterKind};
use shared::frames::inclination_between;
use shared::{ImuSample, SampleFlags};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut cfg = FilterConfig::default();
    let mut files = Vec::new();
    let mut it = args.iter();
    let mut no_mag = false;
    let mut dump: Option<std::fs::File> = None;
    while let Some(a) = it.next() {
        if a == "-P" {
            let kv = it.next().expect("-P key=value");
            let (k, v) = kv.split_once('=').expect("key=value");
            cfg.set(k, v).expect("parameter");
        } else if a == "--filter" {
            cfg.filter = FilterKind::from_name(it.next().expect("name")).expect("filter");
        } else if a == "--dump" {
            dump = Some(std::fs::File::create(it.next().expect("path")).expect("dump file"));
        } else if a == "--no-mag" {
            no_mag = true;
        } else {
            files.push(a.clone());
        }
    }
    let mut total = 0.0;
    for f in &files {
        let text = std::fs::read_to_string(f).expect("read");
        let mut lines = text.lines();
        let hdr: Vec<&str> = lines.next().expect("header").split(',').collect();
        let col = |n: &str| hdr.iter().position(|h| *h == n);
        let (t, gx, ax) = (
            col("t_s").unwrap(),
            col("gyr_x").unwrap(),
            col("acc_x").unwrap(),
        );
        let (mx, qw, mv) = (col("mag_x"), col("q_w").unwrap(), col("movement"));
        let mut filter = cfg.build().expect("filter");
        let (mut se, mut n, mut worst) = (0.0, 0usize, 0.0f64);
        let mut series = Vec::new();
        let mut headings = Vec::new();
        for (k, line) in lines.enumerate() {
            let v: Vec<f64> = line
                .split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            let mut s = ImuSample {
                seq: k as u64,
                t_device_ns: (v[t] * 1e9).round() as u64,
                gyro_radps: [v[gx], v[gx + 1], v[gx + 2]],
                acc_mps2: [v[ax], v[ax + 1], v[ax + 2]],
                flags: SampleFlags::ACC | SampleFlags::GYRO,
                ..ImuSample::default()
            };
            if let (Some(m), false) = (mx, no_mag) {
                s.mag_au = [v[m], v[m + 1], v[m + 2]];
                s.flags |= SampleFlags::MAG;
            }
            let a = filter.step(&s);
            let q = [v[qw], v[qw + 1], v[qw + 2], v[qw + 3]];
            let moving = mv.is_none_or(|c| v[c] == 1.0);
            if let Some(d) = &mut dump {
                use std::io::Write;
                let e = inclination_between(a.q, q).to_degrees();
                let b = a.gyro_bias_radps.map(f64::to_degrees);
                writeln!(
                    d,
                    "{},{},{},{},{},{},{}",
                    v[t], e, b[0], b[1], b[2], a.status, a.vibration_mps2
                )
                .unwrap();
            }
            if q.iter().all(|x| x.is_finite()) && moving {
                let e = inclination_between(a.q, q).to_degrees();
                se += e * e;
                n += 1;
                worst = worst.max(e);
                series.push((v[t], e));
                headings.push(heading_twist(a.q, q));
            }
        }
        let rmse = (se / n as f64).sqrt();
        total += rmse;
        // error at quarters of the scored span, to see growth
        let qs: Vec<String> = (1..=4)
            .map(|i| {
                let j = (series.len() * i / 4).saturating_sub(1);
                format!("{:.2}", series.get(j).map(|p| p.1).unwrap_or(f64::NAN))
            })
            .collect();
        let name = std::path::Path::new(f)
            .file_name()
            .unwrap()
            .to_string_lossy();
        // Heading after removing one constant offset (BROAD's metric), degrees.
        let (sx, sy) = headings
            .iter()
            .fold((0.0, 0.0), |(x, y), h: &f64| (x + h.cos(), y + h.sin()));
        let offset = sy.atan2(sx);
        let h_rmse = (headings
            .iter()
            .map(|h| shared::frames::wrap_pi(h - offset).powi(2))
            .sum::<f64>()
            / headings.len() as f64)
            .sqrt()
            .to_degrees();
        println!(
            "{name:48} rmse {rmse:6.3}  max {worst:6.2}  quarters {}  heading {h_rmse:6.2}",
            qs.join(" ")
        );
    }
    println!("mean {:.3}", total / files.len() as f64);
}

/// The twist about the world vertical of `q_est ⊗ q_true⁻¹`, rad.
fn heading_twist(est: [f64; 4], truth: [f64; 4]) -> f64 {
    use nalgebra::{Quaternion, UnitQuaternion};
    let e = UnitQuaternion::from_quaternion(Quaternion::new(est[0], est[1], est[2], est[3]));
    let t =
        UnitQuaternion::from_quaternion(Quaternion::new(truth[0], truth[1], truth[2], truth[3]));
    let d = e * t.inverse();
    2.0 * d.k.atan2(d.w)
}
