//! The `mti` source end to end: the real `attitude` binary against the MTi emulator on a pty,
//! through the real serial code; and `attitude import xbus` on the real captures.

use crate::util::*;
use imu_reader::mti::emulator::{
    Delivery, Emulator, EmulatorConfig, Fault, SentMessage, StartState,
};
use recording::Recording;
use shared::{Health, ImuSample, ProcessRole, SampleFlags};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};
use xbus::{data_id, messages::OutputConfigEntry, Precision};

fn port(emu: &Emulator) -> String {
    emu.port().display().to_string()
}

const WATCHDOG: Duration = Duration::from_secs(60);

/// An emulated MTi, started with `config`.
fn emulator(config: EmulatorConfig) -> Emulator {
    Emulator::start(config).expect("emulator")
}

/// `attitude run --source mti --port <the emulator's> ARGS… -o OUTPUT`, which must succeed:
/// the recording it wrote.
fn run_on(sb: &Sandbox, emu: &Emulator, args: &[&str], output: &str) -> Recording {
    let port = port(emu);
    let mut all = vec!["run", "--source", "mti", "--port", &port];
    all.extend_from_slice(args);
    sb.run_recording(&all, output, WATCHDOG).1
}

/// `attitude import xbus INPUT -o OUTPUT`, which must succeed: its output and recording.
fn import_xbus(sb: &Sandbox, input: &Path, output: &str) -> (Output, Recording) {
    let input = input.to_str().expect("a UTF-8 path");
    sb.run_recording(&["import", "xbus", input], output, WATCHDOG)
}

fn f32_exact<const N: usize>(v: [f64; N]) -> [f64; N] {
    v.map(|x| f64::from(x as f32))
}

fn quantised<const N: usize>(v: [f64; N], p: Precision) -> [f64; N] {
    v.map(|x| {
        let mut b = [0u8; 8];
        xbus::number::write_real(&mut b, x, p, "test").expect("in range");
        xbus::number::read_real(&b, 0, p)
    })
}

/// The message the emulator sent at a sample's device time.
fn sent_at<'a>(sent: &'a [SentMessage], s: &ImuSample) -> &'a SentMessage {
    let tick = s.t_device_ns / 100_000;
    sent.iter()
        .find(|m| u64::from(m.sample_time_fine) == tick)
        .unwrap_or_else(|| panic!("nothing was sent at tick {tick}"))
}

fn final_reader_health(rec: &Recording) -> Health {
    *rec.health
        .iter()
        .rfind(|h| h.role == ProcessRole::ImuReader as u32 && h.final_report == 1)
        .expect("the reader's final health report")
}

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("xbus/tests/data")
        .join(rel)
}

#[test]
fn run_on_an_emulated_mti_records_every_sample_sent_with_its_exact_values() {
    // GIVEN an emulated MTi-30 that will send 300 messages once measuring
    let sb = Sandbox::new("mtirun");
    let emu = emulator(EmulatorConfig {
        max_messages: Some(300),
        ..EmulatorConfig::default()
    });
    // WHEN the pipeline configures it at 100 Hz and records for 5 s
    let rec = run_on(&sb, &emu, &["--rate", "100", "--duration", "5"], "s.mcap");
    // THEN the recording has all 300, in order, no gap, float32-exact
    assert!(rec.complete);
    let sent = emu.sent();
    assert_eq!(sent.len(), 300);
    assert!(sent.iter().all(|m| m.delivered));
    assert_eq!(rec.samples.len(), 300);
    for (i, (s, m)) in rec.samples.iter().zip(&sent).enumerate() {
        assert_eq!(s.seq, i as u64);
        assert_eq!(s.t_device_ns, u64::from(m.sample_time_fine) * 100_000);
        let v = &m.values;
        assert_eq!(s.acc_mps2, f32_exact(v.acceleration_mps2.unwrap()));
        assert_eq!(s.gyro_radps, f32_exact(v.rate_of_turn_radps.unwrap()));
        assert_eq!(s.mag_au, f32_exact(v.magnetic_field_au.unwrap()));
        assert_eq!(s.reference_q, f32_exact(v.quaternion.unwrap()));
        assert_eq!(s.status_word, 3);
        assert!(
            s.has(SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::MAG | SampleFlags::REFERENCE)
        );
    }
    assert_eq!(rec.attitudes.len(), 300);
    // (The default, compact channels: the field and the reference are in /imu/sample.)
    assert_eq!(rec.counts.get("/imu/sample"), Some(&300));
    let h = final_reader_health(&rec);
    assert_eq!(
        (h.gaps, h.lost_samples, h.checksum_errors, h.reconnects),
        (0, 0, 0, 0)
    );
    assert!(h.frames >= 300);
    // AND the session metadata says which device and outputs, and the mag unit
    let meta = &rec.metadata["imu-reader"];
    assert_eq!(meta["source"], "mti");
    assert_eq!(meta["product_code"], "MTi-30-2A8G4");
    assert_eq!(meta["device_id"], "03700001");
    assert_eq!(meta["firmware"], "1.8.2 build 37 rev 70964");
    assert!(
        meta["output_configuration"].contains("0x2010@100"),
        "{meta:?}"
    );
    assert!(meta["mag_unit"].starts_with("a.u."));
}

