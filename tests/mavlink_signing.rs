//! MAVLink 2 message signing against pymavlink with the key set up on its side (as
//! `tests/pymavlink.rs` sets pymavlink up): a ground station with the key hears our attitude
//! signed, a stranger with another key (posing as the ground station) neither takes the stream
//! nor is heard; an autopilot with the key feeds the reader while an impostor with the
//! autopilot's ids but no key is refused and counted.

use crate::pymavlink::*;
use crate::util::*;
use shared::ProcessRole;
use std::os::unix::fs::PermissionsExt;
use std::time::Duration;

const KEY: &str = "6b65792d6f662d7468652d76656869636c652d666f722d7468652d7465737473";
const WRONG: &str = "0000000000000000000000000000000000000000000000000000000000000001";

/// Writes the key file (mode 600) and a configuration naming it under `section`.
fn signed_config(sb: &Sandbox, section: &str) -> String {
    let key = sb.path("mavlink.key");
    std::fs::write(&key, format!("{KEY}\n")).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    std::fs::write(
        sb.path("c.toml"),
        format!(
            "[{section}]\nsigning_key = {:?}\n",
            key.display().to_string()
        ),
    )
    .unwrap();
    "c.toml".to_owned()
}

#[test]
fn a_signed_output_is_heard_by_the_keyed_ground_station_and_a_wrong_key_is_ignored() {
    let test = "a_signed_output_is_heard_by_the_keyed_ground_station_and_a_wrong_key_is_ignored";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    // GIVEN a udpin output with signing, a ground station with the key that speaks first
    let sb = Sandbox::new("mavsigned");
    let config = signed_config(&sb, "mavlink");
    let port = free_udp_port();
    let url = format!("udpin:127.0.0.1:{port}");
    let mut args = synthetic_run("7");
    args.extend(["--mavlink", &url, "--config", &config, "-o", "s.mcap"]);
    let run = sb.spawn(&args);
    std::thread::sleep(Duration::from_secs(1));
    let (gcs, gcs_out) = start_sender(
        python,
        Sender::GroundStation,
        &sb,
        port,
        "gcs.json",
        &[
            s("--key"),
            s(KEY),
            s("--speak"),
            s(1),
            s("--duration"),
            s(6),
        ],
    );
    std::thread::sleep(Duration::from_millis(1000));
    // WHEN a stranger signing with another key, as system 255 (the ground station's id), sends
    // heartbeats and garbage at 50 Hz for 2 s
    let (stranger, stranger_out) = start_sender(
        python,
        Sender::Stranger,
        &sb,
        port,
        "stranger.json",
        &[
            s("--sysid"),
            s(255),
            s("--key"),
            s(WRONG),
            s("--garbage"),
            s("--duration"),
            s(2),
        ],
    );
    let stranger_heard = finished(stranger, &stranger_out);
    let heard = finished(gcs, &gcs_out);
    let (_, rec) = stop_run(&sb, run);

    // THEN the ground station heard the attitude all along, every frame validly signed
    let attitudes = heard["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "ATTITUDE_QUATERNION")
        .count();
    assert!(attitudes > 150, "{attitudes} attitudes heard");
    assert!(num(&heard["goodsig"]) as usize >= attitudes);
    assert_eq!(num(&heard["badsig"]), 0.0);
    // AND the stranger took nothing over and heard nothing
    assert_eq!(stranger_heard["heard"].as_array().unwrap().len(), 0);
    // AND the output refused its frames, counted
    let h = final_health(&rec.health, ProcessRole::Mavlink);
    assert!(h.auth_rejected >= 50, "auth_rejected {}", h.auth_rejected);
    eprintln!(
        "fault-matrix: signed udpin output: {attitudes} attitudes to the keyed ground station, \
         {} stranger frames refused, 0 to the stranger",
        h.auth_rejected
    );
}

#[test]
fn a_signed_reader_takes_the_keyed_autopilot_and_refuses_an_impostor_with_its_ids() {
    let test = "a_signed_reader_takes_the_keyed_autopilot_and_refuses_an_impostor_with_its_ids";
    let Some(python) = pymavlink_or_skip(test) else {
        return;
    };
    let sb = Sandbox::new("mavsignedin");
    synth_csv(&sb, "paper-sim2", "3");
    let config = signed_config(&sb, "reader.mavlink");
    let port = free_udp_port();
    let run = start_reader_run(&sb, port, &["--config", &config]);
    // GIVEN an impostor with the autopilot's ids (system 1, component 1) but no key, streaming
    // HIGHRES_IMU first, and the autopilot with the key
    let (impostor, impostor_out) = start_sender(
        python,
        Sender::Stranger,
        &sb,
        port,
        "impostor.json",
        &[s("--sysid"), s(1), s("--imu"), s("--duration"), s(6)],
    );
    std::thread::sleep(Duration::from_millis(500));
    let sent_path = sb.path("sent.json");
    let csv = sb.path("rec.csv");
    let fc = start_autopilot(python, port, &csv, &sent_path, &["--key", KEY]);
    let sent = finished(fc, &sent_path);
    let impostor_heard = finished(impostor, &impostor_out);
    let (_, rec) = stop_run(&sb, run);

    // THEN every sample recorded is the autopilot's, every one it sent
    assert_recorded_as_sent(&rec.samples, &sent);
    // AND the impostor's frames were refused, counted
    let reader = final_health(&rec.health, ProcessRole::ImuReader);
    let impostor_sent = num(&impostor_heard["sent"]) as u64;
    assert!(
        reader.auth_rejected > 100 && reader.auth_rejected <= 2 * impostor_sent,
        "auth_rejected {} of {impostor_sent}",
        reader.auth_rejected
    );
    // AND our heartbeats reached the autopilot signed (its parser takes nothing else), none
    // went to the impostor
    assert!(heard_our_heartbeat(&sent));
    assert_eq!(impostor_heard["heard"].as_array().unwrap().len(), 0);
    eprintln!(
        "fault-matrix: signed reader: {} of {} autopilot samples recorded, {} impostor frames \
         refused",
        rec.samples.len(),
        sent["sent"].as_array().map_or(0, Vec::len),
        reader.auth_rejected
    );
}

#[test]
fn a_bad_key_file_is_refused_with_exit_2_and_a_world_readable_one_is_warned_of() {
    let sb = Sandbox::new("mavbadkey");
    std::fs::write(sb.path("short.key"), "abcd\n").unwrap();
    std::fs::write(
        sb.path("c.toml"),
        "[mavlink]\nsigning_key = \"short.key\"\n",
    )
    .unwrap();
    let out = sb.run(
        &[
            "run",
            "--duration",
            "1",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--config",
            "c.toml",
        ],
        WATCHDOG,
    );
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("mavlink.signing_key") && stderr.contains("64 hexadecimal digits"),
        "{stderr}"
    );
    std::fs::write(
        sb.path("c.toml"),
        "[reader.mavlink]\nsigning_key = \"missing.key\"\n",
    )
    .unwrap();
    let out = sb.run(&["config", "check", "--config", "c.toml"], WATCHDOG);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    // A good key readable by everyone: it runs, and says so.
    std::fs::write(sb.path("open.key"), format!("{KEY}\n")).unwrap();
    std::fs::set_permissions(sb.path("open.key"), std::fs::Permissions::from_mode(0o644)).unwrap();
    std::fs::write(sb.path("c.toml"), "[mavlink]\nsigning_key = \"open.key\"\n").unwrap();
    let out = sb.run(
        &[
            "run",
            "--duration",
            "1",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--config",
            "c.toml",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("readable by every user"), "{stderr}");
}
