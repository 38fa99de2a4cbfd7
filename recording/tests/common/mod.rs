//! Synthetic pipeline data and helpers shared by the recording crate's integration tests.
#![allow(dead_code)]

use recording::{Recorder, RecorderOptions};
use shared::{Attitude, AttitudeStatus, Health, ImuSample, ProcessRole, SampleFlags, SessionInfo};
use std::collections::BTreeMap;
use std::path::Path;

/// Log time of the first message: 2023-11-14T22:13:20Z.
pub const T0_NS: u64 = 1_700_000_000_000_000_000;

/// A deterministic xorshift generator, so failures reproduce.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }
    /// Uniform in [-1, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// Sample `i`: every other one with a reference, every third with magnetometer; sample 17 holds
/// IEEE special values (NaN payload, ±inf, -0).
pub fn sample(i: u64, rng: &mut Rng) -> ImuSample {
    let mut flags = SampleFlags::ACC | SampleFlags::GYRO | SampleFlags::TEMPERATURE;
    if i.is_multiple_of(2) {
        flags |= SampleFlags::REFERENCE;
    }
    if i.is_multiple_of(3) {
        flags |= SampleFlags::MAG;
    }
    let mut s = ImuSample {
        seq: i,
        t_device_ns: 5_000_000 + i * 2_500_000,
        t_host_ns: 90_000_000_000 + i * 2_500_123,
        acc_mps2: [rng.unit(), rng.unit(), 9.81 + rng.unit() * 0.1],
        gyro_radps: [rng.unit() * 0.01, rng.unit() * 0.01, rng.unit() * 0.01],
        mag_au: [rng.unit(), rng.unit(), rng.unit()],
        reference_q: [0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt() + rng.unit() * 1e-9],
        temperature_c: 25.0 + rng.unit(),
        status_word: (i as u32).wrapping_mul(2_654_435_761),
        flags,
        t_host_measured_ns: 90_000_000_000 + i * 2_500_123 - 1_234_567,
    };
    if i == 17 {
        s.acc_mps2 = [f64::from_bits(0x7ff8_dead_beef_0001), f64::INFINITY, -0.0];
        s.temperature_c = f64::NEG_INFINITY;
    }
    s
}

/// The attitude for sample `i`.
pub fn attitude(i: u64, rng: &mut Rng) -> Attitude {
    Attitude {
        seq: i,
        t_device_ns: 5_000_000 + i * 2_500_000,
        t_host_read_ns: 90_000_000_000 + i * 2_500_123,
        t_host_publish_ns: 90_000_050_000 + i * 2_500_123,
        q: [
            1.0 - 1e-6 * rng.unit().abs(),
            rng.unit() * 1e-3,
            rng.unit() * 1e-3,
            rng.unit(),
        ],
        rpy_rad: [rng.unit(), rng.unit() * 0.5, rng.unit() * 3.0],
        gyro_bias_radps: [rng.unit() * 1e-4, rng.unit() * 1e-4, -0.0],
        covariance_diag: [1e-4, 2e-4, 3e-4, 1e-8, 2e-8, 3e-8],
        status: AttitudeStatus::from_bits_retain((i % 64) as u32),
        vibration_mps2: rng.unit().abs() as f32,
    }
}

/// A health report of `role` number `k`.
pub fn health(role: ProcessRole, k: u64) -> Health {
    let mut h = Health::new(role);
    h.pid = 4000 + role as u32;
    h.t_host_ns = 91_000_000_000 + k * 1_000_000_000;
    h.samples_in = k * 400;
    h.samples_out = k * 399;
    h.gaps = k / 2;
    h.lost_samples = k;
    h.checksum_errors = k / 3;
    h.latency_p50_ns = 40_000 + k;
    h.latency_p99_ns = 90_000 + k;
    h.latency_max_ns = 200_000 + k;
    h
}

