//! Child processes under a watchdog, and what tests read from them.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, ExitStatus, Output};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub const SIGTERM: i32 = libc::SIGTERM;
pub const SIGKILL: i32 = libc::SIGKILL;

/// How often a wait looks at the child again.
const POLL: Duration = Duration::from_millis(20);

/// Waits for `child`'s output; kills it and panics if the watchdog expires.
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
                "watchdog: process still running after {watchdog:?}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(POLL);
    }
}

/// Waits for a child to exit under a watchdog.
pub fn wait_status(child: &mut Child, watchdog: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return s;
        }
        if start.elapsed() > watchdog {
            let _ = child.kill();
            panic!("watchdog: process still running after {watchdog:?}");
        }
        std::thread::sleep(POLL);
    }
}

/// Stops a child with SIGTERM and waits for it to succeed.
pub fn stop(mut child: Child, watchdog: Duration) {
    signal(&child, SIGTERM);
    let status = wait_status(&mut child, watchdog);
    assert!(status.success(), "child exited with {status}");
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, sig) };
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

/// The lines of a child's stream (its stderr, say) as they come, each also echoed to the test's
/// stderr after `[tag]`, so that a failing test shows what the child said.
pub fn lines_of(stream: impl Read + Send + 'static, tag: &str) -> mpsc::Receiver<String> {
    let tag = tag.to_owned();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            eprintln!("[{tag}] {line}");
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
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

/// Keeps reading a child's lines so it never blocks on a full pipe.
pub fn drain(rx: mpsc::Receiver<String>) {
    std::thread::spawn(move || while rx.recv().is_ok() {});
}

/// A TCP port free on loopback now.
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free TCP port")
}

/// A UDP port free on loopback now (for a `udpin:` the test starts).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free UDP port")
}

/// A JSON file a child wrote.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
