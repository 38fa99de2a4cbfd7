//! The MAVLink output in the flight controller's time, against pymavlink playing an autopilot
//! whose clock is 123.456 s ahead of the host's and runs 50 ppm fast (set up as
//! `tests/pymavlink.rs` says): `TIMESYNC` both ways, `ODOMETRY.time_usec` and
//! `ATTITUDE_QUATERNION.time_boot_ms` on the autopilot's clock (ArduPilot) or on the host's for
//! PX4 to map itself, `SYSTEM_TIME`, and a reboot of the autopilot.

use crate::pymavlink::*;
use crate::util::*;
use serde_json::Value;
use shared::frames::quat_flu_enu_to_frd_ned;
use shared::{ClockSyncReport, Health, ProcessRole};
use std::collections::HashMap;
use std::path::Path;
use test_support::python::wait_port;

/// The autopilot's clock as `mavlink_timesync_fc.py` runs it, at host time `h_ns`.
struct ApClock {
    h0_ns: f64,
    offset_ns: f64,
    drift: f64,
    reboot_ns: Option<f64>,
}

impl ApClock {
    fn of(heard: &Value) -> Self {
        Self {
            h0_ns: num(&heard["h0_ns"]),
            offset_ns: num(&heard["offset_ns"]),
            drift: num(&heard["drift_ppm"]) * 1e-6,
            reboot_ns: heard["reboot_ns"].as_f64(),
        }
    }

    fn at(&self, h_ns: u64) -> f64 {
        let h = h_ns as f64;
        match self.reboot_ns {
            Some(r) if h >= r => ((h - r) * (1.0 + self.drift)).trunc() + 1e6,
            _ => h + self.offset_ns + ((h - self.h0_ns) * self.drift).trunc(),
        }
    }
}

/// What one run gave: the autopilot's JSON, the recording, the output's final report, and
/// the `mavlink` row's clock in `attitude status --json` once it showed it converged.
struct Flight {
    heard: Value,
    rec: recording::Recording,
    health: Health,
    status_clock: Value,
}

/// `attitude run` (synthetic IMU at 200 Hz for `seconds`, every attitude as ATTITUDE_QUATERNION,
/// ATTITUDE and ODOMETRY) to the pymavlink autopilot started with `fc_args`.
fn fly(test: &str, python: &Path, seconds: u32, fc_args: &[&str]) -> Flight {
    let sb = Sandbox::new(test);
    let out = sb.path("heard.json");
    let mut args = vec![s("--out"), out.display().to_string()];
    args.extend([s("--duration"), s(seconds + 5)]);
    args.extend(fc_args.iter().map(s));
    let mut fc = start_script(python, "mavlink_timesync_fc.py", &args);
    let port = wait_port(&mut fc);
    let url = format!("udpout:127.0.0.1:{port}");
    let duration = seconds.to_string();
    let args = [
        "run",
        "--rate",
        "200",
        "--duration",
        &duration,
        "--mavlink",
        &url,
        "--mavlink-rate",
        "full",
        "--mavlink-odometry",
        "-o",
        "s.mcap",
    ];
    let run = sb.spawn(&args);
    let status = crate::status::wait_for_status(&sb, WATCHDOG, |s| {
        s["processes"]
            .as_array()
            .and_then(|p| p.iter().find(|p| p["name"] == "mavlink"))
            .is_some_and(|m| m["clock"]["converged"] == true)
    });
    let status_clock = crate::status::row(&status, "mavlink")["clock"].clone();
    assert_success(&wait_output(run, WATCHDOG));
    let rec = sb.read_recording("s.mcap");
    let heard = finished(fc, &out);
    let health = final_health(&rec.health, ProcessRole::Mavlink);
    Flight {
        heard,
        rec,
        health,
        status_clock,
    }
}

/// The f32 bits of an attitude's quaternion as MAVLink sends it (FRD/NED, scalar first).
fn key(q: [f64; 4]) -> [u32; 4] {
    q.map(|x| (x as f32).to_bits())
}