#[test]
fn a_hang_up_mid_run_is_reconnected_within_two_seconds_and_only_the_gap_is_lost() {
    // GIVEN an emulated MTi sending 500 messages at 100 Hz
    let sb = Sandbox::new("mtihangup");
    let emu = emulator(EmulatorConfig {
        max_messages: Some(500),
        ..EmulatorConfig::default()
    });
    let child = sb
        .command(&[
            "run",
            "--source",
            "mti",
            "--port",
            &port(&emu),
            "--rate",
            "100",
            "--duration",
            "8",
            "--output",
            "h.mcap",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // WHEN the port hangs up for 0.6 s after 1.5 s of data
    let start = Instant::now();
    while emu.generated() < 150 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "watchdog: the stream never started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    emu.inject(Fault::HangUp {
        down_for: Duration::from_millis(600),
    });
    let out = wait_output(child, WATCHDOG);
    assert_success(&out);
    // THEN the reader came back within 2 s of the port reappearing
    let back = emu.reopened()[0];
    let first_request = emu
        .requests()
        .into_iter()
        .find(|(t, _)| *t >= back)
        .expect("the reader talked to the new port")
        .0;
    assert!(first_request - back < Duration::from_secs(2));
    // AND the recording has one gap, exactly the messages that never reached the reader,
    // from the first message to the last
    let rec = sb.read_recording("h.mcap");
    let sent = emu.sent();
    assert_eq!(sent.len(), 500);
    let s = &rec.samples;
    assert_eq!(sent_at(&sent, &s[0]).index, 0);
    assert_eq!(sent_at(&sent, s.last().unwrap()).index, 499);
    let jumps: Vec<_> = s.windows(2).filter(|w| w[1].seq != w[0].seq + 1).collect();
    assert_eq!(jumps.len(), 1, "one gap");
    let (a, b) = (sent_at(&sent, &jumps[0][0]), sent_at(&sent, &jumps[0][1]));
    assert_eq!(jumps[0][1].seq - jumps[0][0].seq - 1, b.index - a.index - 1);
    assert_eq!(s.len() as u64 + (b.index - a.index - 1), 500);
    for x in s {
        let m = sent_at(&sent, x);
        assert_eq!(x.acc_mps2, f32_exact(m.values.acceleration_mps2.unwrap()));
    }
    let h = final_reader_health(&rec);
    assert_eq!((h.reconnects, h.gaps), (1, 1));
    assert_eq!(h.lost_samples, b.index - a.index - 1);
}

#[test]
fn a_missing_port_is_a_clear_error() {
    let sb = Sandbox::new("mtimissing");
    let out = sb.run(
        &[
            "imu-reader",
            "--source",
            "mti",
            "--port",
            "/nonexistent/ttyUSB9",
        ],
        Duration::from_secs(30),
    );
    // Exit 5: an input no retry can fix (a supervisor does not restart it).
    assert_eq!(out.status.code(), Some(i32::from(shared::exit::INPUT)));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("serial port /nonexistent/ttyUSB9 does not exist"),
        "{err}"
    );
}

