//! `attitude calibrate mag|imu` on synthetic recordings of known distortion, and the
//! calibration applied by the fuser (`fuse`, `verify`).

use crate::util::{assert_success, AttitudeSandbox, Sandbox};
use std::io::Write;
use std::time::Duration;
use synthetic::catalog::{
    CALIBRATION_HARD_IRON_AU, CALIBRATION_SOFT_IRON, SIX_POSITION_ACC_BIAS, SIX_POSITION_ACC_SCALE,
    SIX_POSITION_GYRO_BIAS,
};

const WATCHDOG: Duration = Duration::from_secs(300);

fn json_of(out: &std::process::Output) -> serde_json::Value {
    assert_success(out);
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn v3(v: &serde_json::Value) -> [f64; 3] {
    std::array::from_fn(|i| v[i].as_f64().expect("a number"))
}

fn m3(v: &serde_json::Value) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| v3(&v[i]))
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn det(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The yaw RMSE of `file` (fused, with a reference), degrees.
fn yaw_rmse_deg(sb: &Sandbox, file: &str) -> f64 {
    let e = json_of(&sb.run(&["eval", file, "--json"], WATCHDOG));
    e["accuracy"]["filter"]["yaw"]["rmse_deg"]
        .as_f64()
        .expect("a yaw RMSE")
}

#[test]
fn calibrate_mag_recovers_a_hard_iron_of_30_percent_and_a_soft_iron_of_15_percent_within_1_percent()
{
    // GIVEN a recording turned through every orientation, with a known hard and soft iron.
    let sb = Sandbox::new("calmagtruth");
    assert_success(&sb.run(
        &["synth", "--profile", "mag-calibration", "-o", "cal.csv"],
        WATCHDOG,
    ));
    // WHEN it is calibrated.
    let j = json_of(&sb.run(&["calibrate", "mag", "cal.csv", "--json"], WATCHDOG));
    // THEN the offset is within 1 % of the field (|B| = 1 a.u.) and W·S is the identity within
    // 1 % (W the fitted correction, S the truth; their common scale is the field strength's).
    let o = v3(&j["offset"]);
    let err: f64 = (0..3)
        .map(|i| (o[i] - CALIBRATION_HARD_IRON_AU[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    let w = m3(&j["soft_iron"]);
    let p = mul(&w, &CALIBRATION_SOFT_IRON);
    let c = det(&p).cbrt();
    let soft_err = (0..3)
        .flat_map(|i| (0..3).map(move |k| (i, k)))
        .map(|(i, k)| (p[i][k] / c - f64::from(u8::from(i == k))).abs())
        .fold(0.0, f64::max);
    println!(
        "calibration-figures: synthetic mag: offset error {:.3} % of the field, soft-iron error \
         {:.3} %, coverage {:.0} %, residual before {:.2} % after {:.2} %",
        100.0 * err,
        100.0 * soft_err,
        100.0 * j["coverage"].as_f64().unwrap(),
        100.0 * j["residual_before"].as_f64().unwrap(),
        100.0 * j["residual_after"].as_f64().unwrap()
    );
    assert!(err < 0.01, "offset {o:?}, error {err}");
    assert!(soft_err < 0.01, "soft iron {w:?}, error {soft_err}");
}

#[test]
fn with_the_calibration_keels_heading_is_within_1_2_times_of_an_undistorted_field_and_verify_reproduces_it(
) {
    let sb = Sandbox::new("calmagheading");
    for (profile, file) in [
        ("mag-calibration", "cal.csv"),
        ("mag-turns", "clean.csv"),
        ("mag-distorted", "distorted.csv"),
    ] {
        assert_success(&sb.run(&["synth", "--profile", profile, "-o", file], WATCHDOG));
    }
    // GIVEN the calibration written into a configuration file with other settings in it.
    std::fs::write(
        sb.path("vehicle.toml"),
        "# my quad\n[logger]\noutput = \"flight.mcap\"\n",
    )
    .unwrap();
    assert_success(&sb.run(
        &[
            "calibrate",
            "mag",
            "cal.csv",
            "--write",
            "vehicle.toml",
            "--plot",
            "cal.png",
        ],
        WATCHDOG,
    ));
    let toml = std::fs::read_to_string(sb.path("vehicle.toml")).unwrap();
    assert!(
        toml.starts_with("# my quad\n[logger]\noutput = \"flight.mcap\"\n"),
        "{toml}"
    );
    assert!(toml.contains("[fuser.calibration]") && toml.contains("mag_soft_iron"));
    let png = std::fs::read(sb.path("cal.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // WHEN the three are fused.
    for (input, output, config) in [
        ("clean.csv", "clean.mcap", None),
        ("distorted.csv", "raw.mcap", None),
        ("distorted.csv", "calibrated.mcap", Some("vehicle.toml")),
    ] {
        let mut args = Vec::new();
        if let Some(c) = config {
            args.extend(["--config", c]);
        }
        args.extend(["fuse", input, "-o", output]);
        assert_success(&sb.run(&args, WATCHDOG));
    }
    let (clean, raw, calibrated) = (
        yaw_rmse_deg(&sb, "clean.mcap"),
        yaw_rmse_deg(&sb, "raw.mcap"),
        yaw_rmse_deg(&sb, "calibrated.mcap"),
    );
    println!(
        "calibration-figures: keel heading RMSE on mag-turns: undistorted {clean:.3}°, distorted \
         without calibration {raw:.2}°, with {calibrated:.3}° ({:.2}× undistorted)",
        calibrated / clean
    );
    // THEN within 1.2× of the clean field, where without it is tens of degrees off.
    assert!(calibrated <= 1.2 * clean, "{calibrated} vs {clean}");
    assert!(raw > 10.0, "{raw}");
    // AND the recording says which calibration it applied: verify reproduces it bit for bit,
    // from the raw samples it keeps.
    let out = sb.run(&["verify", "calibrated.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("calibration  magnetometer"));
    let rec = sb.read_recording("calibrated.mcap");
    let fuser = &rec.metadata["fuser"];
    assert!(
        fuser["calibration.mag_offset"].starts_with('['),
        "{fuser:?}"
    );
    let distorted = sb.read_recording("raw.mcap");
    assert_eq!(
        rec.samples[100].mag_au, distorted.samples[100].mag_au,
        "raw values recorded"
    );
}

#[test]
fn a_recording_within_a_90_degree_cone_of_directions_is_refused_with_its_coverage() {
    // GIVEN a field seen only within 45° of one direction (a 90° cone), distorted, with noise.
    let sb = Sandbox::new("calmagcone");
    let mut f = std::fs::File::create(sb.path("cone.csv")).unwrap();
    writeln!(
        f,
        "t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z"
    )
    .unwrap();
    let n = 3000;
    for k in 0..n {
        // A spiral over the cap of half-angle 45° about +z.
        let frac = (k as f64 + 0.5) / n as f64;
        let theta = 45f64.to_radians() * frac.sqrt();
        let phi = k as f64 * 2.399_963;
        let d = [
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        ];
        let noise = 0.003 * ((k * 7919 % 1000) as f64 / 500.0 - 1.0);
        let s = &CALIBRATION_SOFT_IRON;
        let m: [f64; 3] = std::array::from_fn(|i| {
            (0..3).map(|j| s[i][j] * d[j]).sum::<f64>() + CALIBRATION_HARD_IRON_AU[i] + noise
        });
        writeln!(
            f,
            "{},0,0,0,0,0,9.81,{},{},{}",
            k as f64 * 0.01,
            m[0],
            m[1],
            m[2]
        )
        .unwrap();
    }
    drop(f);
    // WHEN it is calibrated.
    let out = sb.run(&["calibrate", "mag", "cone.csv"], WATCHDOG);
    // THEN refused (exit 1), saying how much it covers and what to do.
    let err = String::from_utf8_lossy(&out.stderr);
    println!("calibration-figures: 90° cone: {}", err.trim());
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("% of the sphere"), "{err}");
    assert!(
        err.contains("rotate the vehicle through every orientation"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "no calibration printed");
}

#[test]
fn calibrate_imu_recovers_biases_of_0_2_and_scale_errors_of_1_percent_within_10_percent() {
    let sb = Sandbox::new("calimu");
    assert_success(&sb.run(
        &["synth", "--profile", "six-position", "-o", "six.csv"],
        WATCHDOG,
    ));
    let j = json_of(&sb.run(&["calibrate", "imu", "six.csv", "--json"], WATCHDOG));
    let (bias, scale, gyro) = (
        v3(&j["acc_bias"]),
        v3(&j["acc_scale_error"]),
        v3(&j["gyro_bias"]),
    );
    println!(
        "calibration-figures: six-position: acc bias {bias:?} (truth {SIX_POSITION_ACC_BIAS:?}), \
         scale error {scale:?} (truth {SIX_POSITION_ACC_SCALE:?}), gyro bias {gyro:?}, {} poses",
        j["poses"].as_array().map_or(0, Vec::len)
    );
    for i in 0..3 {
        assert!(
            (bias[i] - SIX_POSITION_ACC_BIAS[i]).abs() <= 0.1 * 0.2,
            "{bias:?}"
        );
        assert!(
            (scale[i] - SIX_POSITION_ACC_SCALE[i]).abs() <= 0.1 * 0.01,
            "{scale:?}"
        );
        assert!(
            (gyro[i] - SIX_POSITION_GYRO_BIAS[i]).abs() <= 1e-3,
            "{gyro:?}"
        );
    }
    assert_eq!(j["faces_covered"], 6);
    // A recording with no static pose at all (the calibration profile keeps turning) is
    // refused, naming the faces it lacks.
    assert_success(&sb.run(
        &[
            "synth",
            "--profile",
            "mag-turns",
            "-o",
            "turns.csv",
            "--duration",
            "10",
        ],
        WATCHDOG,
    ));
    let out = sb.run(&["calibrate", "imu", "turns.csv"], WATCHDOG);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing:"));
}

#[test]
fn options_that_cannot_apply_are_refused_with_exit_2() {
    let sb = Sandbox::new("calopts");
    for args in [
        vec!["calibrate", "mag", "x.csv", "--min-coverage", "2"],
        vec!["calibrate", "mag", "x.csv", "--max-residual", "nan"],
        vec!["calibrate", "imu", "x.csv", "--gravity", "1e300"],
    ] {
        assert_eq!(sb.run(&args, WATCHDOG).status.code(), Some(2), "{args:?}");
    }
    // A plot that is not a PNG is refused before any work.
    let out = sb.run(&["calibrate", "mag", "x.csv", "--plot", "p.jpg"], WATCHDOG);
    assert_ne!(out.status.code(), Some(0));
    // An empty file.
    std::fs::write(sb.path("empty.csv"), "").unwrap();
    let out = sb.run(&["calibrate", "mag", "empty.csv"], WATCHDOG);
    assert_ne!(out.status.code(), Some(0));
}
