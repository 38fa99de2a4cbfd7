//! The MAVLink link in a hostile world, against pymavlink playing the autopilot, a stranger on
//! the network and two ground stations (set up as `tests/pymavlink.rs` says): a stranger's IMU
//! is not taken for the autopilot's, a stranger's datagrams (garbage or valid) never take the
//! attitude stream away from the ground station, and an autopilot that reboots is a new session
//! the filter starts over from.

use crate::pymavlink::*;
use crate::status::{row, status_json};
use crate::util::*;
use serde_json::Value;
use shared::frames::inclination_between;
use shared::{AttitudeStatus, ProcessRole};
use std::fs;
use std::time::Duration;

#[test]
fn a_stranger_s_imu_heard_first_is_ignored_named_once_and_shown_in_status() {
    let test = "a_stranger_s_imu_heard_first_is_ignored_named_once_and_shown_in_status";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    let sb = Sandbox::new("mavstranger");
    synth_csv(&sb, "paper-sim2", "3");
    let port = free_udp_port();
    let run = start_reader_run(&sb, port, &[]);
    // GIVEN a stranger (system 77, claiming to be a PX4 autopilot) streaming HIGHRES_IMU,
    // HEARTBEAT and garbage into the reader's port a second before the autopilot speaks
    let (stranger, stranger_out) = start_sender(
        python,
        Sender::Stranger,
        &sb,
        port,
        "stranger.json",
        &[s("--imu"), s("--garbage"), s("--duration"), s(7)],
    );
    std::thread::sleep(Duration::from_secs(1));
    let sent_path = sb.path("sent.json");
    let fc = start_autopilot(python, port, &sb.path("rec.csv"), &sent_path, &[]);
    // WHILE the autopilot streams, status shows the reader rejecting the stranger's messages
    std::thread::sleep(Duration::from_millis(2500));
    let status = status_json(&sb, &[]);
    let reader_row = row(&status, "imu-reader");
    assert!(
        reader_row["rejected"].as_u64().is_some_and(|n| n > 0),
        "{reader_row:#}"
    );
    let sent = finished(fc, &sent_path);
    let heard_by_stranger = finished(stranger, &stranger_out);
    let (run_out, rec) = stop_run(&sb, run);

    // THEN every sample recorded is the autopilot's, and every one it sent was recorded
    assert_recorded_as_sent(&rec.samples, &sent);
    // AND the stranger's IMU messages were counted, its name said once with the fix
    let reader = final_health(&rec.health, ProcessRole::ImuReader);
    let stranger_imu = num(&heard_by_stranger["sent"]) as u64;
    assert!(
        reader.rejected > 100 && reader.rejected <= stranger_imu,
        "rejected {} of {stranger_imu}",
        reader.rejected
    );
    eprintln!(
        "fault-matrix: stranger's IMU first: {} of {} autopilot samples recorded, {} stranger \
         messages rejected of {stranger_imu} sent",
        rec.samples.len(),
        sent["sent"].as_array().map_or(0, Vec::len),
        reader.rejected
    );
    let stderr = String::from_utf8_lossy(&run_out.stderr);
    let named = "HIGHRES_IMU from system 77 ignored; set system_id = 77 if that is the autopilot";
    assert_eq!(stderr.matches(named).count(), 1, "{stderr}");
    // AND our heartbeats and commands went to the autopilot, none to the stranger
    assert_eq!(heard_by_stranger["heard"].as_array().unwrap().len(), 0);
    assert!(heard_our_heartbeat(&sent));
}

