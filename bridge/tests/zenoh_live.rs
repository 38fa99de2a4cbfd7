//! A pipeline at 1 kHz with a bridge: what a Zenoh subscriber receives is what the recording
//! holds, every attitude in `full` mode, the configured rate when limited.

use crate::util::*;
use recording::cdr;
use shared::Attitude;
use std::collections::BTreeMap;
use std::time::Duration;

fn bridge_section(vehicle: &str, endpoint: &str, rates: &str) -> String {
    format!(
        "[bridge]\nvehicle = \"{vehicle}\"\n[bridge.foxglove]\nenabled = false\n\
         [bridge.zenoh]\nmode = \"client\"\nconnect = [\"{endpoint}\"]\n[bridge.zenoh.rates]\n{rates}\n"
    )
}

fn by_seq(attitudes: &[Attitude]) -> BTreeMap<u64, Attitude> {
    attitudes.iter().map(|a| (a.seq, *a)).collect()
}

#[test]
fn a_zenoh_subscriber_receives_every_attitude_of_the_recording_in_full_mode() {
    let sb = Sandbox::new("zenohfull");
    let vehicle = "full1";
    let detail_key = format!("attitude/{vehicle}/attitude/detail");
    let quat_key = format!("attitude/{vehicle}/attitude");
    let sample_key = format!("attitude/{vehicle}/imu/sample");
    let imu_key = format!("attitude/{vehicle}/imu/data");
    let listener = Listener::new(&[
        detail_key.clone(),
        quat_key.clone(),
        sample_key.clone(),
        imu_key.clone(),
    ]);
    let config = format!(
        "[pipeline]\nprefix = \"{}\"\n{}",
        sb.prefix,
        bridge_section(
            vehicle,
            &listener.endpoint,
            "attitude = \"full\"\nimu = \"full\""
        )
    );
    sb.write("bridge.toml", &config);
    let out = sb.attitude(&run_args("bridge.toml", "3", "vehicle.mcap"));
    assert_success(&out);
    // What was in flight when the bridge stopped.
    std::thread::sleep(Duration::from_millis(500));

    let rec = sb.read_recording("vehicle.mcap");
    assert!(
        rec.attitudes.len() >= 2900,
        "{} attitudes recorded",
        rec.attitudes.len()
    );
    let details: Vec<Attitude> = listener
        .payloads(&detail_key)
        .iter()
        .map(|p| cdr::decode_attitude_detail(p).expect("an AttitudeDetail"))
        .collect();
    assert_eq!(
        details.len(),
        rec.attitudes.len(),
        "every attitude over Zenoh"
    );
    assert_eq!(
        details, rec.attitudes,
        "the same attitudes, bit for bit, in order"
    );

    // The standard ROS messages are stamped with the sample's measurement time on the host's
    // realtime clock (what a ROS 2 user's other topics use); device time stays in the
    // project's messages.
    let realtime_minus_monotonic = shared::time::realtime_minus_monotonic_ns();
    let measured: BTreeMap<u64, u64> = rec
        .samples
        .iter()
        .map(|s| (s.seq, s.t_host_measured_ns))
        .collect();
    let realtime_of = |seq: u64| {
        let m = measured[&seq];
        assert_ne!(m, 0, "sample {seq} has a measurement time");
        m.checked_add_signed(realtime_minus_monotonic).unwrap()
    };
    // Within 50 ms: the realtime clock may be slewed by NTP between the bridge and now.
    let near = |stamp: u64, want: u64| stamp.abs_diff(want) < 50_000_000;
    let quats = listener.payloads(&quat_key);
    assert_eq!(quats.len(), rec.attitudes.len());
    for (bytes, a) in quats.iter().zip(&rec.attitudes) {
        let q = cdr::decode_quaternion_stamped(bytes).expect("a QuaternionStamped");
        assert_eq!(
            [
                q.quaternion.w,
                q.quaternion.x,
                q.quaternion.y,
                q.quaternion.z
            ],
            a.q
        );
        let stamp = q.header.stamp.to_ns();
        assert!(near(stamp, realtime_of(a.seq)), "seq {}: {stamp}", a.seq);
        assert!(stamp > 1_577_836_800_000_000_000, "on the realtime clock");
    }
    let imu = listener.payloads(&imu_key);
    assert_eq!(imu.len(), rec.samples.len());
    for (bytes, s) in imu.iter().zip(&rec.samples) {
        let m = cdr::decode_imu(bytes).expect("an Imu");
        let stamp = m.header.stamp.to_ns();
        assert!(near(stamp, realtime_of(s.seq)), "seq {}: {stamp}", s.seq);
    }
    let samples: Vec<shared::ImuSample> = listener
        .payloads(&sample_key)
        .iter()
        .map(|p| cdr::decode_imu_sample(p).expect("an ImuSample"))
        .collect();
    assert_eq!(samples, rec.samples, "every sample too");
}

