//! The logger service in-process: real iceoryx2, a publisher in the test, a stop flag instead
//! of a signal.

use logger::service::{run_until, Config, StopCause};
use shared::ipc::{Pipeline, Topic};
use shared::{Attitude, CommonConfig, FlowMode, Health, ImuSample, ProcessRole, SessionInfo};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Sample `i`, with values that tell samples apart (the recording crate's tests check the
/// encoding bit for bit; here what matters is that every sample received is written).
fn sample(i: u64) -> ImuSample {
    let x = i as f64;
    ImuSample {
        seq: i,
        t_device_ns: 5_000_000 + i * 2_500_000,
        t_host_ns: 90_000_000_000 + i * 2_500_123,
        acc_mps2: [x * 1e-3, -x * 1e-3, 9.81],
        gyro_radps: [x * 1e-5, 0.0, -x * 1e-5],
        ..ImuSample::default()
    }
}

fn attitude(i: u64) -> Attitude {
    Attitude {
        seq: i,
        t_device_ns: 5_000_000 + i * 2_500_000,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Attitude::default()
    }
}

#[test]
fn run_until_records_everything_published_and_finishes_the_file_when_stopped() {
    // GIVEN a logger running in a thread, in its own domain
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("live.mcap");
    let common = CommonConfig {
        prefix: format!("logtest{}", std::process::id()),
        flow: FlowMode::AsFastAsPossible,
        ..CommonConfig::default()
    };
    let cfg = Config {
        output: output.clone(),
        sync_each_chunk: false,
        ..Config::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let logger = {
        let (common, cfg, stop) = (common.clone(), cfg.clone(), Arc::clone(&stop));
        std::thread::spawn(move || run_until(&common, &cfg, &stop))
    };

    // WHEN a reader and a fuser stand-in publish 500 samples and attitudes (with one gap),
    // a session info and a health report
    let pipeline = Pipeline::open_named("testpub", &common).unwrap();
    let imu = pipeline.publisher::<ImuSample>(Topic::Imu).unwrap();
    let att = pipeline.publisher::<Attitude>(Topic::Attitude).unwrap();
    let session = pipeline.publisher::<SessionInfo>(Topic::Session).unwrap();
    let health = pipeline.publisher::<Health>(Topic::Health).unwrap();
    let wait = Duration::from_secs(20);
    imu.wait_for_subscribers(&pipeline, 1, wait).unwrap();
    att.wait_for_subscribers(&pipeline, 1, wait).unwrap();
    session.wait_for_subscribers(&pipeline, 1, wait).unwrap();
    health.wait_for_subscribers(&pipeline, 1, wait).unwrap();
    session
        .publish(SessionInfo::new(ProcessRole::ImuReader, r#"{"source":"synthetic"}"#).unwrap())
        .unwrap();
    let mut sent = Vec::new();
    for i in (0..501u64).filter(|i| *i != 100) {
        let s = sample(i);
        imu.publish(s).unwrap();
        let mut a = attitude(i);
        a.t_host_publish_ns = shared::time::monotonic_ns();
        att.publish(a).unwrap();
        sent.push(s);
    }
    health.publish(Health::new(ProcessRole::Fuser)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    let report = logger.join().unwrap().unwrap();

    // THEN the report and the file hold all of it
    assert_eq!(report.stop, StopCause::StopFlag);
    assert_eq!(report.imu_received, 500);
    assert_eq!(report.attitudes_received, 500);
    assert_eq!((report.imu_gaps, report.imu_lost), (1, 1));
    assert_eq!((report.attitude_gaps, report.attitude_lost), (1, 1));
    assert_eq!(report.health_received, 1);
    assert!(report.health_published >= 1);
    let r = recording::read_recording(&output).unwrap();
    assert!(r.complete, "{:?}", r.note);
    assert_eq!(r.samples, sent);
    assert_eq!(r.attitudes.len(), 500);
    assert_eq!(r.metadata["imu-reader"]["source"], "synthetic");
    assert_eq!(r.metadata["session"]["prefix"], common.prefix);
    let fuser = r
        .health
        .iter()
        .filter(|h| h.role == ProcessRole::Fuser as u32)
        .count();
    assert_eq!(fuser, 1);
    let own: Vec<&Health> = r
        .health
        .iter()
        .filter(|h| h.role == ProcessRole::Logger as u32)
        .collect();
    let last = own.last().unwrap();
    assert_eq!(last.final_report, 1);
    assert_eq!((last.gaps, last.lost_samples, last.overruns), (1, 1, 1));
    assert_eq!(last.samples_in, 500 + 500 + 1 + 1);
    assert_eq!(r.counts["/diagnostics"], 1 + own.len() as u64);
}