/// Each heard ODOMETRY with the measurement time (host) of its sample, found by its
/// quaternion (which is the attitude's to the bit; an attitude seen twice is left out).
fn odometry_with_sample_time(f: &Flight) -> Vec<(&Value, u64)> {
    let measured: HashMap<u64, u64> = f
        .rec
        .samples
        .iter()
        .map(|s| (s.seq, s.t_host_measured_ns))
        .collect();
    let mut by_q: HashMap<[u32; 4], Option<u64>> = HashMap::new();
    for a in &f.rec.attitudes {
        let k = key(quat_flu_enu_to_frd_ned(a.q));
        by_q.entry(k)
            .and_modify(|seq| *seq = None)
            .or_insert(Some(a.seq));
    }
    f.heard["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "ODOMETRY")
        .filter_map(|m| {
            let q: Vec<f64> = m["q"].as_array()?.iter().map(num).collect();
            let seq = (*by_q.get(&key([q[0], q[1], q[2], q[3]]))?)?;
            let t = *measured.get(&seq)?;
            (t != 0).then_some((m, t))
        })
        .collect()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

#[test]
fn odometry_is_stamped_in_an_ardupilot_clock_offset_123_s_and_50_ppm_fast_within_1_ms() {
    let test = "odometry_is_stamped_in_an_ardupilot_clock_offset_123_s_and_50_ppm_fast_within_1_ms";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN an ArduPilot whose clock is 123.456 s ahead and 50 ppm fast
    // WHEN a pipeline sends it ODOMETRY for 9 s
    let f = fly("mavts_ardupilot", python, 9, &["--autopilot", "ardupilot"]);
    let clock = ApClock::of(&f.heard);
    let odometry = odometry_with_sample_time(&f);
    assert!(odometry.len() > 1000, "{} ODOMETRY matched", odometry.len());

    // THEN from 5 s after the first one on, every ODOMETRY.time_usec is the autopilot's time of
    // its sample's measurement within 1 ms
    let first_ns = num(&odometry[0].0["t_ns"]);
    let errors_us: Vec<f64> = odometry
        .iter()
        .filter(|(m, _)| num(&m["t_ns"]) >= first_ns + 5e9)
        .map(|(m, t)| num(&m["time_usec"]) - clock.at(*t) / 1e3)
        .collect();
    assert!(errors_us.len() > 500, "{} late ODOMETRY", errors_us.len());
    let worst = errors_us.iter().fold(0f64, |w, e| w.max(e.abs()));
    let p50 = percentile(
        &mut errors_us.iter().map(|e| e.abs()).collect::<Vec<_>>(),
        0.5,
    );
    eprintln!("ODOMETRY.time_usec vs the autopilot's time of measurement: |error| p50 {p50:.0} µs, max {worst:.0} µs");
    assert!(worst <= 1000.0, "worst {worst} µs (p50 {p50} µs)");

    // AND ATTITUDE_QUATERNION.time_boot_ms too (1 ms more for its truncation to ms)
    let late_quaternions: Vec<&Value> = f.heard["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "ATTITUDE_QUATERNION" && num(&m["t_ns"]) >= first_ns + 5e9)
        .collect();
    assert!(!late_quaternions.is_empty());
    for m in late_quaternions {
        // Sent right after its ODOMETRY's sample was measured: within the pipeline's latency
        // (well under 100 ms) of the autopilot's time at arrival.
        let arrival_ap_ms = clock.at(num(&m["t_ns"]) as u64) / 1e6;
        let dt = arrival_ap_ms - num(&m["time_boot_ms"]);
        assert!((0.0..100.0).contains(&dt), "{dt} ms");
    }

    // AND the exchanges went both ways: ours were answered, the autopilot's were answered
    // with our time (the host's CLOCK_MONOTONIC, between its request and the reply)
    let exchanges = f.heard["exchanges"].as_array().unwrap();
    assert!(
        exchanges.len() >= 5,
        "{} of its requests answered",
        exchanges.len()
    );
    for e in exchanges {
        // pymavlink's dialect has no target fields; where it has, the reply names it.
        if !e["target"][0].is_null() {
            assert_eq!(e["target"], serde_json::json!([1, 1]));
        }
        let (sent, tc1, received) = (num(&e["sent"]), num(&e["tc1"]), num(&e["received"]));
        // Our time, brought onto its clock, lies within its round trip (1 ms of slack for
        // the float arithmetic and the drift's rounding).
        let ours_on_its_clock = clock.at(tc1 as u64);
        assert!(
            ours_on_its_clock >= sent - 1e6 && ours_on_its_clock <= received + 1e6,
            "{sent} {ours_on_its_clock} {received}"
        );
    }
    assert!(num(&f.heard["answered"]) >= 5.0, "our requests answered");

    // AND SYSTEM_TIME came with the host's Unix time and time since boot
    let system_times: Vec<&Value> = f.heard["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "SYSTEM_TIME")
        .collect();
    assert!(
        system_times.len() >= 5,
        "{} SYSTEM_TIME",
        system_times.len()
    );
    for m in &system_times {
        assert!(num(&m["time_unix_usec"]) > 1.577e15);
        let late_ms = num(&m["t_ns"]) / 1e6 - num(&m["time_boot_ms"]);
        assert!((0.0..100.0).contains(&late_ms), "{late_ms} ms");
    }

    // AND /diagnostics says so: synchronised, the offset and skew, what went before it
    let h = f.health;
    assert_eq!(h.clock_sync, ClockSyncReport::CONVERGED);
    let want_offset = clock.at(h.t_host_ns) - h.t_host_ns as f64;
    assert!(
        (h.clock_offset_ns as f64 - want_offset).abs() < 1e6,
        "{} vs {want_offset}",
        h.clock_offset_ns
    );
    assert!(
        h.clock_unsynced_out > 0,
        "the first messages are stamped before the sync"
    );
    assert!(h.clock_unsynced_out < 300, "{}", h.clock_unsynced_out);
    assert_eq!(h.clock_restarts, 0);
    // AND `status` showed it while running: the offset, a skew, half the round trips
    let c = &f.status_clock;
    let offset_s = c["offset_s"].as_f64().expect("offset");
    assert!((offset_s - 123.456).abs() < 0.01, "{c:#}");
    assert!(
        c["skew_ppm"].as_f64().expect("skew").abs() < 1000.0,
        "{c:#}"
    );
    assert!(c["jitter_p99_us"].as_f64().expect("jitter") > 0.0, "{c:#}");
}

#[test]
fn px4_gets_the_hosts_time_and_maps_it_through_its_own_timesync_within_1_ms() {
    let test = "px4_gets_the_hosts_time_and_maps_it_through_its_own_timesync_within_1_ms";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN a PX4 (as its HEARTBEAT says) with the same clock
    let f = fly(
        "mavts_px4",
        python,
        7,
        &["--autopilot", "px4", "--request-period", "0.1"],
    );
    let clock = ApClock::of(&f.heard);
    // THEN ODOMETRY.time_usec is the sample's measurement time on the host's clock, exactly …
    let odometry = odometry_with_sample_time(&f);
    assert!(odometry.len() > 500, "{}", odometry.len());
    let first_ns = num(&odometry[0].0["t_ns"]);
    let late: Vec<&(&Value, u64)> = odometry
        .iter()
        .filter(|(m, _)| num(&m["t_ns"]) >= first_ns + 2e9)
        .collect();
    for (m, t) in &late {
        assert_eq!(num(&m["time_usec"]) as u64, t / 1000);
    }
    // … which PX4 maps onto its clock through its own TIMESYNC with us (the offset of its
    // shortest round trip, as PX4's filter would settle on), within 1 ms of its time of the
    // measurement
    let exchanges = f.heard["exchanges"].as_array().unwrap();
    let best = exchanges
        .iter()
        .min_by(|a, b| {
            let rtt = |e: &Value| num(&e["received"]) - num(&e["sent"]);
            rtt(a).total_cmp(&rtt(b))
        })
        .expect("PX4's requests answered");
    let px4_offset_ns = (num(&best["sent"]) + num(&best["received"])) / 2.0 - num(&best["tc1"]);
    let worst_us = late.iter().fold(0f64, |w, (m, t)| {
        let px4_stamp_ns = num(&m["time_usec"]) * 1e3 + px4_offset_ns;
        w.max((px4_stamp_ns - clock.at(*t)).abs() / 1e3)
    });
    eprintln!("PX4-mapped ODOMETRY time vs its time of measurement: max {worst_us:.0} µs");
    assert!(worst_us <= 1000.0, "{worst_us} µs");
    // AND nothing went out unsynced after the autopilot was heard (host time needs no sync)
    assert!(
        f.health.clock_unsynced_out < 300,
        "{}",
        f.health.clock_unsynced_out
    );
}

#[test]
fn an_autopilot_that_reboots_is_synchronised_again_on_its_new_clock() {
    let test = "an_autopilot_that_reboots_is_synchronised_again_on_its_new_clock";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN an ArduPilot that reboots 4 s after it starts (its clock from 0 again)
    let f = fly(
        "mavts_reboot",
        python,
        10,
        &["--autopilot", "ardupilot", "--reboot-at", "4"],
    );
    let clock = ApClock::of(&f.heard);
    let reboot_ns = clock.reboot_ns.expect("a reboot");
    // THEN 3 s after the reboot ODOMETRY is on the new clock within 1 ms
    let odometry = odometry_with_sample_time(&f);
    let late: Vec<f64> = odometry
        .iter()
        .filter(|(m, _)| num(&m["t_ns"]) >= reboot_ns + 3e9)
        .map(|(m, t)| (num(&m["time_usec"]) - clock.at(*t) / 1e3).abs())
        .collect();
    assert!(late.len() > 300, "{}", late.len());
    let worst = late.iter().fold(0f64, |w, e| w.max(*e));
    assert!(worst <= 1000.0, "{worst} µs");
    // AND the restart was counted
    assert!(f.health.clock_restarts >= 1, "{:?}", f.health);
    assert_eq!(f.health.clock_sync, ClockSyncReport::CONVERGED);
}
