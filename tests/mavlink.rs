//! MAVLink out and in, against an independent peer: pymavlink, as a ground station that listens
//! to `--mavlink` and as a flight controller that streams `HIGHRES_IMU` into
//! `--source mavlink:…`.
//!
//! pymavlink is set up as `tests/pymavlink.rs` says.

use crate::pymavlink::*;
use crate::util::*;
use serde_json::Value;
use shared::frames::{quat_flu_enu_to_frd_ned, quat_frd_ned_to_flu_enu, rpy_from_quat};
use shared::{Attitude, ProcessRole};
use std::fs;
use std::path::Path;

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
    let heard = finished(listener, &out);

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
    let h = final_health(&rec.health, ProcessRole::Mavlink);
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
    let heard = finished(listener, &out);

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
    let run = start_reader_run(sb, port, extra);
    let sent_path = sb.path("sent.json");
    let drop = drop.to_string();
    let fc = start_autopilot(python, port, csv, &sent_path, &["--drop", &drop]);
    let fc_out = wait_output(fc, WATCHDOG);
    signal(&run, SIGTERM);
    let run_out = wait_output(run, WATCHDOG);
    assert!(
        fc_out.status.success(),
        "the pymavlink flight controller failed: {}",
        String::from_utf8_lossy(&fc_out.stderr)
    );
    assert_success(&run_out);
    (read_json(&sent_path), sb.read_recording("s.mcap"))
}

#[test]
fn pymavlink_posing_as_a_flight_controller_feeds_the_pipeline_its_imu() {
    let test = "pymavlink_posing_as_a_flight_controller_feeds_the_pipeline_its_imu";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN a recording at 200 Hz, streamed as HIGHRES_IMU with message 150 lost on the way
    let sb = Sandbox::new("mavlinkin");
    synth_csv(&sb, "paper-sim2", "3");
    let (sent, rec) = fly(&sb, python, &sb.path("rec.csv"), 150, &[]);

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
    assert!(heard_our_heartbeat(&sent));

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
    let reader = final_health(&rec.health, ProcessRole::ImuReader);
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
    let heard = finished(listener, &out);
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
