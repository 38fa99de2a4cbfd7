//! An independent reader (Python `mcap` + `mcap-ros2-support`) decodes every channel of a
//! recording.
//!
//! The tests set the reader up themselves ([`test_support::python`]): on first use a virtual
//! environment under the target dir with the pinned packages of `tests/python/requirements.txt`
//! (never the system Python). Where that cannot be done (no network, no `venv` module) each
//! test prints one line saying it was skipped and passes, unless
//! `ATTITUDE_REQUIRE_PYTHON_READER=1` (set by `.ci/run`) makes that a failure.

use crate::common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use test_support::python::Venv;

static READER: Venv = Venv {
    name: "python-reader",
    requirements: concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/requirements.txt"),
    import_check: "import mcap.reader, mcap_ros2.decoder",
    target_tmp_dir: env!("CARGO_TARGET_TMPDIR"),
    require_var: "ATTITUDE_REQUIRE_PYTHON_READER",
    what: "the independent Python reader",
    ready: OnceLock::new(),
};

fn tests_python_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python")
}

/// The reader's interpreter, or `None` after printing one line saying `test` is skipped.
fn reader_or_skip(test: &str) -> Option<&'static Path> {
    READER.interpreter_or_skip(test)
}

fn python_summary(python: &Path, path: &Path) -> Value {
    let script = tests_python_dir().join("check_recording.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {} ({e})", python.display()));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the independent Python reader failed on {} ({}):\n{stderr}",
        path.display(),
        out.status
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "unreadable output of the Python reader ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// A float the Python side wrote as `"f64:<bits>"`, exactly.
fn f(v: &Value) -> f64 {
    v.as_str()
        .and_then(|s| s.strip_prefix("f64:"))
        .and_then(|b| b.parse::<u64>().ok())
        .map(f64::from_bits)
        .unwrap_or_else(|| panic!("{v} is not a float from the Python reader"))
}

