//! MAVLink out and in, against an independent peer: pymavlink, as a ground station that listens
//! to `--mavlink` and as a flight controller that streams `HIGHRES_IMU` into
//! `--source mavlink:…`.
//!
//! The tests set pymavlink up themselves: on first use a virtual environment under the target
//! dir with the versions pinned in `tests/python/requirements-mavlink.txt` (never the system
//! Python). Where that cannot be done (no network, no `venv` module) each test prints one line
//! saying it was skipped and passes, unless `ATTITUDE_REQUIRE_PYMAVLINK=1` (set by `.ci/run`)
//! makes that a failure.

use crate::util::*;
use serde_json::Value;
use shared::frames::{quat_flu_enu_to_frd_ned, quat_frd_ned_to_flu_enu, rpy_from_quat};
use shared::{Attitude, Health, ProcessRole};
use std::fs::{self, File};
use std::io::{BufRead, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

/// Set to `1` to fail, rather than skip, when pymavlink cannot be set up.
const REQUIRE_PYMAVLINK: &str = "ATTITUDE_REQUIRE_PYMAVLINK";
pub(crate) const WATCHDOG: Duration = Duration::from_secs(180);

pub(crate) fn python_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python")
}

/// FNV-1a of the pinned versions: the environment's name changes when they do.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn step(what: &str, command: &mut Command) -> Result<(), String> {
    let out = command.output().map_err(|e| format!("{what}: {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    Err(format!("{what} failed ({}): {}", out.status, last.trim()))
}

fn set_up_venv() -> Result<PathBuf, String> {
    let requirements = python_dir().join("requirements-mavlink.txt");
    let pinned = fs::read(&requirements).map_err(|e| format!("{}: {e}", requirements.display()))?;
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let venv = tmp.join(format!("pymavlink-{:016x}", fnv1a(&pinned)));
    let python = venv.join("bin/python");
    let ready = venv.join("ready");
    fs::create_dir_all(tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    let lock = File::create(venv.with_extension("lock")).map_err(|e| e.to_string())?;
    lock.lock()
        .map_err(|e| format!("cannot lock {}: {e}", venv.display()))?;
    if ready.exists() {
        return Ok(python);
    }
    if venv.exists() {
        fs::remove_dir_all(&venv).map_err(|e| format!("{}: {e}", venv.display()))?;
    }
    step(
        "python3 -m venv",
        Command::new("python3").arg("-m").arg("venv").arg(&venv),
    )?;
    step(
        "pip install",
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args(["--no-input", "--retries", "1", "--timeout", "20", "-r"])
            .arg(&requirements),
    )?;
    step(
        "import pymavlink",
        Command::new(&python).args(["-c", "from pymavlink.dialects.v20 import common"]),
    )?;
    fs::write(&ready, &pinned).map_err(|e| format!("{}: {e}", ready.display()))?;
    Ok(python)
}

/// pymavlink's interpreter, or `None` after one line saying `test` is skipped.
pub(crate) fn pymavlink_or_skip(test: &str) -> Option<&'static Path> {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match PYTHON.get_or_init(set_up_venv) {
        Ok(python) => Some(python),
        Err(why) if std::env::var(REQUIRE_PYMAVLINK).as_deref() == Ok("1") => {
            panic!("{REQUIRE_PYMAVLINK}=1 but pymavlink is unavailable: {why}")
        }
        Err(why) => {
            let _ = writeln!(
                std::io::stderr(),
                "SKIPPED {test}: pymavlink is unavailable ({why})"
            );
            None
        }
    }
}

/// Starts the pymavlink ground station (`--udp` or `--tcp`) writing to `out`; gives its port.
fn listen(python: &Path, transport: &str, out: &Path) -> (Child, u16) {
    let mut child = Command::new(python)
        .arg(python_dir().join("mavlink_listen.py"))
        .args([transport, "--out"])
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the pymavlink listener");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("the listener's port");
    let port = line
        .trim()
        .strip_prefix("PORT ")
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("the listener said {line:?}"));
    (child, port)
}

fn heard(listener: Child, out: &Path) -> Value {
    let status = wait_output(listener, WATCHDOG).status;
    assert!(status.success(), "the pymavlink listener failed: {status}");
    serde_json::from_str(&fs::read_to_string(out).expect("the listener's JSON")).unwrap()
}

pub(crate) fn of_type<'a>(heard: &'a Value, kind: &str) -> Vec<&'a Value> {
    heard["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["mavpackettype"] == kind)
        .collect()
}

