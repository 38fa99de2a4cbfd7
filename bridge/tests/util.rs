//! Helpers: the workspace's test support (sandboxes, processes under a watchdog, free ports),
//! the binaries in a sandbox, the ground router, a Zenoh listener of the test's own.

use recording::Recording;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;
pub use test_support::*;
use zenoh::Wait;

pub const WATCHDOG: Duration = Duration::from_secs(120);

/// `attitude-bridge`.
pub fn bridge_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_attitude-bridge"))
}

/// `attitude`, which must sit beside `attitude-bridge`.
pub fn attitude_exe() -> PathBuf {
    let p = bridge_exe().with_file_name("attitude");
    assert!(
        p.is_file(),
        "{} is missing: build it first (cargo build --bin attitude), or run cargo test --workspace",
        p.display()
    );
    p
}

/// The binaries in a test's sandbox; their configuration files name the sandbox's prefix.
pub trait BridgeSandbox {
    /// `attitude ARGS…`, to completion under the watchdog.
    fn attitude(&self, args: &[&str]) -> Output;
    /// `attitude ARGS…` in the background.
    fn spawn_attitude(&self, args: &[&str]) -> Child;
    /// `attitude-bridge ARGS…` in the background; its stderr lines go to the returned channel.
    fn spawn_bridge(&self, args: &[&str]) -> (Child, mpsc::Receiver<String>);
    fn read_recording(&self, name: &str) -> Recording;
}

impl BridgeSandbox for Sandbox {
    fn attitude(&self, args: &[&str]) -> Output {
        wait_output(self.spawn_attitude(args), WATCHDOG)
    }

    fn spawn_attitude(&self, args: &[&str]) -> Child {
        spawn(self, &attitude_exe(), args)
    }

    fn spawn_bridge(&self, args: &[&str]) -> (Child, mpsc::Receiver<String>) {
        let mut child = spawn(self, &bridge_exe(), args);
        let stderr = child.stderr.take().expect("stderr");
        (child, lines_of(stderr, "child"))
    }

    fn read_recording(&self, name: &str) -> Recording {
        recording::read_recording(&self.path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    }
}

fn spawn(sb: &Sandbox, exe: &Path, args: &[&str]) -> Child {
    sb.command_of(exe, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {}: {e}", exe.display()))
}

/// A ground router (`attitude-bridge router`) listening on `endpoint`, with `options` of its
/// own, once it routes.
pub fn start_router(sb: &Sandbox, endpoint: &str, options: &[&str]) -> Child {
    let mut args = vec!["router", "--listen", endpoint];
    args.extend(options);
    let (router, lines) = sb.spawn_bridge(&args);
    wait_for_line(&lines, "routing on", WATCHDOG);
    drain(lines);
    router
}

/// `attitude run` on the synthetic IMU at 1 kHz for `seconds`, recording to `output`, with
/// `config` (its `[pipeline]` and `[bridge]`). The recording holds the detail of every attitude
/// (`--detail-rate 0`), so that what arrives over a link compares with it field by field.
pub fn run_args<'a>(config: &'a str, seconds: &'a str, output: &'a str) -> Vec<&'a str> {
    vec![
        "run",
        "--config",
        config,
        "--rate",
        "1000",
        "--duration",
        seconds,
        "--detail-rate",
        "0",
        "-o",
        output,
    ]
}

/// What a Zenoh subscriber of the test received: (key, payload, attachment) in order.
pub type Received = Arc<Mutex<Vec<(String, Vec<u8>, Option<Vec<u8>>)>>>;

/// A Zenoh peer of the test's own, listening on loopback, subscribed to `keys`.
pub struct Listener {
    _session: zenoh::Session,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    pub received: Received,
    pub endpoint: String,
}

impl Listener {
    pub fn new(keys: &[String]) -> Self {
        let endpoint = format!("tcp/127.0.0.1:{}", free_tcp_port());
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"peer\"").unwrap();
        config
            .insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]"))
            .unwrap();
        config
            .insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        let session = zenoh::open(config).wait().expect("open a Zenoh session");
        let received: Received = Arc::default();
        let subs = keys
            .iter()
            .map(|k| {
                let r = Arc::clone(&received);
                session
                    .declare_subscriber(k.clone())
                    .callback(move |s| {
                        let att = s.attachment().map(|a| a.to_bytes().into_owned());
                        r.lock().unwrap().push((
                            s.key_expr().as_str().to_owned(),
                            s.payload().to_bytes().into_owned(),
                            att,
                        ));
                    })
                    .wait()
                    .expect("subscribe")
            })
            .collect();
        Self {
            _session: session,
            _subs: subs,
            received,
            endpoint,
        }
    }

    /// Payloads received on `key`, in order.
    pub fn payloads(&self, key: &str) -> Vec<Vec<u8>> {
        self.received
            .lock()
            .unwrap()
            .iter()
            .filter(|(k, _, _)| k == key)
            .map(|(_, p, _)| p.clone())
            .collect()
    }
}