#[test]
fn no_configure_decodes_a_preconfigured_fp1632_ned_stream_and_sends_nothing() {
    // GIVEN a device someone set up with MT Manager: fp16.32 reals, quaternion in NED, streaming
    let sb = Sandbox::new("mtinoconf");
    let e = |data_id, freq_hz| OutputConfigEntry { data_id, freq_hz };
    let emu = emulator(EmulatorConfig {
        start: StartState::Measurement,
        outputs: vec![
            e(data_id::PACKET_COUNTER, 0xFFFF),
            e(data_id::SAMPLE_TIME_FINE, 0xFFFF),
            e(data_id::ACCELERATION | 0x2, 100),
            e(data_id::RATE_OF_TURN | 0x2, 100),
            e(data_id::QUATERNION | 0x4 | 0x2, 100),
        ],
        max_messages: Some(150),
        ..EmulatorConfig::default()
    });
    // WHEN the pipeline only listens
    let rec = run_on(&sb, &emu, &["--no-configure", "--duration", "3"], "n.mcap");
    // THEN it recorded the whole stream, values as sent, quaternion turned into ENU
    let sent = emu.sent();
    assert_eq!(rec.samples.len(), sent.len());
    for (i, (s, m)) in rec.samples.iter().zip(&sent).enumerate() {
        assert_eq!(s.seq, i as u64);
        assert_eq!(
            s.acc_mps2,
            quantised(m.values.acceleration_mps2.unwrap(), Precision::Fp1632)
        );
        let q = m.values.quaternion.unwrap();
        for k in 0..4 {
            assert!(
                (s.reference_q[k] - q[k]).abs() < 1e-8,
                "{:?} vs {q:?}",
                s.reference_q
            );
        }
        assert!(!s.has(SampleFlags::MAG | SampleFlags::STATUS));
    }
    // AND it never wrote to the device
    assert_eq!(emu.host_bytes(), 0);
    assert_eq!(rec.metadata["imu-reader"]["configured"], "false");
}