pub(crate) fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// The MAVLink output's last health report in a recording.
fn mavlink_health(health: &[Health]) -> Health {
    *health
        .iter()
        .rev()
        .find(|h| h.role == ProcessRole::Mavlink as u32 && h.final_report == 1)
        .expect("the MAVLink output's final report in /diagnostics")
}

/// A free UDP port on loopback (for a `udpin:` the test starts).
pub(crate) fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

#[test]
fn a_pymavlink_listener_gets_every_attitude_of_a_1_khz_pipeline_sent_in_full() {
    let test = "a_pymavlink_listener_gets_every_attitude_of_a_1_khz_pipeline_sent_in_full";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN a ground station listening on TCP (which loses nothing on the way)
    let sb = Sandbox::new("mavlinkfull");
    let out = sb.path("heard.json");
    let (listener, port) = listen(python, "--tcp", &out);
    // WHEN a 1 kHz pipeline sends every attitude to it
    let url = format!("tcpout:127.0.0.1:{port}");
    let mut args = synthetic_run("4");
    args.extend(["--mavlink", &url, "--mavlink-rate", "full"]);
    let (_, rec) = sb.run_recording(&args, "s.mcap", WATCHDOG);
    let heard = heard(listener, &out);

    // THEN it decoded every ATTITUDE_QUATERNION (no bad CRC), one per recorded attitude, and
    // each is the recorded attitude in FRD/NED to float32 precision, sample for sample
    assert_eq!(heard["bad_data"], 0, "frames pymavlink could not decode");
    let quaternions = of_type(&heard, "ATTITUDE_QUATERNION");
    assert_eq!(rec.attitudes.len(), 4000);
    assert_eq!(quaternions.len(), rec.attitudes.len());
    let gyro_of = |a: &Attitude| {
        rec.samples
            .iter()
            .find(|s| s.seq == a.seq)
            .map(|s| s.gyro_radps)
            .expect("the attitude's sample")
    };
    for (m, a) in quaternions.iter().zip(&rec.attitudes) {
        assert_eq!(num(&m["time_boot_ms"]) as u64, a.t_device_ns / 1_000_000);
        let got = [num(&m["q1"]), num(&m["q2"]), num(&m["q3"]), num(&m["q4"])];
        let want = quat_flu_enu_to_frd_ned(a.q).map(|x| f64::from(x as f32));
        assert_eq!(got, want, "seq {}", a.seq);
        let back = quat_frd_ned_to_flu_enu(got);
        for (b, q) in back.iter().zip(a.q) {
            assert!((b - q).abs() < 2e-7, "seq {}: {back:?} vs {:?}", a.seq, a.q);
        }
        // The rates the gyro measured, in FRD.
        let g = gyro_of(a);
        assert_eq!(num(&m["rollspeed"]), f64::from(g[0] as f32));
        assert_eq!(num(&m["pitchspeed"]), f64::from(-g[1] as f32));
        assert_eq!(num(&m["yawspeed"]), f64::from(-g[2] as f32));
    }
    assert_eq!(of_type(&heard, "ATTITUDE").len(), quaternions.len());

    // AND a HEARTBEAT came every second, from an onboard controller
    let beats = of_type(&heard, "HEARTBEAT");
    assert!(beats.len() >= 4, "{} heartbeats", beats.len());
    for pair in beats.windows(2) {
        let dt = num(&pair[1]["t"]) - num(&pair[0]["t"]);
        assert!((0.5..1.5).contains(&dt), "heartbeats {dt} s apart");
    }
    let b = beats[0];
    assert_eq!(
        (b["type"].as_u64(), b["autopilot"].as_u64()),
        (Some(18), Some(8))
    );
    assert_eq!(
        (b["sysid"].as_u64(), b["compid"].as_u64()),
        (Some(1), Some(191))
    );

    // AND /diagnostics says the same: all sent, none dropped
    let h = mavlink_health(&rec.health);
    assert_eq!((h.samples_in, h.samples_out, h.overruns), (4000, 4000, 0));
    assert!(h.latency_p50_ns > 0);
}