#[test]
fn a_rate_limited_bridge_sends_the_configured_rates_of_the_recordings_values() {
    let sb = Sandbox::new("zenohlimited");
    let vehicle = "lim1";
    let detail_key = format!("attitude/{vehicle}/attitude/detail");
    let sample_key = format!("attitude/{vehicle}/imu/sample");
    let diag_key = format!("attitude/{vehicle}/diagnostics");
    let listener = Listener::new(&[detail_key.clone(), sample_key.clone(), diag_key.clone()]);
    // The defaults: attitude 50 Hz, IMU 10 Hz, diagnostics 1 Hz.
    let config = format!(
        "[pipeline]\nprefix = \"{}\"\n{}",
        sb.prefix,
        bridge_section(vehicle, &listener.endpoint, "")
    );
    sb.write("bridge.toml", &config);
    let out = sb.attitude(&run_args("bridge.toml", "4", "vehicle.mcap"));
    assert_success(&out);
    std::thread::sleep(Duration::from_millis(500));

    let rec = sb.read_recording("vehicle.mcap");
    let recorded = by_seq(&rec.attitudes);
    let details: Vec<Attitude> = listener
        .payloads(&detail_key)
        .iter()
        .map(|p| cdr::decode_attitude_detail(p).expect("an AttitudeDetail"))
        .collect();
    for a in &details {
        assert_eq!(
            recorded.get(&a.seq),
            Some(a),
            "a sent attitude is the recorded one"
        );
    }
    let rate = |times: &[u64]| {
        let span_s = (times[times.len() - 1] - times[0]) as f64 * 1e-9;
        (times.len() - 1) as f64 / span_s
    };
    let att_times: Vec<u64> = details.iter().map(|a| a.t_device_ns).collect();
    assert!(att_times.len() > 150, "{} attitudes", att_times.len());
    let att_rate = rate(&att_times);
    assert!(
        (att_rate - 50.0).abs() <= 1.0,
        "attitude at {att_rate} Hz, not 50 ± 2%"
    );
    // From the first attitude to the last: the whole recording was covered.
    assert_eq!(details[0].seq, rec.attitudes[0].seq);
    let last_recorded = rec.attitudes[rec.attitudes.len() - 1].t_device_ns;
    assert!(last_recorded - att_times[att_times.len() - 1] < 20_000_000);

    let samples: Vec<shared::ImuSample> = listener
        .payloads(&sample_key)
        .iter()
        .map(|p| cdr::decode_imu_sample(p).expect("an ImuSample"))
        .collect();
    let recorded_samples: BTreeMap<u64, shared::ImuSample> =
        rec.samples.iter().map(|s| (s.seq, *s)).collect();
    for s in &samples {
        assert_eq!(recorded_samples.get(&s.seq), Some(s));
    }
    let imu_rate = rate(&samples.iter().map(|s| s.t_device_ns).collect::<Vec<_>>());
    assert!(
        (imu_rate - 10.0).abs() <= 0.2,
        "IMU at {imu_rate} Hz, not 10 ± 2%"
    );

    // Diagnostics: at most one report a second per process (the last ones always go).
    let health: Vec<shared::Health> = listener
        .payloads(&diag_key)
        .iter()
        .map(|p| cdr::decode_health(p).expect("a DiagnosticArray"))
        .collect();
    let mut per_process: BTreeMap<(u32, u32), Vec<&shared::Health>> = BTreeMap::new();
    for h in &health {
        per_process.entry((h.role, h.pid)).or_default().push(h);
    }
    assert!(
        per_process.len() >= 3,
        "reader, fuser, logger (and bridge) report: {per_process:?}"
    );
    for reports in per_process.values() {
        for pair in reports.windows(2) {
            if pair[1].final_report == 0 {
                let dt = pair[1].t_host_ns - pair[0].t_host_ns;
                assert!(dt >= 900_000_000, "two reports {dt} ns apart");
            }
        }
    }
}

#[test]
fn run_refuses_a_bad_bridge_value_with_exit_2_before_any_process_starts() {
    let sb = Sandbox::new("badbridge");
    let config = format!(
        "[pipeline]\nprefix = \"{}\"\n[bridge.zenoh.rates]\nattitude = \"fast\"\n",
        sb.prefix
    );
    sb.write("bad.toml", &config);
    let out = sb.attitude(&run_args("bad.toml", "1", "never.mcap"));
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("fast"), "{stderr}");
    assert!(!sb.path("never.mcap").exists(), "no process started");
}
