//! Foxglove live: a WebSocket client of the test's own, speaking Foxglove's protocol
//! (`foxglove.sdk.v1`: JSON advertisements, a subscribe request, binary message frames),
//! subscribes to `/attitude` and gets the recording's values.

use crate::util::*;
use recording::cdr;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

/// What the client saw: the advertised channel of the topic, and the payloads received on it.
#[derive(Debug, Default)]
struct Seen {
    channel: Option<serde_json::Value>,
    payloads: Vec<Vec<u8>>,
}

/// Connects (retrying until the server is up), subscribes to `topic`, reads until the server
/// goes away.
fn foxglove_client(port: u16, topic: &str, give_up: Duration) -> Seen {
    let start = Instant::now();
    let mut ws = loop {
        let mut request = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        match tungstenite::connect(request) {
            Ok((ws, _)) => break ws,
            Err(_) if start.elapsed() < give_up => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("no Foxglove server on port {port}: {e}"),
        }
    };
    let mut seen = Seen::default();
    const SUBSCRIPTION: u32 = 7;
    while let Ok(msg) = ws.read() {
        match msg {
            Message::Text(text) => {
                let v: serde_json::Value = serde_json::from_str(text.as_str()).expect("JSON");
                if v["op"] == "advertise" && seen.channel.is_none() {
                    let found = v["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .find(|c| c["topic"] == topic)
                        .cloned();
                    if let Some(c) = found {
                        let subscribe = serde_json::json!({
                            "op": "subscribe",
                            "subscriptions": [{ "id": SUBSCRIPTION, "channelId": c["id"] }]
                        });
                        ws.send(Message::text(subscribe.to_string()))
                            .expect("subscribe");
                        seen.channel = Some(c);
                    }
                }
            }
            // opcode 1 = message data: u32 subscription id, u64 log time, payload.
            Message::Binary(b) if b.len() > 13 && b[0] == 1 => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                assert_eq!(sub, SUBSCRIPTION);
                seen.payloads.push(b[13..].to_vec());
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    seen
}

#[test]
fn a_foxglove_client_subscribed_to_attitude_gets_the_recordings_values() {
    let sb = Sandbox::new("foxglove");
    let port = free_tcp_port();
    let config = format!(
        "[pipeline]\nprefix = \"{}\"\n[bridge]\nvehicle = \"fox1\"\n[bridge.foxglove]\n\
         listen = \"127.0.0.1:{port}\"\n[bridge.zenoh]\nenabled = false\n",
        sb.prefix
    );
    sb.write("bridge.toml", &config);
    let client = std::thread::spawn(move || foxglove_client(port, "/attitude", WATCHDOG));
    let out = sb.attitude(&run_args("bridge.toml", "3", "vehicle.mcap"));
    assert_success(&out);
    let seen = client.join().expect("client thread");

    let channel = seen.channel.expect("/attitude advertised");
    assert_eq!(channel["encoding"], "cdr");
    assert_eq!(channel["schemaName"], "geometry_msgs/msg/QuaternionStamped");
    assert_eq!(channel["schemaEncoding"], "ros2msg");
    assert_eq!(
        channel["schema"].as_str().unwrap(),
        recording::schemas::Schema::QuaternionStamped.text()
    );

    let rec = sb.read_recording("vehicle.mcap");
    // Each payload is a recorded attitude (found by its quaternion), stamped with its sample's
    // measurement time on the host's realtime clock (within 50 ms: NTP may slew the clock
    // between the bridge and now), not device time.
    let measured: BTreeMap<u64, u64> = rec
        .samples
        .iter()
        .map(|s| (s.seq, s.t_host_measured_ns))
        .collect();
    let by_q: BTreeMap<[u64; 4], u64> = rec
        .attitudes
        .iter()
        .map(|a| (a.q.map(f64::to_bits), a.seq))
        .collect();
    let realtime_minus_monotonic = shared::time::realtime_minus_monotonic_ns();
    assert!(
        seen.payloads.len() * 2 > rec.attitudes.len(),
        "{} of {} attitudes reached the client",
        seen.payloads.len(),
        rec.attitudes.len()
    );
    for p in &seen.payloads {
        let m = cdr::decode_quaternion_stamped(p).expect("a QuaternionStamped");
        let q = [
            m.quaternion.w,
            m.quaternion.x,
            m.quaternion.y,
            m.quaternion.z,
        ];
        let seq = by_q
            .get(&q.map(f64::to_bits))
            .expect("the recorded attitude");
        let want = measured[seq]
            .checked_add_signed(realtime_minus_monotonic)
            .expect("a measurement time");
        let stamp = m.header.stamp.to_ns();
        assert!(
            stamp.abs_diff(want) < 50_000_000,
            "seq {seq}: {stamp} vs {want}"
        );
    }
}
