//! The ground side: a router (`attitude-bridge router`), vehicles whose bridges connect to it
//! as clients, and ground loggers recording each vehicle into its own file.

use crate::util::*;
use shared::seq::SeqTracker;
use std::process::Child;
use std::sync::mpsc;
use std::time::Duration;

fn vehicle_config(prefix: &str, vehicle: &str, router: &str) -> String {
    format!(
        "[pipeline]\nprefix = \"{prefix}\"\n[bridge]\nvehicle = \"{vehicle}\"\n\
         [bridge.foxglove]\nenabled = false\n[bridge.zenoh]\nmode = \"client\"\n\
         connect = [\"{router}\"]\n[bridge.zenoh.rates]\nattitude = \"full\"\nimu = \"full\"\n"
    )
}

/// A ground logger of `vehicle`, through `attitude logger --source zenoh` (which hands over to
/// `attitude-bridge logger`), once subscribed.
fn start_ground_logger(
    sb: &Sandbox,
    vehicle: &str,
    router: &str,
    output: &str,
) -> (Child, mpsc::Receiver<String>) {
    let mut child = sb.spawn_attitude(&[
        "logger",
        "--source",
        "zenoh",
        "--vehicle",
        vehicle,
        "--connect",
        router,
        "-o",
        output,
    ]);
    let rx = lines_of(child.stderr.take().expect("stderr"), "ground logger");
    wait_for_line(&rx, "subscribed to attitude/", WATCHDOG);
    (child, rx)
}

#[test]
fn two_vehicles_are_recorded_on_the_ground_at_once_each_complete_in_its_own_file() {
    let sb = Sandbox::new("twovehicles");
    let router = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let router_proc = start_router(&sb, &router, &[]);
    let (ga, la) = start_ground_logger(&sb, "alpha", &router, "ground-alpha.mcap");
    let (gb, lb) = start_ground_logger(&sb, "bravo", &router, "ground-bravo.mcap");
    drain(la);
    drain(lb);
    sb.write(
        "alpha.toml",
        &vehicle_config(&format!("{}a", sb.prefix), "alpha", &router),
    );
    sb.write(
        "bravo.toml",
        &vehicle_config(&format!("{}b", sb.prefix), "bravo", &router),
    );
    let a = sb.spawn_attitude(&run_args("alpha.toml", "3", "alpha.mcap"));
    let b = sb.spawn_attitude(&run_args("bravo.toml", "3", "bravo.mcap"));
    assert_success(&wait_output(a, WATCHDOG));
    assert_success(&wait_output(b, WATCHDOG));
    std::thread::sleep(Duration::from_millis(1000));
    stop(ga, WATCHDOG);
    stop(gb, WATCHDOG);
    stop(router_proc, WATCHDOG);

    for v in ["alpha", "bravo"] {
        let vehicle = sb.read_recording(&format!("{v}.mcap"));
        let ground = sb.read_recording(&format!("ground-{v}.mcap"));
        assert!(ground.complete, "{v}: the ground file is closed properly");
        assert!(
            vehicle.attitudes.len() >= 2900,
            "{v}: {}",
            vehicle.attitudes.len()
        );
        assert_eq!(
            ground.attitudes, vehicle.attitudes,
            "{v}: every attitude, and only its own"
        );
        assert_eq!(ground.samples, vehicle.samples, "{v}: every sample");
        let session = &ground.metadata["session"];
        assert_eq!(session["received_over"], "zenoh");
        assert_eq!(session["vehicle"], v);
        assert_eq!(session["rate_attitude"], "full");
        // How the vehicle's pipeline was set up travels with it.
        assert!(
            ground.metadata.contains_key("fuser"),
            "{v}: {:?}",
            ground.metadata.keys()
        );
        assert_eq!(ground.metadata["zenoh"]["attitude_link_gaps"], "0");
        // The offline tools take it as they take the vehicle's own.
        let eval = sb.attitude(&["eval", &format!("ground-{v}.mcap"), "--json"]);
        assert_success(&eval);
    }
}

