//! pymavlink, the MAVLink tests' independent peer: the ground stations, flight controllers and
//! strangers of `tests/python` (their common code in `mavlink_peer.py`), and what the four
//! MAVLink test files read from them.
//!
//! The tests set pymavlink up themselves ([`test_support::python`]): on first use a virtual
//! environment under the target dir with the versions pinned in
//! `tests/python/requirements-mavlink.txt` (never the system Python). Where that cannot be
//! done (no network, no `venv` module) each test prints one line saying it was skipped and
//! passes, unless `ATTITUDE_REQUIRE_PYMAVLINK=1` (set by `.ci/run`) makes that a failure.

use crate::util::*;
use recording::Recording;
use serde_json::Value;
use shared::{Health, ImuSample, ProcessRole};
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;
use test_support::python::{self, Venv};

pub(crate) const WATCHDOG: Duration = Duration::from_secs(180);

static PYMAVLINK: Venv = Venv {
    name: "pymavlink",
    requirements: concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/requirements-mavlink.txt"
    ),
    import_check: "from pymavlink.dialects.v20 import common",
    target_tmp_dir: env!("CARGO_TARGET_TMPDIR"),
    require_var: "ATTITUDE_REQUIRE_PYMAVLINK",
    what: "pymavlink",
    ready: OnceLock::new(),
};

/// pymavlink's interpreter, or `None` after one line saying `test` is skipped.
pub(crate) fn pymavlink_or_skip(test: &str) -> Option<&'static Path> {
    PYMAVLINK.interpreter_or_skip(test)
}

/// A peer of `tests/python`.
fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(name)
}

/// Starts the peer `name` of `tests/python` with `args`.
pub(crate) fn start_script(python: &Path, name: &str, args: &[String]) -> Child {
    python::start_script(python, &script(name), args)
}

/// Waits for a peer to finish successfully; gives the JSON it wrote to `out`.
pub(crate) fn finished(child: Child, out: &Path) -> Value {
    python::finished(child, out, WATCHDOG)
}

/// An argument for a peer.
pub(crate) fn s(text: impl ToString) -> String {
    text.to_string()
}

/// Starts the pymavlink ground station that listens (`--udp` or `--tcp`), writing what it
/// heard to `out`; gives its port.
pub(crate) fn listen(python: &Path, transport: &str, out: &Path) -> (Child, u16) {
    let mut child = start_script(
        python,
        "mavlink_listen.py",
        &[s(transport), s("--out"), out.display().to_string()],
    );
    let port = python::wait_port(&mut child);
    (child, port)
}

/// A peer that sends to the pipeline's `udpin` port from a port of its own, and writes what
/// came back to it.
#[derive(Clone, Copy)]
pub(crate) enum Sender {
    /// `mavlink_gcs.py`: a ground station that speaks first.
    GroundStation,
    /// `mavlink_stranger.py`: a stranger on the link (garbage, a foreign IMU, a wrong key).
    Stranger,
}

/// Starts `sender` to `port` with `options` of its own, writing what it heard to the sandbox's
/// `name`; gives it and that path once it is bound (a ground station: once it has spoken).
pub(crate) fn start_sender(
    python: &Path,
    sender: Sender,
    sb: &Sandbox,
    port: u16,
    name: &str,
    options: &[String],
) -> (Child, PathBuf) {
    let script = match sender {
        Sender::GroundStation => "mavlink_gcs.py",
        Sender::Stranger => "mavlink_stranger.py",
    };
    let out = sb.path(name);
    let mut args = vec![s("--to"), s(port), s("--out"), out.display().to_string()];
    args.extend_from_slice(options);
    let mut child = start_script(python, script, &args);
    python::wait_ready(&mut child);
    (child, out)
}

/// The pymavlink flight controller streaming `csv` as HIGHRES_IMU at 200 Hz to `port` (with
/// `extra` options), writing what it sent to `out`.
pub(crate) fn start_autopilot(
    python: &Path,
    port: u16,
    csv: &Path,
    out: &Path,
    extra: &[&str],
) -> Child {
    let mut args = vec![s("--to"), s(port), s("--rate"), s(200), s("--csv")];
    args.push(csv.display().to_string());
    args.extend([s("--out"), out.display().to_string()]);
    args.extend(extra.iter().map(s));
    start_script(python, "mavlink_fc.py", &args)
}

/// `attitude run` reading `--source mavlink:udpin:127.0.0.1:PORT` at 200 Hz into `s.mcap`
/// (with `extra` options), until it is stopped.
pub(crate) fn start_reader_run(sb: &Sandbox, port: u16, extra: &[&str]) -> Child {
    let source = format!("mavlink:udpin:127.0.0.1:{port}");
    let mut args = vec![
        "run",
        "--source",
        &source,
        "--rate",
        "200",
        "--duration",
        "120",
        "-o",
        "s.mcap",
    ];
    args.extend(extra);
    sb.command(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn attitude run")
}

/// Stops a run that records into `s.mcap` ([`start_reader_run`], say) with SIGTERM; it must
/// succeed. Gives its output and its recording.
pub(crate) fn stop_run(sb: &Sandbox, run: Child) -> (Output, Recording) {
    signal(&run, SIGTERM);
    let out = wait_output(run, WATCHDOG);
    assert_success(&out);
    (out, sb.read_recording("s.mcap"))
}

/// `rec.csv` in the sandbox: `attitude synth` of `profile` at 200 Hz for `seconds`.
pub(crate) fn synth_csv(sb: &Sandbox, profile: &str, seconds: &str) {
    let out = sb.run(
        &[
            "synth",
            "--profile",
            profile,
            "--rate",
            "200",
            "--duration",
            seconds,
            "-o",
            "rec.csv",
        ],
        WATCHDOG,
    );
    assert_success(&out);
}

/// The messages of `kind` a peer heard.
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

/// A process's last health report in a recording.
pub(crate) fn final_health(health: &[Health], role: ProcessRole) -> Health {
    *health
        .iter()
        .rev()
        .find(|h| h.role == role as u32 && h.final_report == 1)
        .unwrap_or_else(|| panic!("no final report of {role:?}"))
}

/// Whether the flight controller heard our HEARTBEAT (system 1, component 191), by what it
/// wrote.
pub(crate) fn heard_our_heartbeat(sent: &Value) -> bool {
    sent["heard_from"]
        .as_array()
        .unwrap()
        .iter()
        .any(|h| h[0] == 1 && h[1] == 191 && h[2] == "HEARTBEAT")
}

/// Every sample recorded is one the flight controller sent, in order, and every one it sent
/// was recorded: its specific force, FRD as sent, in FLU.
pub(crate) fn assert_recorded_as_sent(samples: &[ImuSample], sent: &Value) {
    let sent = sent["sent"].as_array().unwrap();
    assert_eq!(samples.len(), sent.len());
    for (sample, m) in samples.iter().zip(sent) {
        let acc: Vec<f64> = m["acc"].as_array().unwrap().iter().map(num).collect();
        assert_eq!(
            sample.acc_mps2,
            [acc[0], -acc[1], -acc[2]],
            "row {}",
            m["row"]
        );
    }
}
