//! The real `mti` source (serial code, session, decode) against the MTi emulator on a pty.

use imu_reader::mti::emulator::{Emulator, EmulatorConfig, Fault, SentMessage, StartState};
use imu_reader::mti::{MtiConfig, MtiError, MtiSource};
use imu_reader::source::{Next, Source};
use serialport::{SerialPort, TTYPort};
use shared::{Health, ImuSample, ProcessRole, SampleFlags};
use std::time::{Duration, Instant};
use xbus::Precision;

fn config(emu: &Emulator) -> MtiConfig {
    MtiConfig {
        port: emu.port().display().to_string(),
        ..MtiConfig::default()
    }
}

/// Reads `n` samples (with their `lost_before`) under a watchdog.
fn collect(source: &mut MtiSource, n: usize, watchdog: Duration) -> Vec<(ImuSample, u64)> {
    let start = Instant::now();
    let mut out = Vec::new();
    while out.len() < n {
        assert!(
            start.elapsed() < watchdog,
            "watchdog: {} of {n} samples",
            out.len()
        );
        match source.next_sample().expect("next sample") {
            Next::Sample {
                sample,
                lost_before,
            } => out.push((sample, lost_before)),
            Next::Pending => {}
            Next::End => break,
        }
    }
    out
}

fn f32_exact(v: [f64; 3]) -> [f64; 3] {
    v.map(|x| f64::from(x as f32))
}

/// The value a decoder gets back for `v` sent in `precision`.
fn quantised(v: f64, p: Precision) -> f64 {
    let mut b = [0u8; 8];
    xbus::number::write_real(&mut b, v, p, "test").expect("in range");
    xbus::number::read_real(&b, 0, p)
}

fn by_counter(sent: &[SentMessage], pc: u16, after: u64) -> &SentMessage {
    sent.iter()
        .find(|m| m.packet_counter == pc && m.index >= after)
        .expect("the emulator sent this counter")
}

#[test]
fn configures_the_device_and_reads_every_sample_with_the_exact_values_sent() {
    // GIVEN an emulated MTi-30 in config mode
    let emu = Emulator::start(EmulatorConfig::default()).expect("emulator");
    // WHEN the source configures it at 200 Hz and reads 100 samples
    let mut cfg = config(&emu);
    cfg.rate_hz = 200.0;
    let mut source = MtiSource::open(&cfg).expect("open");
    let setup = source.setup().expect("configured").clone();
    assert_eq!(setup.identity.product_code, "MTi-30-2A8G4");
    assert_eq!(setup.identity.device_id, 0x0370_0001);
    assert_eq!(setup.rate_hz, 200.0);
    let got = collect(&mut source, 100, Duration::from_secs(20));
    // THEN each one is what was sent, float32 exact, with nothing lost
    let sent = emu.sent();
    assert!(got.iter().all(|(_, lost)| *lost == 0));
    let mut mags = 0;
    for (s, _) in &got {
        let tick = s.t_device_ns / 100_000;
        let m = sent
            .iter()
            .find(|m| u64::from(m.sample_time_fine) == tick)
            .expect("sent at this time");
        assert!(m.delivered);
        let v = &m.values;
        assert_eq!(s.acc_mps2, f32_exact(v.acceleration_mps2.unwrap()));
        assert_eq!(s.gyro_radps, f32_exact(v.rate_of_turn_radps.unwrap()));
        let q = v.quaternion.unwrap().map(|x| f64::from(x as f32));
        assert_eq!(s.reference_q, q);
        assert_eq!(s.status_word, 3);
        assert!(s.has(SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::REFERENCE));
        if let Some(mag) = v.magnetic_field_au {
            assert_eq!(s.mag_au, f32_exact(mag));
            assert!(s.has(SampleFlags::MAG));
            mags += 1;
        } else {
            assert!(!s.has(SampleFlags::MAG));
        }
        assert!(s.t_host_ns > 0);
    }
    // magnetic field at 100 Hz of 200
    assert!((45..=55).contains(&mags), "{mags}");
    let described: std::collections::BTreeMap<_, _> = source.describe().into_iter().collect();
    assert_eq!(described["product_code"], "MTi-30-2A8G4");
    assert!(described["mag_unit"].contains("a.u."));
    assert!(described["output_configuration"].contains("0x4020@200"));
}

