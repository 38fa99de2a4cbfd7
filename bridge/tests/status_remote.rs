//! `attitude status --remote` on loopback shows a remote pipeline's rate, gaps and latency.

use crate::util::*;
use std::time::Duration;

#[test]
fn remote_status_shows_the_vehicles_rate_gaps_and_latency_and_lists_the_vehicles() {
    let sb = Sandbox::new("statusremote");
    let endpoint = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let config = format!(
        "[pipeline]\nprefix = \"{}\"\n[bridge]\nvehicle = \"delta\"\n[bridge.foxglove]\nenabled = false\n\
         [bridge.zenoh]\nmode = \"peer\"\nlisten = [\"{endpoint}\"]\n",
        sb.prefix
    );
    sb.write("v.toml", &config);
    let run = sb.spawn_attitude(&run_args("v.toml", "8", "vehicle.mcap"));
    // Well into the run: the last second's rates are the steady ones.
    std::thread::sleep(Duration::from_millis(5500));
    let one = sb.attitude(&["status", "--remote", &endpoint, "--vehicle", "delta"]);
    let list = sb.attitude(&["status", "--remote", &endpoint]);
    let json = sb.attitude(&[
        "status",
        "--remote",
        &endpoint,
        "--vehicle",
        "delta",
        "--json",
    ]);
    let nobody = sb.attitude(&[
        "status",
        "--remote",
        &endpoint,
        "--vehicle",
        "nobody",
        "--timeout",
        "1",
    ]);
    assert_success(&wait_output(run, WATCHDOG));

    assert_success(&one);
    let text = String::from_utf8_lossy(&one.stdout);
    assert!(text.contains("vehicle      delta"), "{text}");
    for name in ["imu-reader", "fuser", "logger", "bridge"] {
        assert!(text.contains(name), "{name} missing in\n{text}");
    }
    assert!(text.contains("latency p50"), "{text}");
    assert!(text.contains("gaps"), "{text}");

    assert_success(&json);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).expect("JSON");
    let s = &v[0];
    let rate = s["attitude"]["rate_hz"].as_f64().unwrap();
    assert!((850.0..1150.0).contains(&rate), "attitude rate {rate}");
    assert_eq!(s["attitude"]["gaps"], 0);
    let fuser = s["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "fuser")
        .expect("the fuser's report");
    assert!(fuser["counters"]["latency_p99_ns"].as_u64().unwrap() > 0);
    let fuser_rate = fuser["rate_hz"].as_f64().expect("a rate from two reports");
    assert!(
        (850.0..1150.0).contains(&fuser_rate),
        "fuser at {fuser_rate}"
    );

    assert_success(&list);
    let text = String::from_utf8_lossy(&list.stdout);
    assert!(text.lines().any(|l| l.starts_with("delta")), "{text}");

    assert_eq!(
        nobody.status.code(),
        Some(1),
        "a vehicle that does not answer is a failure"
    );
}