#[test]
fn at_the_default_rate_a_1_khz_pipeline_sends_50_attitudes_a_second() {
    let test = "at_the_default_rate_a_1_khz_pipeline_sends_50_attitudes_a_second";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    let sb = Sandbox::new("mavlink50hz");
    let out = sb.path("heard.json");
    let (listener, port) = listen(python, "--udp", &out);
    let url = format!("udpout:127.0.0.1:{port}");
    let mut args = synthetic_run("4");
    args.extend(["--mavlink", &url]);
    let (_, rec) = sb.run_recording(&args, "s.mcap", WATCHDOG);
    let heard = heard(listener, &out);

    let quaternions = of_type(&heard, "ATTITUDE_QUATERNION");
    assert_eq!(heard["bad_data"], 0);
    // Every 20th attitude by device time: exactly 50 Hz there …
    assert_eq!(quaternions.len(), rec.attitudes.len() / 20);
    for pair in quaternions.windows(2) {
        assert_eq!(
            num(&pair[1]["time_boot_ms"]) - num(&pair[0]["time_boot_ms"]),
            20.0
        );
    }
    // … and 50 Hz ± 2 % as they arrive (the median interval, robust to a scheduling hiccup).
    let mut gaps: Vec<f64> = quaternions
        .windows(2)
        .map(|p| num(&p[1]["t"]) - num(&p[0]["t"]))
        .collect();
    gaps.sort_by(f64::total_cmp);
    let rate = 1.0 / gaps[gaps.len() / 2];
    assert!((rate - 50.0).abs() <= 1.0, "{rate} Hz");
    // ATTITUDE carries the same attitude as Euler angles.
    let euler = of_type(&heard, "ATTITUDE");
    assert_eq!(euler.len(), quaternions.len());
    for (e, q) in euler.iter().zip(&quaternions) {
        let rpy = rpy_from_quat([num(&q["q1"]), num(&q["q2"]), num(&q["q3"]), num(&q["q4"])]);
        for (angle, want) in ["roll", "pitch", "yaw"].iter().zip(rpy) {
            assert!((num(&e[*angle]) - want).abs() < 1e-5, "{angle}");
        }
    }
}

/// Writes a CSV of `n` samples at 200 Hz with a constant specific force (body FLU) and no
/// rotation: an IMU held still at one attitude.
pub(crate) fn still_imu_csv(path: &Path, acc_flu: [f64; 3], n: usize) {
    let mut text = String::from("t_ns,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n");
    for i in 0..n {
        let t = 1_000_000_000 + i as u64 * 5_000_000;
        text.push_str(&format!(
            "{t},{},{},{},0,0,0\n",
            acc_flu[0], acc_flu[1], acc_flu[2]
        ));
    }
    fs::write(path, text).unwrap();
}