#[test]
fn garbage_bad_checksums_and_truncated_frames_are_counted_never_fatal() {
    let emu = Emulator::start(EmulatorConfig::default()).expect("emulator");
    let mut source = MtiSource::open(&config(&emu)).expect("open");
    collect(&mut source, 20, Duration::from_secs(20));
    // WHEN garbage, three bad checksums and a truncated frame arrive
    emu.inject(Fault::Garbage(300));
    emu.inject(Fault::BadChecksums(3));
    emu.inject(Fault::Truncate);
    let got = collect(&mut source, 60, Duration::from_secs(20));
    // THEN the four damaged messages are lost and counted, the stream goes on
    let lost: u64 = got.iter().map(|(_, l)| l).sum();
    assert_eq!(lost, 4, "{:?}", got.iter().map(|g| g.1).collect::<Vec<_>>());
    let mut h = Health::new(ProcessRole::ImuReader);
    source.report_health(&mut h);
    assert!(h.checksum_errors >= 3, "{h:?}");
    assert!(h.resyncs >= 1, "{h:?}");
    assert!(h.frames >= 80, "{h:?}");
}

#[test]
fn a_hang_up_is_survived_the_gap_counted_exactly_and_nothing_else_lost() {
    let emu = Emulator::start(EmulatorConfig::default()).expect("emulator");
    let mut source = MtiSource::open(&config(&emu)).expect("open");
    let before = collect(&mut source, 50, Duration::from_secs(20));
    emu.inject(Fault::HangUp {
        down_for: Duration::from_millis(400),
    });
    let after = collect(&mut source, 100, Duration::from_secs(30));
    assert_eq!(source.reconnects(), 1);
    // the one gap is exactly the messages the emulator generated but could not deliver
    let all: Vec<_> = before.iter().chain(&after).collect();
    let gaps: Vec<_> = all.iter().filter(|(_, l)| *l > 0).collect();
    assert_eq!(
        gaps.len(),
        1,
        "{:?}",
        all.iter().map(|g| g.1).collect::<Vec<_>>()
    );
    let sent = emu.sent();
    let first = all[0].0.t_device_ns;
    let last = all.last().unwrap().0.t_device_ns;
    let spanned = sent
        .iter()
        .filter(|m| {
            let t = u64::from(m.sample_time_fine) * 100_000;
            t >= first && t <= last
        })
        .count() as u64;
    assert_eq!(all.len() as u64 + gaps[0].1, spanned);
    // and it came back within 2 s of the port reappearing
    let back = emu.reopened()[0];
    let first_request = emu
        .requests()
        .into_iter()
        .find(|(t, _)| *t >= back)
        .expect("a request after the port came back")
        .0;
    assert!(first_request - back < Duration::from_secs(2));
}