#[test]
fn import_xbus_turns_a_real_capture_into_a_recording_with_the_golden_values() {
    // GIVEN einride set 1 (MTi-G-710, float32; 100 messages, 4 of them GNSS only)
    let sb = Sandbox::new("mtiimport");
    let (_, rec) = import_xbus(&sb, &fixture("einride-mti-g-710/1/output.bin"), "i.mcap");
    assert!(rec.complete);
    assert_eq!(rec.samples.len(), 96);
    // THEN the first sample is the golden first message: PacketCounter 43398, STF 51703123
    let first = &rec.samples[0];
    assert_eq!(first.t_device_ns, 51_703_123 * 100_000);
    assert_eq!(
        first.acc_mps2,
        f32_exact([
            -0.017374228686094284,
            -7.255744934082031,
            -1.209552526473999
        ])
    );
    assert_eq!(
        first.gyro_radps,
        f32_exact([
            -0.002965700812637806,
            0.0022035164292901754,
            0.0017225710907950997
        ])
    );
    assert_eq!(first.status_word, 0b00000001100000000000000000000111);
    // AND the GNSS-only messages are not samples, and not gaps
    assert!(rec.samples.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    let h = final_reader_health(&rec);
    assert_eq!((h.frames, h.checksum_errors, h.gaps), (100, 0, 0));
    assert!(rec.metadata["imu-reader"]["mag_unit"].starts_with("a.u."));
    assert_eq!(rec.counts.get("/imu/sample"), Some(&96));
}

#[test]
fn import_xbus_skips_an_mtb_header_and_a_truncated_tail() {
    // GIVEN the wartek69 stream (junk, 42 frames, a truncated frame) behind a fake .mtb header
    // with stray preambles
    let sb = Sandbox::new("mtimtb");
    let mut bytes = b"MT Manager log file, version 4\0".to_vec();
    bytes.extend((0..200u32).map(|i| if i % 9 == 0 { 0xFA } else { (i * 37) as u8 }));
    bytes.extend(std::fs::read(fixture("wartek69-chunked/large_dump_chunked_stream.bin")).unwrap());
    let input = sb.path("log.mtb");
    std::fs::write(&input, &bytes).unwrap();
    let (out, rec) = import_xbus(&sb, &input, "w.mcap");
    // THEN all 42 (Euler orientation + DeltaV) become samples with a reference orientation
    assert_eq!(rec.samples.len(), 42);
    assert!(rec.samples.iter().all(|s| s.has(SampleFlags::REFERENCE)));
    let h = final_reader_health(&rec);
    assert_eq!((h.frames, h.checksum_errors, h.gaps), (42, 0, 0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("42 samples"), "{stdout}");
}

#[test]
fn import_xbus_of_a_file_without_frames_says_so() {
    let sb = Sandbox::new("mtinoframes");
    let input = sb.path("junk.bin");
    std::fs::write(&input, [0u8; 64]).unwrap();
    let out = sb.run(
        &["import", "xbus", input.to_str().unwrap(), "-o", "x.mcap"],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("holds no MTi samples"), "{err}");
}

/// Errors of the samples' measurement times against the emulator's true ones, for the samples
/// measured `settle_s` or more after `from_ns` (host monotonic): (the estimate's, the arrival
/// time's), ns, once the smallest delay among them (the constant no estimator can observe) is
/// removed; and that smallest delay.
fn measurement_errors(
    samples: &[ImuSample],
    sent: &[SentMessage],
    from_ns: u64,
    settle_s: f64,
) -> (Vec<f64>, Vec<f64>, u64) {
    let after = from_ns + (settle_s * 1e9) as u64;
    let pairs: Vec<(&ImuSample, u64)> = samples
        .iter()
        .map(|s| (s, sent_at(sent, s).t_measured_host_ns))
        .filter(|(_, truth)| *truth >= after)
        .collect();
    let min_delay = pairs
        .iter()
        .map(|(s, truth)| s.t_host_ns.saturating_sub(*truth))
        .min()
        .expect("samples after the settling time");
    let err = |t: u64, truth: u64| t as f64 - truth as f64 - min_delay as f64;
    let est = pairs
        .iter()
        .map(|(s, truth)| err(s.t_host_measured_ns, *truth))
        .collect();
    let arrival = pairs
        .iter()
        .map(|(s, truth)| err(s.t_host_ns, *truth))
        .collect();
    (est, arrival, min_delay)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn abs_p99(v: &[f64]) -> f64 {
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(f64::total_cmp);
    a[((a.len() as f64 * 0.99).ceil() as usize).clamp(1, a.len()) - 1]
}

/// Held by the tests that measure the clock sync against the emulator's truth, so that their
/// emulators (each polling its pty every 200 µs) do not load the machine for one another.
pub static CLOCK_TIMING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// [`CLOCK_TIMING`], whether or not a test that held it failed.
pub fn clock_timing() -> std::sync::MutexGuard<'static, ()> {
    CLOCK_TIMING.lock().unwrap_or_else(|p| p.into_inner())
}

/// An emulated MTi whose clock runs `skew_ppm` off, behind a 16 ms latency timer.
pub fn bursty_emulator(skew_ppm: f64) -> Emulator {
    emulator(EmulatorConfig {
        clock_skew_ppm: skew_ppm,
        delivery: Delivery::LatencyTimer(Duration::from_millis(16)),
        ..EmulatorConfig::default()
    })
}

fn assert_follows_the_truth(rec: &Recording, sent: &[SentMessage], from_ns: u64, what: &str) {
    let (est, arrival, min_delay) = measurement_errors(&rec.samples, sent, from_ns, 10.0);
    let (rms_est, p99_est, rms_arrival) = (rms(&est), abs_p99(&est), rms(&arrival));
    eprintln!(
        "{what}: {} samples, constant delay {min_delay} ns, estimate {rms_est:.0} ns RMS \
         {p99_est:.0} ns p99, arrival {rms_arrival:.0} ns RMS",
        est.len()
    );
    assert!(est.len() > 1000, "{what}: {} samples", est.len());
    assert!(
        min_delay < 2_000_000,
        "{what}: constant delay {min_delay} ns"
    );
    assert!(rms_est <= 100_000.0, "{what}: {rms_est} ns RMS");
    assert!(p99_est <= 250_000.0, "{what}: {p99_est} ns p99");
    assert!(
        rms_arrival > 1_000_000.0,
        "{what}: arrival {rms_arrival} ns RMS"
    );
}

#[test]
fn measurement_times_follow_a_fast_device_clock_behind_a_16_ms_latency_timer() {
    // GIVEN an MTi at 400 Hz whose clock runs 100 ppm fast, delivering in 16 ms bursts
    let _timing = clock_timing();
    let sb = Sandbox::new("mticlockfast");
    let emu = bursty_emulator(100.0);
    // WHEN the pipeline records it for 14 s
    let rec = run_on(&sb, &emu, &["--rate", "400", "--duration", "14"], "c.mcap");
    // THEN after 10 s every sample's measurement time is within 100 µs RMS, 250 µs p99 of
    // the truth (and the arrival time is milliseconds off)
    let sent = emu.sent();
    let first = sent_at(&sent, &rec.samples[0]).t_measured_host_ns;
    assert_follows_the_truth(&rec, &sent, first, "+100 ppm");
    assert!(rec.samples[..400]
        .iter()
        .all(|s| s.has(SampleFlags::TIME_UNSYNCED)));
    assert!(rec.samples[10 * 400..]
        .iter()
        .all(|s| !s.has(SampleFlags::TIME_UNSYNCED)));
    // AND the reader's report says so: skew, jitter up to the timer's period, converged
    let h = final_reader_health(&rec);
    assert_eq!(h.clock_sync, shared::ClockSyncReport::CONVERGED);
    assert!(
        (h.clock_skew_ppb - 100_000).abs() < 50_000,
        "{} ppb",
        h.clock_skew_ppb
    );
    let p99: Vec<u64> = rec
        .health
        .iter()
        .filter(|h| h.role == ProcessRole::ImuReader as u32)
        // (The final report's interval may be empty.)
        .filter(|h| h.clock_sync == shared::ClockSyncReport::CONVERGED && h.final_report == 0)
        .map(|h| h.clock_jitter_p99_ns)
        .collect::<Vec<_>>();
    assert!(!p99.is_empty());
    assert!(
        p99.iter().all(|&p| p > 8_000_000 && p < 40_000_000),
        "{p99:?} ns"
    );
}

#[test]
fn measurement_times_follow_a_slow_device_clock_again_after_a_reconnect() {
    // GIVEN an MTi at 400 Hz whose clock runs 150 ppm slow, delivering in 16 ms bursts
    let _timing = clock_timing();
    let sb = Sandbox::new("mticlockslow");
    let emu = bursty_emulator(-150.0);
    let port = port(&emu);
    let child = sb
        .command(&[
            "run",
            "--source",
            "mti",
            "--port",
            &port,
            "--rate",
            "400",
            "--duration",
            "17",
            "--output",
            "r.mcap",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // WHEN the port hangs up for 0.3 s after 2 s of data
    let start = Instant::now();
    while emu.generated() < 800 {
        assert!(
            start.elapsed() < WATCHDOG,
            "watchdog: the stream never started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    emu.inject(Fault::HangUp {
        down_for: Duration::from_millis(300),
    });
    let out = wait_output(child, WATCHDOG);
    assert_success(&out);
    // THEN 10 s after the reconnect the measurement times follow the truth again
    let rec = sb.read_recording("r.mcap");
    let sent = emu.sent();
    let jump = rec
        .samples
        .windows(2)
        .find(|w| w[1].seq != w[0].seq + 1)
        .expect("the gap of the hang-up");
    let reconnected = sent_at(&sent, &jump[1]).t_measured_host_ns;
    assert!(
        jump[1].has(SampleFlags::TIME_UNSYNCED),
        "a new session starts over"
    );
    assert_follows_the_truth(&rec, &sent, reconnected, "-150 ppm after a reconnect");
    let h = final_reader_health(&rec);
    assert_eq!(h.reconnects, 1);
    assert!(h.clock_restarts >= 1, "{h:?}");
    assert!(
        (h.clock_skew_ppb + 150_000).abs() < 50_000,
        "{} ppb",
        h.clock_skew_ppb
    );
}