/// Starts `attitude run` reading `--source mavlink:udpin:…` (and more `extra` options), then
/// pymavlink as the flight controller streaming `csv` into it (dropping row `drop`), and stops
/// the pipeline when the flight controller is done. Gives what it sent and the recording.
fn fly(
    sb: &Sandbox,
    python: &Path,
    csv: &Path,
    drop: i64,
    extra: &[&str],
) -> (Value, recording::Recording) {
    let port = free_udp_port();
    let source = format!("mavlink:udpin:127.0.0.1:{port}");
    let mut args = vec![
        "run",
        "--source",
        &source,
        "--rate",
        "200",
        "--duration",
        "120",
    ];
    args.extend(["-o", "s.mcap"]);
    args.extend(extra);
    let run = sb
        .command(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn attitude run");
    let sent_path = sb.path("sent.json");
    let fc = Command::new(python)
        .arg(python_dir().join("mavlink_fc.py"))
        .args(["--to", &port.to_string(), "--rate", "200"])
        .arg("--csv")
        .arg(csv)
        .arg("--out")
        .arg(&sent_path)
        .args(["--drop", &drop.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the pymavlink flight controller");
    let fc_out = wait_output(fc, WATCHDOG);
    signal(&run, SIGTERM);
    let run_out = wait_output(run, WATCHDOG);
    assert!(
        fc_out.status.success(),
        "the pymavlink flight controller failed: {}",
        String::from_utf8_lossy(&fc_out.stderr)
    );
    assert_success(&run_out);
    let sent = serde_json::from_str(&fs::read_to_string(&sent_path).unwrap()).unwrap();
    (sent, sb.read_recording("s.mcap"))
}

#[test]
fn pymavlink_posing_as_a_flight_controller_feeds_the_pipeline_its_imu() {
    let test = "pymavlink_posing_as_a_flight_controller_feeds_the_pipeline_its_imu";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN a recording at 200 Hz, streamed as HIGHRES_IMU with message 150 lost on the way
    let sb = Sandbox::new("mavlinkin");
    let csv = sb.path("rec.csv");
    let synth = sb.run(
        &[
            "synth",
            "--profile",
            "paper-sim2",
            "--rate",
            "200",
            "--duration",
            "3",
            "-o",
            "rec.csv",
        ],
        WATCHDOG,
    );
    assert_success(&synth);
    let (sent, rec) = fly(&sb, python, &csv, 150, &[]);

    // THEN the reader asked for 200 Hz and said who it is
    let commands = sent["commands"].as_array().unwrap();
    let set = commands
        .iter()
        .find(|c| c["command"] == 511)
        .expect("MAV_CMD_SET_MESSAGE_INTERVAL");
    assert_eq!((num(&set["param1"]), num(&set["param2"])), (105.0, 5000.0));
    assert_eq!(
        (
            set["target_system"].as_u64(),
            set["target_component"].as_u64()
        ),
        (Some(1), Some(1))
    );
    assert!(
        commands.iter().any(|c| c["command"] == 510),
        "GET_MESSAGE_INTERVAL"
    );
    assert!(sent["heard_from"]
        .as_array()
        .unwrap()
        .iter()
        .any(|h| h[0] == 1 && h[1] == 191 && h[2] == "HEARTBEAT"));

    // AND every sample sent was recorded, converted from FRD to FLU, device time from time_usec
    let sent = sent["sent"].as_array().unwrap();
    assert_eq!(sent.len(), 599);
    assert_eq!(rec.samples.len(), sent.len());
    for (s, m) in rec.samples.iter().zip(sent) {
        let acc: Vec<f64> = m["acc"].as_array().unwrap().iter().map(num).collect();
        let gyr: Vec<f64> = m["gyr"].as_array().unwrap().iter().map(num).collect();
        assert_eq!(s.t_device_ns, m["time_usec"].as_u64().unwrap() * 1000);
        assert_eq!(s.acc_mps2, [acc[0], -acc[1], -acc[2]], "row {}", m["row"]);
        assert_eq!(s.gyro_radps, [gyr[0], -gyr[1], -gyr[2]], "row {}", m["row"]);
    }
    // AND the lost message is one counted gap of one sample
    let jumps: Vec<(usize, u64)> = rec
        .samples
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[1].seq != w[0].seq + 1)
        .map(|(i, w)| (i + 1, w[1].seq - w[0].seq))
        .collect();
    assert_eq!(jumps, [(150, 2)]);
    let reader = rec
        .health
        .iter()
        .rev()
        .find(|h| h.role == ProcessRole::ImuReader as u32 && h.final_report == 1)
        .expect("the reader's final report");
    assert_eq!((reader.gaps, reader.lost_samples), (1, 1));
    assert_eq!(reader.checksum_errors, 0);
}

/// Holds the IMU still at the attitude whose specific force (body FLU) is `acc_flu`, through
/// the MAVLink input and the MAVLink output: MAVLink's roll, pitch and yaw, degrees, as the
/// ground station last heard them.
fn round_trip(test: &str, acc_flu: [f64; 3]) -> Option<[f64; 3]> {
    let python = pymavlink_or_skip(test)?;
    let sb = Sandbox::new(test);
    let csv = sb.path("still.csv");
    still_imu_csv(&csv, acc_flu, 300);
    let out = sb.path("heard.json");
    let (listener, port) = listen(python, "--udp", &out);
    let url = format!("udpout:127.0.0.1:{port}");
    let (_, rec) = fly(
        &sb,
        python,
        &csv,
        -1,
        &["--mavlink", &url, "--mavlink-rate", "full"],
    );
    let heard = heard(listener, &out);
    assert_eq!(rec.samples.len(), 300);
    let last = of_type(&heard, "ATTITUDE")
        .last()
        .copied()
        .expect("ATTITUDE");
    Some(["roll", "pitch", "yaw"].map(|a| num(&last[a]).to_degrees()))
}

#[test]
fn an_imu_held_nose_up_30_degrees_reads_mavlink_pitch_plus_30_facing_east_yaw_plus_90() {
    // Nose up 30°: in FRD the specific force is g·(sin 30°, 0, −cos 30°), in FLU (sin, 0, cos).
    let g = 9.80665;
    let th = 30f64.to_radians();
    let Some(rpy) = round_trip("mavlinknoseup", [g * th.sin(), 0.0, g * th.cos()]) else {
        return;
    };
    // The filter starts facing east (the pipeline's yaw 0): MAVLink yaw +90°.
    for (got, want) in rpy.iter().zip([0.0, 30.0, 90.0]) {
        assert!((got - want).abs() < 0.5, "{rpy:?}");
    }
}

#[test]
fn an_imu_held_right_side_down_20_degrees_reads_mavlink_roll_plus_20() {
    // Right side down 20°: the left axis (FLU y) points up by sin 20°.
    let g = 9.80665;
    let r = 20f64.to_radians();
    let Some(rpy) = round_trip("mavlinkrightdown", [0.0, g * r.sin(), g * r.cos()]) else {
        return;
    };
    for (got, want) in rpy.iter().zip([20.0, 0.0, 90.0]) {
        assert!((got - want).abs() < 0.5, "{rpy:?}");
    }
}