/// Arrival times (CLOCK_MONOTONIC s) of the `ATTITUDE_QUATERNION`s a ground station got.
fn quaternion_times(heard: &Value) -> Vec<f64> {
    heard["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "ATTITUDE_QUATERNION")
        .map(|m| num(&m["t"]))
        .collect()
}

#[test]
fn garbage_and_a_stranger_never_take_the_attitude_stream_from_the_ground_station() {
    let test = "garbage_and_a_stranger_never_take_the_attitude_stream_from_the_ground_station";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    let sb = Sandbox::new("mavhijack");
    let port = free_udp_port();
    let url = format!("udpin:127.0.0.1:{port}");
    let mut args = synthetic_run("9");
    args.extend(["--mavlink", &url, "-o", "s.mcap"]);
    let run = sb.spawn(&args);
    std::thread::sleep(Duration::from_secs(1));
    let gcs = |name: &str, speak: u32, duration: u32| {
        start_sender(
            python,
            Sender::GroundStation,
            &sb,
            port,
            name,
            &[s("--speak"), s(speak), s("--duration"), s(duration)],
        )
    };
    // GIVEN a ground station (system 255) that spoke first and keeps speaking for 4 s
    let (first, first_out) = gcs("first.json", 4, 9);
    std::thread::sleep(Duration::from_millis(1500));
    // WHEN a stranger sends garbage and valid MAVLink from system 77 at 50 Hz for 2 s
    let (stranger, stranger_out) = start_sender(
        python,
        Sender::Stranger,
        &sb,
        port,
        "stranger.json",
        &[s("--garbage"), s("--imu"), s("--duration"), s(2)],
    );
    let stranger = finished(stranger, &stranger_out);
    // AND THEN another ground station (system 255 too) speaks from another port, after the
    // first fell silent
    std::thread::sleep(Duration::from_millis(600));
    let (second, second_out) = gcs("second.json", 3, 3);
    let second = finished(second, &second_out);
    let first = finished(first, &first_out);
    let run_out = wait_output(run, WATCHDOG);
    assert_success(&run_out);

    // THEN the stranger got nothing
    assert_eq!(stranger["heard"].as_array().unwrap().len(), 0, "{stranger}");
    // AND the first ground station got the attitude at 50 Hz all through the attack
    let (attack_start, attack_end) = (num(&stranger["start"]), num(&stranger["end"]));
    let first_times = quaternion_times(&first);
    let during: Vec<f64> = first_times
        .iter()
        .copied()
        .filter(|t| (attack_start..attack_end).contains(t))
        .collect();
    let expected = 50.0 * (attack_end - attack_start);
    assert!(
        during.len() as f64 >= 0.9 * expected,
        "{} of {expected:.0} attitudes during the attack",
        during.len()
    );
    let longest_gap = during.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(
        longest_gap < 0.25,
        "a {longest_gap:.3} s gap during the attack"
    );
    eprintln!(
        "fault-matrix: udpin hijack: {} of {expected:.0} attitudes during the attack, longest \
         gap {longest_gap:.3} s, stranger got {}",
        during.len(),
        stranger["heard"].as_array().map_or(0, Vec::len)
    );
    // AND the second ground station took the stream over: it got it, the first no more
    let second_start = num(&second["start"]);
    let second_times = quaternion_times(&second);
    assert!(second_times.len() >= 40, "{} attitudes", second_times.len());
    assert!(
        first_times.iter().all(|&t| t < second_start + 0.2),
        "the first ground station still got attitudes after the second spoke"
    );
}

/// Column `name` of a CSV header, as an index.
fn column(header: &[&str], name: &str) -> usize {
    header
        .iter()
        .position(|c| *c == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn an_autopilot_that_reboots_3_s_in_is_a_new_session_and_the_estimate_is_within_1_degree_2_s_on() {
    let test = "an_autopilot_that_reboots_3_s_in_is_a_new_session";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN a pymavlink autopilot streaming a moving IMU as HIGHRES_IMU at 200 Hz, which reboots
    // 3 s in (silent 0.5 s, then from a new port, sequence and time_usec from 0 again)
    let sb = Sandbox::new("mavreboot");
    synth_csv(&sb, "paper-sim1", "8");
    let port = free_udp_port();
    let run = start_reader_run(&sb, port, &[]);
    let sent_path = sb.path("sent.json");
    let fc = start_autopilot(
        python,
        port,
        &sb.path("rec.csv"),
        &sent_path,
        &["--reboot-at", "3", "--boot-pause", "0.5"],
    );
    let sent = finished(fc, &sent_path);
    let (_, rec) = stop_run(&sb, run);
    let sent = sent["sent"].as_array().unwrap();
    let after_reboot: Vec<&Value> = sent.iter().filter(|m| m["boot"] == 1).collect();
    assert!(
        after_reboot.len() > 800,
        "{} rows after the reboot",
        after_reboot.len()
    );
    assert_eq!(rec.samples.len(), sent.len());

    // THEN the reader started a new session: seq from 0 again, once, at the first sample of
    // the new boot; reader and fuser count it
    let restarts: Vec<usize> = rec
        .samples
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[1].seq < w[0].seq)
        .map(|(i, _)| i + 1)
        .collect();
    assert_eq!(restarts, [sent.len() - after_reboot.len()]);
    assert_eq!(rec.samples[restarts[0]].seq, 0);
    assert_eq!(
        final_health(&rec.health, ProcessRole::ImuReader).reconnects,
        1
    );
    assert_eq!(final_health(&rec.health, ProcessRole::Fuser).reconnects, 1);
    let new_sessions = rec
        .attitudes
        .iter()
        .filter(|a| a.status.contains(AttitudeStatus::NEW_SESSION))
        .count();
    assert_eq!(new_sessions, 1);

    // AND the estimate keeps moving after it, never frozen, and 2 s after the reboot it is
    // within 1° of the truth (inclination), as it stays to the end
    let text = fs::read_to_string(sb.path("rec.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let q_at = ["q_w", "q_x", "q_y", "q_z"].map(|c| column(&header, c));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let second_session = &rec.attitudes[rec.attitudes.len() - after_reboot.len()..];
    let mut worst_after_2_s = 0.0f64;
    let mut roll_range = (f64::MAX, f64::MIN);
    for (a, m) in second_session.iter().zip(&after_reboot) {
        assert_eq!(a.t_device_ns, m["time_usec"].as_u64().unwrap() * 1000);
        assert!(
            !a.status.contains(AttitudeStatus::TIME_NOT_ADVANCING),
            "{a:?}"
        );
        roll_range = (
            roll_range.0.min(a.rpy_rad[0]),
            roll_range.1.max(a.rpy_rad[0]),
        );
        if a.t_device_ns >= 2_000_000_000 {
            let r = &rows[m["row"].as_u64().unwrap() as usize];
            let truth = q_at.map(|i| r[i]);
            worst_after_2_s = worst_after_2_s.max(inclination_between(a.q, truth).to_degrees());
        }
    }
    let moved_deg = (roll_range.1 - roll_range.0).to_degrees();
    assert!(
        moved_deg > 5.0,
        "roll moved {moved_deg:.2}° after the reboot"
    );
    // A new session starts the filter over (bias unknown again, its average warming up).
    assert!(
        worst_after_2_s < 1.0,
        "inclination error up to {worst_after_2_s:.3}° from 2 s after the reboot"
    );
    eprintln!(
        "fault-matrix: autopilot reboot: worst inclination error from 2 s after it \
         {worst_after_2_s:.3}°, roll moved {moved_deg:.1}° after it, {} samples in the new session",
        second_session.len()
    );
}