#[test]
fn python_mcap_ros2_decodes_every_channel_with_the_written_values() {
    let Some(python) =
        reader_or_skip("python_mcap_ros2_decodes_every_channel_with_the_written_values")
    else {
        return;
    };
    // GIVEN a finished recording of 1200 samples and attitudes
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.mcap");
    let w = write_synthetic(&path, 1200, 2_500_000, &test_options(), true);

    // WHEN Python decodes every message with the schemas stored in the file
    let py = python_summary(python, &path);

    // THEN counts, schemas and values match what was written
    assert_eq!(py["profile"], "ros2");
    let counts: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(py["counts"].clone()).unwrap();
    assert_eq!(counts, w.counts, "every message of every channel decoded");
    assert_eq!(counts.len(), 9);
    assert_eq!(
        py["statistics_message_count"].as_u64().unwrap(),
        w.counts.values().sum::<u64>()
    );
    for (topic, schema) in py["schemas"].as_object().unwrap() {
        let ch = recording::Channel::from_topic(topic).unwrap();
        assert_eq!(schema.as_str().unwrap(), ch.schema().name());
    }
    assert_eq!(py["metadata"]["fuser"]["filter"], "paper");
    assert_eq!(py["metadata"]["session"]["prefix"], "synthetic");

    let s0 = &w.samples[0];
    let imu = &py["first"]["/imu/data"];
    assert_eq!(imu["log_time"].as_u64().unwrap(), T0_NS);
    assert_eq!(imu["publish_time"].as_u64().unwrap(), s0.t_device_ns);
    let m = &imu["msg"];
    assert_eq!(m["header"]["frame_id"], "imu_link");
    // The live recorder stamps the standard messages with the measurement time on the
    // realtime clock (as it stood to the monotonic one when the file was written).
    let stamp_ns = m["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000
        + m["header"]["stamp"]["nanosec"].as_u64().unwrap();
    let expected_ns = s0
        .t_host_measured_ns
        .checked_add_signed(shared::time::realtime_minus_monotonic_ns())
        .unwrap();
    assert!(
        stamp_ns.abs_diff(expected_ns) < 10_000_000,
        "{stamp_ns} vs {expected_ns}"
    );
    assert_eq!(f(&m["orientation_covariance"][0]), -1.0);
    assert_eq!(f(&m["angular_velocity"]["x"]), s0.gyro_radps[0]);
    assert_eq!(f(&m["linear_acceleration"]["z"]), s0.acc_mps2[2]);

    let sample = &py["first"]["/imu/sample"]["msg"];
    assert_eq!(sample["seq"].as_u64().unwrap(), 0);
    assert_eq!(sample["t_host_ns"].as_u64().unwrap(), s0.t_host_ns);
    assert_eq!(
        sample["t_host_measured_ns"].as_u64().unwrap(),
        s0.t_host_measured_ns
    );
    assert_eq!(f(&sample["reference_q"][3]), s0.reference_q[3]);
    assert_eq!(
        sample["flags"].as_u64().unwrap(),
        u64::from(s0.flags.bits())
    );

    let reference = &py["first"]["/imu/reference"]["msg"];
    assert_eq!(reference["header"]["frame_id"], "world");
    assert_eq!(f(&reference["quaternion"]["w"]), s0.reference_q[0]);
    assert_eq!(f(&reference["quaternion"]["z"]), s0.reference_q[3]);
    assert_eq!(
        f(&py["first"]["/imu/mag"]["msg"]["magnetic_field"]["y"]),
        s0.mag_au[1]
    );

    let a0 = &w.attitudes[0];
    let q = &py["first"]["/attitude"]["msg"]["quaternion"];
    assert_eq!([f(&q["w"]), f(&q["x"]), f(&q["y"]), f(&q["z"])], a0.q);
    let pose = &py["first"]["/attitude/pose"]["msg"];
    assert_eq!(pose["header"]["frame_id"], "world");
    assert_eq!(f(&pose["pose"]["position"]["x"]), 0.0);
    assert_eq!(f(&pose["pose"]["orientation"]["w"]), a0.q[0]);

    let estimate = &py["first"]["/attitude/estimate"]["msg"];
    assert_eq!(estimate["seq"].as_u64().unwrap(), a0.seq);
    let o = &estimate["orientation"];
    assert_eq!([f(&o["w"]), f(&o["x"]), f(&o["y"]), f(&o["z"])], a0.q);
    assert_eq!(
        estimate["status"].as_u64().unwrap(),
        u64::from(a0.status.bits())
    );
    assert_eq!(
        estimate["t_host_read_ns"].as_u64().unwrap(),
        a0.t_host_read_ns
    );

    let al = w.attitudes.last().unwrap();
    let detail = &py["last"]["/attitude/detail"];
    assert_eq!(detail["sequence"].as_u64().unwrap(), al.seq);
    let d = &detail["msg"];
    assert_eq!(d["seq"].as_u64().unwrap(), al.seq);
    assert_eq!(f(&d["q_z"]), al.q[3]);
    assert_eq!(f(&d["yaw_rad"]), al.rpy_rad[2]);
    assert_eq!(f(&d["gyro_bias_radps"]["y"]), al.gyro_bias_radps[1]);
    assert_eq!(f(&d["covariance_diag"][5]), al.covariance_diag[5]);
    assert_eq!(d["status"].as_u64().unwrap(), u64::from(al.status.bits()));
    assert_eq!(
        d["t_host_publish_ns"].as_u64().unwrap(),
        al.t_host_publish_ns
    );

    let h0 = &w.health[0];
    let diag = &py["first"]["/diagnostics"]["msg"]["status"][0];
    assert_eq!(diag["name"], "attitude/imu-reader");
    assert_eq!(diag["hardware_id"], "testhost");
    let values: std::collections::BTreeMap<String, String> = diag["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|kv| {
            (
                kv["key"].as_str().unwrap().to_owned(),
                kv["value"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert_eq!(values["samples_in"], h0.samples_in.to_string());
    assert_eq!(values["pid"], h0.pid.to_string());
    assert_eq!(values["latency_p99_ns"], h0.latency_p99_ns.to_string());
}

#[test]
fn python_mcap_ros2_reads_the_offline_writer_output_as_the_mcap_crate_writer_output() {
    let Some(python) = reader_or_skip(
        "python_mcap_ros2_reads_the_offline_writer_output_as_the_mcap_crate_writer_output",
    ) else {
        return;
    };
    // GIVEN one session written by the offline writer and by the mcap crate's writer, with
    // chunks closing by size and by time
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(7);
    let samples: Vec<_> = (0..3000).map(|i| sample(i, &mut rng)).collect();
    let attitudes: Vec<_> = (0..3000).map(|i| attitude(i, &mut rng)).collect();
    let meta = [("fuser", [("filter".to_owned(), "paper".to_owned())].into())];
    let options = recording::RecorderOptions {
        chunk_size_bytes: 64 << 10,
        compression_level: 1,
        ..test_options()
    };
    let (old, new) = (dir.path().join("old.mcap"), dir.path().join("new.mcap"));
    recording::writer::write_session_with_mcap_writer(&old, &options, &meta, &samples, &attitudes)
        .unwrap();
    recording::write_session(&new, &options, &meta, &samples, &attitudes).unwrap();

    // WHEN Python decodes every message of both
    let (mut py_old, mut py_new) = (python_summary(python, &old), python_summary(python, &new));

    // THEN it finds the same header, counts, schemas, metadata and messages (all but the
    // writer's name)
    assert!(py_new["library"]
        .as_str()
        .unwrap()
        .starts_with("attitude-logger/"));
    for py in [&mut py_old, &mut py_new] {
        py.as_object_mut().unwrap().remove("library");
    }
    assert_eq!(py_new, py_old);
    assert_eq!(py_new["counts"]["/imu/sample"].as_u64().unwrap(), 3000);
    assert_eq!(
        py_new["statistics_message_count"].as_u64().unwrap(),
        3000 * 6 + 1500 + 1000
    );
}

#[test]
fn python_mcap_ros2_decodes_every_channel_of_a_default_compact_recording() {
    let Some(python) =
        reader_or_skip("python_mcap_ros2_decodes_every_channel_of_a_default_compact_recording")
    else {
        return;
    };
    // GIVEN a recording with the default (compact) channels, 1200 samples 2.5 ms apart
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("compact.mcap");
    let w = write_synthetic(&path, 1200, 2_500_000, &compact_options(), true);

    // WHEN Python decodes every message with the schemas stored in the file
    let py = python_summary(python, &path);

    // THEN it decodes every message of the four channels, and no other channel is there
    let counts: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(py["counts"].clone()).unwrap();
    assert_eq!(counts["/diagnostics"], w.counts["/diagnostics"]);
    assert_eq!(
        py["statistics_message_count"].as_u64().unwrap(),
        counts.values().sum::<u64>(),
        "every message of every channel decoded"
    );
    let topics: Vec<&str> = counts.keys().map(String::as_str).collect();
    assert_eq!(
        topics,
        [
            "/attitude/detail",
            "/attitude/estimate",
            "/attitude/pose",
            "/diagnostics",
            "/imu/sample"
        ]
    );
    // AND the samples and the estimates are at full rate, the pose at 50 Hz (every 20 ms of
    // device time: 3 s of samples give 150), the detail at 10 Hz and wherever the filter
    // starts over (these attitudes have random status bits)
    assert_eq!(counts["/imu/sample"], 1200);
    assert_eq!(counts["/attitude/estimate"], 1200);
    assert_eq!(counts["/attitude/pose"], 150);
    let starts_over = shared::AttitudeStatus::INITIALISED
        | shared::AttitudeStatus::RESET
        | shared::AttitudeStatus::NEW_SESSION;
    let mut last: Option<u64> = None;
    let details = w
        .attitudes
        .iter()
        .filter(|a| {
            let t = a.t_device_ns;
            let due = a.status.intersects(starts_over)
                || last.is_none_or(|l| t < l || t - l >= 100_000_000);
            if due {
                last = Some(t);
            }
            due
        })
        .count();
    assert!(details >= 30);
    assert_eq!(counts["/attitude/detail"], details as u64);
    let a0 = &w.attitudes[0];
    let pose = &py["first"]["/attitude/pose"]["msg"];
    assert_eq!(f(&pose["pose"]["orientation"]["w"]), a0.q[0]);
    let d = &py["first"]["/attitude/detail"]["msg"];
    assert_eq!(f(&d["yaw_rad"]), a0.rpy_rad[2]);
    assert_eq!(f(&d["covariance_diag"][2]), a0.covariance_diag[2]);
    let last = w.attitudes.last().unwrap();
    let e = &py["last"]["/attitude/estimate"]["msg"];
    assert_eq!(e["seq"].as_u64().unwrap(), last.seq);
    assert_eq!(f(&e["orientation"]["z"]), last.q[3]);
}
