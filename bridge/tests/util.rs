//! Helpers: sandboxes, the binaries, free ports, a Zenoh listener of the test's own.

use recording::Recording;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

static COUNTER: AtomicU32 = AtomicU32::new(0);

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

/// A test's own directory, iceoryx2 prefix and vehicle name.
pub struct Sandbox {
    pub dir: tempfile::TempDir,
    pub prefix: String,
}

impl Sandbox {
    pub fn new(test: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let short: String = test
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(12)
            .collect();
        Self {
            dir: tempfile::Builder::new()
                .prefix(&format!("bridge-{short}-"))
                .tempdir()
                .expect("temp dir"),
            prefix: format!("b{}-{n}-{short}", std::process::id()),
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).expect("write file");
        p
    }

    fn command(&self, exe: &Path, args: &[&str]) -> Command {
        let mut c = Command::new(exe);
        c.args(args)
            .current_dir(self.dir.path())
            .stdin(Stdio::null());
        c
    }

    /// `attitude ARGS…`, to completion under the watchdog.
    pub fn attitude(&self, args: &[&str]) -> Output {
        let child = self
            .command(&attitude_exe(), args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude");
        wait_output(child, WATCHDOG)
    }

    /// `attitude ARGS…` in the background.
    pub fn spawn_attitude(&self, args: &[&str]) -> Child {
        self.command(&attitude_exe(), args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude")
    }

    /// `attitude-bridge ARGS…` in the background; its stderr lines go to the returned channel.
    pub fn spawn_bridge(&self, args: &[&str]) -> (Child, mpsc::Receiver<String>) {
        let mut child = self
            .command(&bridge_exe(), args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn attitude-bridge");
        let stderr = child.stderr.take().expect("stderr");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("[child] {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        (child, rx)
    }

    pub fn read_recording(&self, name: &str) -> Recording {
        recording::read_recording(&self.path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    }
}

/// Waits until a line containing `needle` arrives; panics after `timeout`.
pub fn wait_for_line(rx: &mpsc::Receiver<String>, needle: &str, timeout: Duration) {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(100)) {
            if line.contains(needle) {
                return;
            }
        }
    }
    panic!("no line with {needle:?} within {timeout:?}");
}

/// Keeps reading a child's stderr so it never blocks on a full pipe.
pub fn drain(rx: mpsc::Receiver<String>) {
    std::thread::spawn(move || while rx.recv().is_ok() {});
}

pub fn wait_output(mut child: Child, watchdog: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > watchdog {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "watchdog: still running after {watchdog:?}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, sig) };
}

/// Stops a child with SIGTERM and waits for it to succeed.
pub fn stop(mut child: Child) {
    signal(&child, libc::SIGTERM);
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            assert!(s.success(), "child exited with {s}");
            return;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            panic!("watchdog: child did not stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A TCP port free on loopback now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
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
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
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