#[test]
fn a_router_killed_and_restarted_mid_run_leaves_one_counted_gap_on_the_ground_and_none_on_the_vehicle(
) {
    let sb = Sandbox::new("routerrestart");
    let router = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let router_proc = start_router(&sb, &router, &[]);
    let (ground, lines) = start_ground_logger(&sb, "charlie", &router, "ground.mcap");
    drain(lines);
    sb.write("v.toml", &vehicle_config(&sb.prefix, "charlie", &router));
    let run = sb.spawn_attitude(&run_args("v.toml", "9", "vehicle.mcap"));
    std::thread::sleep(Duration::from_secs(3));
    signal(&router_proc, libc::SIGKILL);
    let mut router_proc = router_proc;
    let _ = router_proc.wait();
    std::thread::sleep(Duration::from_secs(1));
    let router_again = start_router(&sb, &router, &[]);
    assert_success(&wait_output(run, WATCHDOG));
    std::thread::sleep(Duration::from_millis(1000));
    stop(ground, WATCHDOG);
    stop(router_again, WATCHDOG);

    let vehicle = sb.read_recording("vehicle.mcap");
    let mut v_seq = SeqTracker::default();
    for a in &vehicle.attitudes {
        v_seq.observe(a.seq);
    }
    assert_eq!(v_seq.gaps(), 0, "the vehicle's own recording loses nothing");
    assert!(vehicle.attitudes.len() >= 8900);

    let ground = sb.read_recording("ground.mcap");
    let mut g_seq = SeqTracker::default();
    for a in &ground.attitudes {
        g_seq.observe(a.seq);
    }
    assert_eq!(g_seq.gaps(), 1, "one outage, seen in the recorded seq");
    assert!(
        g_seq.lost() > 500,
        "the outage lasted about a second: {} lost",
        g_seq.lost()
    );
    let link = &ground.metadata["zenoh"];
    assert_eq!(
        link["attitude_link_gaps"], "1",
        "and counted from the link's seq: {link:?}"
    );
    assert_eq!(link["attitude_link_lost"], g_seq.lost().to_string());
    // It continued to the end.
    assert_eq!(
        ground.attitudes.last().map(|a| a.seq),
        vehicle.attitudes.last().map(|a| a.seq)
    );
    // What arrived is what the vehicle recorded.
    let recorded: std::collections::BTreeMap<u64, shared::Attitude> =
        vehicle.attitudes.iter().map(|a| (a.seq, *a)).collect();
    assert!(ground
        .attitudes
        .iter()
        .all(|a| recorded.get(&a.seq) == Some(a)));
}

#[test]
fn a_vehicle_pipeline_restarted_with_a_new_setup_leaves_the_new_setup_in_the_ground_recording() {
    let sb = Sandbox::new("restartsetup");
    let router = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let router_proc = start_router(&sb, &router, &[]);
    let (ground, lines) = start_ground_logger(&sb, "echo", &router, "ground.mcap");
    drain(lines);
    let base = vehicle_config(&sb.prefix, "echo", &router);
    sb.write("first.toml", &format!("{base}[fuser]\nfilter = \"mekf\"\n"));
    sb.write(
        "second.toml",
        &format!("{base}[fuser]\nfilter = \"paper\"\n"),
    );
    assert_success(&sb.attitude(&run_args("first.toml", "3", "first.mcap")));
    assert_success(&sb.attitude(&run_args("second.toml", "3", "second.mcap")));
    std::thread::sleep(Duration::from_millis(1000));
    stop(ground, WATCHDOG);
    stop(router_proc, WATCHDOG);

    let first = sb.read_recording("first.mcap");
    let second = sb.read_recording("second.mcap");
    let ground = sb.read_recording("ground.mcap");
    assert_ne!(first.metadata["fuser"], second.metadata["fuser"]);
    // Both runs' data, and the set-up of the one that ran last (the reader keeps the last
    // record of each name): not the first run's, as when the records were asked only once.
    assert_eq!(
        ground.attitudes.len(),
        first.attitudes.len() + second.attitudes.len()
    );
    assert_eq!(ground.metadata["fuser"], second.metadata["fuser"]);
    assert_eq!(ground.metadata["imu-reader"], second.metadata["imu-reader"]);
    assert_eq!(ground.metadata["session"]["vehicle"], "echo");
}
