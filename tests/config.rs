//! `attitude config default` and `attitude config check`: the documented file, and a check
//! that refuses what `run` would refuse while starting and writing nothing.

use crate::util::{assert_success, AttitudeSandbox, Sandbox};
use attitude::config::FileConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, SystemTime};

const WATCHDOG: Duration = Duration::from_secs(30);

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `attitude config check FILE` on `text` written to FILE in the sandbox.
fn check(sb: &Sandbox, text: &str) -> Output {
    std::fs::write(sb.path("vehicle.toml"), text).unwrap();
    sb.run(&["config", "check", "vehicle.toml"], WATCHDOG)
}

/// Every file under `dir` (recursively) with its length and modification time.
fn tree(dir: &Path) -> BTreeMap<PathBuf, (u64, SystemTime)> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if meta.is_dir() {
            out.extend(tree(&path));
        } else {
            out.insert(path, (meta.len(), meta.modified().unwrap()));
        }
    }
    out
}

/// The iceoryx2 files (shared memory, node and service files) whose names carry `prefix`.
fn iceoryx2_files(prefix: &str) -> Vec<PathBuf> {
    [Path::new("/dev/shm"), Path::new("/tmp/iceoryx2")]
        .iter()
        .flat_map(|d| tree(d).into_keys())
        .filter(|p| p.to_string_lossy().contains(prefix))
        .collect()
}

#[test]
fn config_default_prints_the_default_configuration_that_config_check_accepts() {
    let sb = Sandbox::new("configdefault");
    let out = sb.run(&["config", "default"], WATCHDOG);
    assert_success(&out);
    let text = stdout(&out);
    let parsed: FileConfig = toml::from_str(&text).expect("the printed file parses");
    assert_eq!(parsed, FileConfig::default());
    assert!(text.contains("# "), "the keys are documented");

    let out = check(&sb, &text);
    assert_success(&out);
    let line = stdout(&out);
    assert!(line.starts_with("ok: vehicle.toml: "), "{line}");
    assert!(line.contains("synthetic paper-sim2"), "{line}");
    assert!(line.contains("fuser keel"), "{line}");
    assert!(line.contains("session.mcap"), "{line}");
    assert_eq!(line.lines().count(), 1, "{line}");
}

#[test]
fn config_check_describes_what_a_file_would_run() {
    let sb = Sandbox::new("configdescribe");
    let out = check(
        &sb,
        "[reader]\nsource = \"mti\"\n[reader.mti]\nport = \"/dev/ttyACM7\"\nrate_hz = 400.0\n\
         [fuser]\nfilter = \"mekf\"\n[logger]\noutput = \"flight.mcap\"\nsplit_duration_s = 600.0\n",
    );
    assert_success(&out);
    let line = stdout(&out);
    for part in [
        "MTi on /dev/ttyACM7",
        "400 Hz",
        "until stopped",
        "fuser mekf",
        "flight.mcap",
        "600 s",
    ] {
        assert!(line.contains(part), "{part:?} not in {line}");
    }
}

#[test]
fn config_check_refuses_an_out_of_range_value_naming_the_key_and_the_range() {
    let sb = Sandbox::new("configrange");
    let cases = [
        (
            "[logger]\nchunk_duration_s = 0.0\n",
            "logger.chunk_duration_s",
            "0.01 to 3600",
        ),
        (
            "[fuser.keel]\nacc_noise_density = -1.0\n",
            "keel.acc_noise_density",
            "",
        ),
        (
            "[supervisor]\nrestart_backoff_s = 100.0\n",
            "supervisor.restart_backoff_s",
            "0–60",
        ),
        (
            "[reader]\nsource = \"mti\"\n[reader.mti]\nrate_hz = 5000.0\n",
            "mti.rate_hz",
            "1 to 2000",
        ),
        (
            "[reader]\nwait_timeout_s = inf\n",
            "reader.wait_timeout_s",
            "0 to 86400",
        ),
        (
            "[reader.replay]\nstart_s = 10.0\nend_s = 5.0\n[reader]\nsource = \"replay:in.mcap\"\n",
            "end must come after the start",
            "",
        ),
    ];
    for (text, key, range) in cases {
        let out = check(&sb, text);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{text}: {err}");
        assert!(err.contains(key), "{key:?} not named: {err}");
        assert!(err.contains(range), "{range:?} not said: {err}");
        assert!(stdout(&out).is_empty(), "{}", stdout(&out));
    }
}

#[test]
fn config_check_refuses_a_misspelt_key_naming_it() {
    let sb = Sandbox::new("configtypo");
    let out = check(&sb, "[fuser]\nfilterr = \"paper\"\n");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("filterr"), "{err}");
    let out = check(&sb, "[loger]\noutput = \"a.mcap\"\n");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("loger"), "{err}");
}

#[test]
fn config_check_creates_and_touches_no_file_and_no_iceoryx2_resource() {
    let sb = Sandbox::new("configtouch");
    std::fs::write(sb.path("keep.mcap"), b"an earlier recording").unwrap();
    let good = "[logger]\noutput = \"keep.mcap\"\n[reader.synthetic]\nduration_s = 1.0\n";
    let bad = "[logger]\noutput = \"keep.mcap\"\nchunk_size_bytes = 1\n";
    std::fs::write(sb.path("vehicle.toml"), good).unwrap();
    std::fs::write(sb.path("bad.toml"), bad).unwrap();
    let before = tree(sb.dir.path());
    // The temporary directory: where a supervisor's or a service's files would go.
    let tmp_before: Vec<PathBuf> = std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().contains(&sb.prefix))
        .collect();

    let out = sb.run(&["config", "check", "vehicle.toml"], WATCHDOG);
    assert_success(&out);
    let out = sb.run(&["config", "check", "bad.toml"], WATCHDOG);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));

    assert_eq!(tree(sb.dir.path()), before, "the directory changed");
    assert_eq!(
        std::fs::read(sb.path("keep.mcap")).unwrap(),
        b"an earlier recording"
    );
    assert_eq!(iceoryx2_files(&sb.prefix), Vec::<PathBuf>::new());
    let tmp_after: Vec<PathBuf> = std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().contains(&sb.prefix))
        .collect();
    assert_eq!(tmp_after, tmp_before);
}