/// What [`write_synthetic`] wrote.
#[derive(Debug, Default)]
pub struct Written {
    pub samples: Vec<ImuSample>,
    pub attitudes: Vec<Attitude>,
    pub health: Vec<Health>,
    /// Log time of each sample (its attitude follows 100 µs later).
    pub sample_log_times: Vec<u64>,
    pub counts: BTreeMap<String, u64>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Writes `n` samples `period_ns` apart in log time, each followed by its attitude, a health
/// report of each process every 400 samples, session metadata at the start; finishes the file
/// when `finish`.
pub fn write_synthetic(
    path: &Path,
    n: u64,
    period_ns: u64,
    options: &RecorderOptions,
    finish: bool,
) -> Written {
    let mut rng = Rng::new(0x5eed_1234);
    let mut rec = Recorder::create(path, options).unwrap();
    let mut w = Written::default();
    let session: BTreeMap<String, String> = [
        ("logger_version".to_owned(), "test".to_owned()),
        ("prefix".to_owned(), "synthetic".to_owned()),
    ]
    .into();
    rec.write_metadata("session", session.clone()).unwrap();
    w.metadata.insert("session".to_owned(), session);
    let info = SessionInfo::new(
        ProcessRole::Fuser,
        r#"{"filter":"paper","rate_hz":400,"q_gyro":1e-6}"#,
    )
    .unwrap();
    rec.write_session_info(&info).unwrap();
    w.metadata.insert(
        "fuser".to_owned(),
        [
            ("filter".to_owned(), "paper".to_owned()),
            ("rate_hz".to_owned(), "400".to_owned()),
            ("q_gyro".to_owned(), "1e-6".to_owned()),
        ]
        .into(),
    );
    let mut bump = |topic: &str| *w.counts.entry(topic.to_owned()).or_insert(0) += 1;
    for i in 0..n {
        let t = T0_NS + i * period_ns;
        let s = sample(i, &mut rng);
        rec.write_imu(&s, t).unwrap();
        bump("/imu/data");
        bump("/imu/sample");
        if s.has(SampleFlags::REFERENCE) {
            bump("/imu/reference");
        }
        if s.has(SampleFlags::MAG) {
            bump("/imu/mag");
        }
        let a = attitude(i, &mut rng);
        rec.write_attitude(&a, t + 100_000).unwrap();
        bump("/attitude");
        bump("/attitude/pose");
        bump("/attitude/estimate");
        bump("/attitude/detail");
        w.samples.push(s);
        w.sample_log_times.push(t);
        w.attitudes.push(a);
        if i % 400 == 399 {
            for role in [
                ProcessRole::ImuReader,
                ProcessRole::Fuser,
                ProcessRole::Logger,
            ] {
                let h = health(role, i / 400);
                rec.write_health(&h, t + 200_000).unwrap();
                bump("/diagnostics");
                w.health.push(h);
            }
        }
    }
    if finish {
        rec.finish().unwrap();
    } else {
        // Simulate SIGKILL: no summary. Leak the recorder so Drop cannot finish the file.
        rec.flush().unwrap();
        std::mem::forget(rec);
    }
    w
}

/// Bit patterns of every field, so NaN payloads compare exactly.
pub fn sample_bits(s: &ImuSample) -> Vec<u64> {
    let mut v = vec![s.seq, s.t_device_ns, s.t_host_ns, s.t_host_measured_ns];
    for a in [&s.acc_mps2[..], &s.gyro_radps, &s.mag_au, &s.reference_q] {
        v.extend(a.iter().map(|x| x.to_bits()));
    }
    v.extend([
        s.temperature_c.to_bits(),
        u64::from(s.status_word),
        u64::from(s.flags.bits()),
    ]);
    v
}

/// Bit patterns of every field of an attitude.
pub fn attitude_bits(a: &Attitude) -> Vec<u64> {
    let mut v = vec![a.seq, a.t_device_ns, a.t_host_read_ns, a.t_host_publish_ns];
    for x in [&a.q[..], &a.rpy_rad, &a.gyro_bias_radps, &a.covariance_diag] {
        v.extend(x.iter().map(|x| x.to_bits()));
    }
    v.extend([
        u64::from(a.status.bits()),
        u64::from(a.vibration_mps2.to_bits()),
    ]);
    v
}

/// Options for tests: no fsync (tmpfs, speed).
/// Every channel at full rate (the `ros` profile), so the tests see every encoder.
pub fn test_options() -> RecorderOptions {
    RecorderOptions {
        sync_each_chunk: false,
        hardware_id: "testhost".to_owned(),
        plan: recording::ChannelPlan::everything(),
        ..RecorderOptions::default()
    }
}

/// The default channels (the `compact` profile), without fsync.
pub fn compact_options() -> RecorderOptions {
    RecorderOptions {
        sync_each_chunk: false,
        hardware_id: "testhost".to_owned(),
        ..RecorderOptions::default()
    }
}