#[test]
fn a_silent_port_is_a_no_answer_error_that_names_baud_rates_to_try() {
    let (_master, slave) = TTYPort::pair().expect("pty");
    let path = slave.name().expect("name");
    let cfg = MtiConfig {
        port: path,
        response_timeout_s: 0.3,
        ..MtiConfig::default()
    };
    let err = MtiSource::open(&cfg).unwrap_err();
    assert!(matches!(err, MtiError::NoAnswer { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("GoToConfig") && text.contains("921600"),
        "{text}"
    );
}

#[test]
fn a_missing_port_is_named_in_the_error() {
    let cfg = MtiConfig {
        port: "/nonexistent/ttyUSB7".into(),
        ..MtiConfig::default()
    };
    let err = MtiSource::open(&cfg).unwrap_err();
    assert!(
        err.to_string()
            .contains("/nonexistent/ttyUSB7 does not exist"),
        "{err}"
    );
}

#[test]
fn an_imu_only_model_is_not_asked_for_orientation() {
    let emu = Emulator::start(EmulatorConfig {
        product_code: "MTi-100-2A8G4".into(),
        has_orientation: false,
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let mut source = MtiSource::open(&config(&emu)).expect("open");
    let got = collect(&mut source, 10, Duration::from_secs(20));
    assert!(got.iter().all(|(s, _)| !s.has(SampleFlags::REFERENCE)));
}

#[test]
fn an_output_the_model_cannot_give_is_a_clear_device_error() {
    // A product code that promises orientation, a device that has none.
    let emu = Emulator::start(EmulatorConfig {
        has_orientation: false,
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let err = MtiSource::open(&config(&emu)).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("SetOutputConfiguration")
            && text.contains("0x21")
            && text.contains("invalid parameter"),
        "{text}"
    );
}

#[test]
fn every_number_format_the_device_sends_is_decoded() {
    for p in Precision::ALL {
        let emu = Emulator::start(EmulatorConfig {
            force_precision: Some(p),
            ..EmulatorConfig::default()
        })
        .expect("emulator");
        let mut source = MtiSource::open(&config(&emu)).expect("open");
        let got = collect(&mut source, 10, Duration::from_secs(20));
        let sent = emu.sent();
        for (s, _) in &got {
            let tick = s.t_device_ns / 100_000;
            let m = sent
                .iter()
                .find(|m| u64::from(m.sample_time_fine) == tick)
                .unwrap();
            assert_eq!(m.precision, p);
            let want = m.values.acceleration_mps2.unwrap().map(|v| quantised(v, p));
            assert_eq!(s.acc_mps2, want, "{p:?}");
        }
    }
}

#[test]
fn listening_only_decodes_a_preconfigured_stream_and_sends_nothing() {
    let emu = Emulator::start(EmulatorConfig {
        start: StartState::Measurement,
        force_precision: Some(Precision::Fp1632),
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let mut cfg = config(&emu);
    cfg.configure = false;
    let mut source = MtiSource::open(&cfg).expect("open");
    let got = collect(&mut source, 30, Duration::from_secs(20));
    let sent = emu.sent();
    for (s, _) in &got {
        let tick = s.t_device_ns / 100_000;
        let m = sent
            .iter()
            .find(|m| u64::from(m.sample_time_fine) == tick)
            .unwrap();
        let want = m
            .values
            .rate_of_turn_radps
            .unwrap()
            .map(|v| quantised(v, Precision::Fp1632));
        assert_eq!(s.gyro_radps, want);
    }
    assert!(got.iter().skip(1).all(|(_, l)| *l == 0));
    assert_eq!(emu.host_bytes(), 0);
    let _ = by_counter(&sent, 0, 0);
}

#[test]
fn a_legacy_device_is_configured_with_legacy_messages_and_its_mtdata_decoded() {
    let emu = Emulator::start(EmulatorConfig {
        product_code: "MTi-28A53G35".into(),
        legacy: true,
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let mut source = MtiSource::open(&config(&emu)).expect("open");
    let setup = source.setup().unwrap().clone();
    assert!(
        setup.outputs.describe().starts_with("legacy MTData"),
        "{setup:?}"
    );
    assert_eq!(setup.rate_hz, 100.0);
    let got = collect(&mut source, 20, Duration::from_secs(20));
    let sent = emu.sent();
    for (i, (s, lost)) in got.iter().enumerate() {
        assert_eq!(*lost, 0, "sample {i}");
        // legacy device time: sample counter × 10 ms
        let pc = ((s.t_device_ns / 10_000_000) % 65_536) as u16;
        let m = by_counter(&sent, pc, 0);
        assert_eq!(s.acc_mps2, f32_exact(m.values.acceleration_mps2.unwrap()));
        assert!(
            s.has(SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::MAG | SampleFlags::REFERENCE)
        );
    }
}

#[test]
fn a_streaming_device_is_brought_into_config_mode_and_configured() {
    // GIVEN a device already measuring (GoToConfig must be sent while data streams)
    let emu = Emulator::start(EmulatorConfig {
        start: StartState::Measurement,
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    std::thread::sleep(Duration::from_millis(200));
    let mut source = MtiSource::open(&config(&emu)).expect("open");
    let got = collect(&mut source, 10, Duration::from_secs(20));
    // THEN the first sample after configuration has nothing lost before it
    assert_eq!(got[0].1, 0);
    assert!(emu
        .requests()
        .iter()
        .any(|(_, m)| *m == xbus::mid::GO_TO_CONFIG));
}

#[test]
fn a_device_that_just_woke_up_is_kept_in_config_mode() {
    let emu = Emulator::start(EmulatorConfig {
        start: StartState::WakeUp,
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let mut source = MtiSource::open(&config(&emu)).expect("open");
    assert!(emu
        .requests()
        .iter()
        .any(|(_, m)| *m == xbus::mid::WAKE_UP_ACK || *m == xbus::mid::GO_TO_CONFIG));
    let got = collect(&mut source, 5, Duration::from_secs(20));
    assert_eq!(got.len(), 5);
}
