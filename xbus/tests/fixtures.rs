//! The real captures in tests/data decode cleanly and match their golden decodes.

use crate::common::*;
use xbus::messages::{parse_output_configuration, OutputConfigEntry, FREQ_MAX};
use xbus::mtdata2::{GnssPvt, UtcTime};
use xbus::{data_id, decode_mtdata2, CoordFrame, DataFormat, MtData2Sample, Precision};

const SETS: [u32; 5] = [1, 2, 3, 4, 5];

fn set_stream(set: u32) -> Vec<u8> {
    read(&format!("einride-mti-g-710/{set}/output.bin"))
}

fn set_samples(set: u32) -> Vec<MtData2Sample> {
    mtdata2_payloads(&set_stream(set))
        .iter()
        .map(|p| decode_mtdata2(p).expect("every real MTData2 payload decodes"))
        .collect()
}

#[test]
fn every_fixture_stream_decodes_with_zero_checksum_failures() {
    let mut files: Vec<String> = SETS
        .iter()
        .map(|s| format!("einride-mti-g-710/{s}/output.bin"))
        .collect();
    files.push("wartek69-chunked/large_dump_chunked_stream.bin".into());
    files.push("wartek69-chunked/single_frame_plus_trailing_preamble.bin".into());
    for f in files {
        let (frames, dec) = frames_of(&read(&f));
        let c = dec.counters();
        assert_eq!(c.checksum_failures, 0, "{f}: {c:?}");
        assert_eq!(c.oversize_lengths, 0, "{f}");
        assert!(!frames.is_empty(), "{f}");
        for (bid, m, p) in &frames {
            assert_eq!(*bid, 0xFF, "{f}");
            assert_eq!(*m, xbus::mid::MT_DATA2, "{f}");
            let s = decode_mtdata2(p).unwrap_or_else(|e| panic!("{f}: {e}"));
            assert_eq!(s.unknown_packets, 0, "{f}");
        }
    }
}

#[test]
fn einride_streams_hold_one_hundred_frames_from_a_frame_boundary() {
    for set in SETS {
        let (frames, dec) = frames_of(&set_stream(set));
        assert_eq!(frames.len(), 100, "set {set}");
        assert_eq!(dec.counters().bytes_skipped, 0, "set {set}");
        assert_eq!(dec.pending(), 0, "set {set}");
    }
}

/// Go's RFC3339Nano rendering of a UTC time.
fn rfc3339_nano(t: &UtcTime) -> String {
    let mut s = format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}",
        t.year, t.month, t.day, t.hour, t.minute, t.second
    );
    if t.nanos != 0 {
        let frac = format!("{:09}", t.nanos);
        s.push('.');
        s.push_str(frac.trim_end_matches('0'));
    }
    s.push('Z');
    s
}

fn precision_of(golden_format: &str) -> Precision {
    match golden_format {
        "Float32" => Precision::Float32,
        "FP1220" => Precision::Fp1220,
        "FP1632" => Precision::Fp1632,
        "Float64" => Precision::Float64,
        other => panic!("unknown golden format {other}"),
    }
}

/// float32 values exactly (compared as f32); other formats within one float32 ulp.
fn check_real(what: &str, got: f64, want: f64, p: Precision) {
    match p {
        Precision::Float32 => {
            assert_eq!(got as f32, want as f32, "{what}: got {got}, golden {want}")
        }
        _ => assert!(
            (got - want).abs() <= f32_ulp(want),
            "{what}: got {got}, golden {want} ({p:?})"
        ),
    }
}

fn check_format(item: &Item, f: Option<DataFormat>) {
    let f = f.unwrap_or_else(|| panic!("{} decoded without a format", item.name));
    assert_eq!(
        f.precision,
        precision_of(item.format().unwrap()),
        "{}",
        item.name
    );
    assert_eq!(f.frame, CoordFrame::Enu, "{}", item.name);
    if item.args.len() == 2 {
        assert_eq!(item.args[0], "EastNorthUp");
    }
}

fn check_vec(item: &Item, keys: &[&str], got: Option<&[f64]>, f: Option<DataFormat>) {
    let got = got.unwrap_or_else(|| panic!("{} missing in decode", item.name));
    check_format(item, f);
    let p = f.unwrap().precision;
    for (k, g) in keys.iter().zip(got) {
        check_real(&format!("{}.{k}", item.name), *g, item.f(k), p);
    }
}

fn check_pvt(item: &Item, g: &GnssPvt) {
    let pairs: [(&str, i64); 35] = [
        ("ITOW", g.itow_ms.into()),
        ("Year", g.year.into()),
        ("Month", g.month.into()),
        ("Day", g.day.into()),
        ("Hour", g.hour.into()),
        ("Min", g.min.into()),
        ("Sec", g.sec.into()),
        ("Valid", g.valid.into()),
        ("TAcc", g.t_acc_ns.into()),
        ("Nano", g.nano.into()),
        ("FixType", g.fix_type.into()),
        ("Flags", g.flags.into()),
        ("NumSV", g.num_sv.into()),
        ("Reserved1", g.reserved1.into()),
        ("Lon", g.lon.into()),
        ("Lat", g.lat.into()),
        ("Height", g.height_mm.into()),
        ("HMSL", g.hmsl_mm.into()),
        ("HAcc", g.h_acc_mm.into()),
        ("VAcc", g.v_acc_mm.into()),
        ("VelN", g.vel_n_mmps.into()),
        ("VelE", g.vel_e_mmps.into()),
        ("VelD", g.vel_d_mmps.into()),
        ("GSpeed", g.g_speed_mmps.into()),
        ("HeadMot", g.head_mot.into()),
        ("SAcc", g.s_acc_mmps.into()),
        ("HeadAcc", g.head_acc.into()),
        ("HeadVeh", g.head_veh.into()),
        ("GDOP", g.gdop.into()),
        ("PDOP", g.pdop.into()),
        ("TDOP", g.tdop.into()),
        ("VDOP", g.vdop.into()),
        ("HDOP", g.hdop.into()),
        ("NDOP", g.ndop.into()),
        ("EDOP", g.edop.into()),
    ];
    for (k, v) in pairs {
        assert_eq!(item.get(k).parse::<i64>().unwrap(), v, "GNSSPVTData.{k}");
    }
}

/// Compare one decoded sample with one golden message; returns the names checked.
fn check_message(s: &MtData2Sample, items: &[Item]) -> Vec<&'static str> {
    let mut seen = Vec::new();
    let fm = &s.formats;
    for it in items {
        let name: &'static str = match it.name.as_str() {
            "PacketCounter" => {
                assert_eq!(s.packet_counter, Some(it.bare().parse().unwrap()));
                "PacketCounter"
            }
            "SampleTimeFine" => {
                assert_eq!(s.sample_time_fine, Some(it.bare().parse().unwrap()));
                "SampleTimeFine"
            }
            "SampleTimeCoarse" => {
                assert_eq!(s.sample_time_coarse_s, Some(it.bare().parse().unwrap()));
                "SampleTimeCoarse"
            }
            "UTCTime" => {
                assert_eq!(rfc3339_nano(&s.utc_time.unwrap()), it.bare());
                "UTCTime"
            }
            "StatusWord" => {
                assert_eq!(
                    s.status_word,
                    Some(u32::from_str_radix(it.bare(), 2).unwrap())
                );
                assert!(!s.status_from_byte);
                "Status"
            }
            "StatusByte" => {
                assert_eq!(
                    s.status_word,
                    Some(u32::from_str_radix(it.bare(), 2).unwrap())
                );
                assert!(s.status_from_byte);
                "Status"
            }
            "BaroPressure" => {
                assert_eq!(s.baro_pressure_pa, Some(it.bare().parse().unwrap()));
                "BaroPressure"
            }
            "Temperature" => {
                check_format(it, fm.temperature);
                check_real(
                    "Temperature",
                    s.temperature_c.unwrap(),
                    it.bare().parse().unwrap(),
                    fm.temperature.unwrap().precision,
                );
                "Temperature"
            }
            "AltitudeEllipsoid" => {
                check_format(it, fm.altitude_ellipsoid);
                check_real(
                    "AltitudeEllipsoid",
                    s.altitude_ellipsoid_m.unwrap(),
                    it.bare().parse().unwrap(),
                    fm.altitude_ellipsoid.unwrap().precision,
                );
                "AltitudeEllipsoid"
            }
            "EulerAngles" => {
                check_vec(
                    it,
                    &["X", "Y", "Z"],
                    s.euler_deg.as_ref().map(|v| &v[..]),
                    fm.euler,
                );
                "EulerAngles"
            }
            "Acceleration" => {
                let v = s.acceleration_mps2.as_ref().map(|v| &v[..]);
                check_vec(it, &["X", "Y", "Z"], v, fm.acceleration);
                "Acceleration"
            }
            "FreeAcceleration" => {
                let v = s.free_acceleration_mps2.as_ref().map(|v| &v[..]);
                check_vec(it, &["X", "Y", "Z"], v, fm.free_acceleration);
                "FreeAcceleration"
            }
            "DeltaV" => {
                check_vec(
                    it,
                    &["X", "Y", "Z"],
                    s.delta_v_mps.as_ref().map(|v| &v[..]),
                    fm.delta_v,
                );
                "DeltaV"
            }
            "RateOfTurn" => {
                let v = s.rate_of_turn_radps.as_ref().map(|v| &v[..]);
                check_vec(it, &["X", "Y", "Z"], v, fm.rate_of_turn);
                "RateOfTurn"
            }
            "MagneticField" => {
                let v = s.magnetic_field_au.as_ref().map(|v| &v[..]);
                check_vec(it, &["X", "Y", "Z"], v, fm.magnetic_field);
                "MagneticField"
            }
            "VelocityXYZ" => {
                let v = s.velocity_mps.as_ref().map(|v| &v[..]);
                check_vec(it, &["X", "Y", "Z"], v, fm.velocity);
                "VelocityXYZ"
            }
            "PositionECEF" => {
                let v = s.position_ecef_m.as_ref().map(|v| &v[..]);
                check_vec(it, &["X", "Y", "Z"], v, fm.position_ecef);
                "PositionECEF"
            }
            "LatLon" => {
                check_vec(
                    it,
                    &["Lat", "Lon"],
                    s.lat_lon_deg.as_ref().map(|v| &v[..]),
                    fm.lat_lon,
                );
                "LatLon"
            }
            "DeltaQ" => {
                check_vec(
                    it,
                    &["Q0", "Q1", "Q2", "Q3"],
                    s.delta_q.as_ref().map(|v| &v[..]),
                    fm.delta_q,
                );
                "DeltaQ"
            }
            "Quaternion" => {
                let v = s.quaternion.as_ref().map(|v| &v[..]);
                check_vec(it, &["Q0", "Q1", "Q2", "Q3"], v, fm.quaternion);
                "Quaternion"
            }
            "RotationMatrix" => {
                let m = s.rotation_matrix.expect("matrix decoded");
                // golden A..I is the wire order: column by column
                let wire = [
                    m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1], m[0][2], m[1][2], m[2][2],
                ];
                check_vec(
                    it,
                    &["A", "B", "C", "D", "E", "F", "G", "H", "I"],
                    Some(&wire),
                    fm.rotation_matrix,
                );
                "RotationMatrix"
            }
            "GNSSPVTData" => {
                check_pvt(it, &s.gnss_pvt.expect("PVT decoded"));
                "GNSSPVTData"
            }
            "GNSSSatInfo" => {
                let si = s.gnss_sat_info.expect("sat info decoded");
                assert_eq!(it.get("ITOW").parse::<u32>().unwrap(), si.itow_ms);
                assert_eq!(it.get("NumSVS").parse::<u8>().unwrap(), si.num_svs);
                "GNSSSatInfo"
            }
            other => panic!("golden item {other} not handled"),
        };
        seen.push(name);
    }
    seen
}

/// Names of everything the decoder filled in, in the golden vocabulary.
fn present(s: &MtData2Sample) -> Vec<&'static str> {
    let mut v = Vec::new();
    let mut add = |on: bool, n| {
        if on {
            v.push(n)
        }
    };
    add(s.packet_counter.is_some(), "PacketCounter");
    add(s.sample_time_fine.is_some(), "SampleTimeFine");
    add(s.sample_time_coarse_s.is_some(), "SampleTimeCoarse");
    add(s.utc_time.is_some(), "UTCTime");
    add(s.status_word.is_some(), "Status");
    add(s.baro_pressure_pa.is_some(), "BaroPressure");
    add(s.temperature_c.is_some(), "Temperature");
    add(s.altitude_ellipsoid_m.is_some(), "AltitudeEllipsoid");
    add(s.euler_deg.is_some(), "EulerAngles");
    add(s.acceleration_mps2.is_some(), "Acceleration");
    add(s.free_acceleration_mps2.is_some(), "FreeAcceleration");
    add(s.delta_v_mps.is_some(), "DeltaV");
    add(s.rate_of_turn_radps.is_some(), "RateOfTurn");
    add(s.magnetic_field_au.is_some(), "MagneticField");
    add(s.velocity_mps.is_some(), "VelocityXYZ");
    add(s.position_ecef_m.is_some(), "PositionECEF");
    add(s.lat_lon_deg.is_some(), "LatLon");
    add(s.delta_q.is_some(), "DeltaQ");
    add(s.quaternion.is_some(), "Quaternion");
    add(s.rotation_matrix.is_some(), "RotationMatrix");
    add(s.gnss_pvt.is_some(), "GNSSPVTData");
    add(s.gnss_sat_info.is_some(), "GNSSSatInfo");
    v
}

#[test]
fn einride_sets_match_their_golden_decodes() {
    let mut checked = 0;
    for set in SETS {
        let samples = set_samples(set);
        let golden = parse_golden(&read_text(&format!(
            "einride-mti-g-710/{set}/output.golden"
        )));
        assert_eq!(samples.len(), golden.len(), "set {set}");
        for (i, (s, g)) in samples.iter().zip(&golden).enumerate() {
            let mut seen = check_message(s, g);
            checked += seen.len();
            let mut have = present(s);
            seen.sort_unstable();
            have.sort_unstable();
            assert_eq!(
                seen, have,
                "set {set} message {i}: decoded fields differ from golden"
            );
        }
    }
    // 500 messages with 4 to 13 items each
    assert!(checked > 3000, "only {checked} golden items compared");
}

fn golden_data_id(item: &Item) -> u16 {
    let base = match item.name.as_str() {
        "PacketCounter" => data_id::PACKET_COUNTER,
        "SampleTimeFine" => data_id::SAMPLE_TIME_FINE,
        "SampleTimeCoarse" => data_id::SAMPLE_TIME_COARSE,
        "UTCTime" => data_id::UTC_TIME,
        "StatusWord" => data_id::STATUS_WORD,
        "StatusByte" => data_id::STATUS_BYTE,
        "EulerAngles" => data_id::EULER_ANGLES,
        "Acceleration" => data_id::ACCELERATION,
        "DeltaV" => data_id::DELTA_V,
        "RateOfTurn" => data_id::RATE_OF_TURN,
        "DeltaQ" => data_id::DELTA_Q,
        "LatLon" => data_id::LAT_LON,
        "AltitudeEllipsoid" => data_id::ALTITUDE_ELLIPSOID,
        "VelocityXYZ" => data_id::VELOCITY_XYZ,
        "GNSSPVTData" => data_id::GNSS_PVT_DATA,
        "GNSSSatInfo" => data_id::GNSS_SAT_INFO,
        "RotationMatrix" => data_id::ROTATION_MATRIX,
        "FreeAcceleration" => data_id::FREE_ACCELERATION,
        "Quaternion" => data_id::QUATERNION,
        "Temperature" => data_id::TEMPERATURE,
        "PositionECEF" => data_id::POSITION_ECEF,
        "MagneticField" => data_id::MAGNETIC_FIELD,
        "BaroPressure" => data_id::BARO_PRESSURE,
        other => panic!("unknown output {other}"),
    };
    base | item.format().map_or(0, |f| precision_of(f).bits())
}

#[test]
fn outputconfig_payloads_decode_to_their_golden_lists() {
    for set in SETS {
        let cfg =
            parse_output_configuration(&read(&format!("einride-mti-g-710/{set}/outputconfig.bin")))
                .unwrap();
        let golden = parse_golden(&read_text(&format!(
            "einride-mti-g-710/{set}/outputconfig.golden"
        )));
        assert_eq!(golden.len(), 1);
        let want: Vec<OutputConfigEntry> = golden[0]
            .iter()
            .map(|it| OutputConfigEntry {
                data_id: golden_data_id(it),
                freq_hz: match it.bare() {
                    "Max" => FREQ_MAX,
                    hz => hz.trim_end_matches(" Hz").parse().unwrap(),
                },
            })
            .collect();
        assert_eq!(cfg.as_slice(), &want[..], "set {set}");
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Static-device statistics of one set, skipping the first (odd) message.
struct Stats {
    gravity: f64,
    roll: f64,
    pitch: f64,
    lat: f64,
    lon: f64,
    alt: f64,
}

fn stats(set: u32) -> Stats {
    let s = set_samples(set);
    let inertial: Vec<&MtData2Sample> = s
        .iter()
        .skip(1)
        .filter(|s| s.acceleration_mps2.is_some())
        .collect();
    let gravity = mean(
        &inertial
            .iter()
            .map(|s| norm(&s.acceleration_mps2.unwrap()))
            .collect::<Vec<_>>(),
    );
    let eul: Vec<[f64; 3]> = s.iter().filter_map(|s| s.euler_deg).collect();
    let pos: Vec<&MtData2Sample> = s.iter().filter(|s| s.lat_lon_deg.is_some()).collect();
    Stats {
        gravity,
        roll: mean(&eul.iter().map(|e| e[0]).collect::<Vec<_>>()),
        pitch: mean(&eul.iter().map(|e| e[1]).collect::<Vec<_>>()),
        lat: mean(
            &pos.iter()
                .map(|s| s.lat_lon_deg.unwrap()[0])
                .collect::<Vec<_>>(),
        ),
        lon: mean(
            &pos.iter()
                .map(|s| s.lat_lon_deg.unwrap()[1])
                .collect::<Vec<_>>(),
        ),
        alt: mean(
            &pos.iter()
                .map(|s| s.altitude_ellipsoid_m.unwrap())
                .collect::<Vec<_>>(),
        ),
    }
}

#[test]
fn the_four_number_formats_describe_the_same_static_device() {
    // GIVEN sets 1-4: separate recordings of one static MTi-G-710, each in
    // another number format.
    let all: Vec<Stats> = (1..=4).map(stats).collect();
    for (i, s) in all.iter().enumerate() {
        // THEN gravity reads ~9.81 m/s² in every format
        assert!(
            (s.gravity - 9.81).abs() < 0.05,
            "set {}: |g| = {}",
            i + 1,
            s.gravity
        );
        // AND tilt, position and altitude agree across formats
        let r = &all[0];
        assert!(
            (s.roll - r.roll).abs() < 1.0,
            "set {} roll {} vs {}",
            i + 1,
            s.roll,
            r.roll
        );
        assert!((s.pitch - r.pitch).abs() < 1.0, "set {} pitch", i + 1);
        assert!((s.lat - r.lat).abs() < 1e-4, "set {} lat", i + 1);
        assert!((s.lon - r.lon).abs() < 1e-4, "set {} lon", i + 1);
        assert!(
            (s.alt - r.alt).abs() < 2.0,
            "set {} alt {} vs {}",
            i + 1,
            s.alt,
            r.alt
        );
    }
}

#[test]
fn each_format_is_internally_consistent_at_its_resolution() {
    for (set, p) in (1..=4).zip(Precision::ALL) {
        for s in set_samples(set).iter().skip(1) {
            // the quantities arrived in the set's format
            if let Some(f) = s.formats.acceleration {
                assert_eq!(f.precision, p, "set {set}");
            }
            // fixed-point values sit on the format's grid
            if let (Some(a), true) = (s.acceleration_mps2, p.fixed_step() > 0.0) {
                for v in a {
                    let k = v / p.fixed_step();
                    assert_eq!(k, k.round(), "set {set}: {v} not on the {p:?} grid");
                }
            }
            // DeltaV ≈ acc · 10 ms; |DeltaQ| = 1; DeltaQ ≈ (1, ω·dt/2)
            if let (Some(a), Some(dv)) = (s.acceleration_mps2, s.delta_v_mps) {
                for k in 0..3 {
                    assert!(
                        (dv[k] - a[k] * 0.01).abs() < 2e-4,
                        "set {set}: dv {dv:?} acc {a:?}"
                    );
                }
            }
            if let (Some(w), Some(dq)) = (s.rate_of_turn_radps, s.delta_q) {
                assert!(
                    (norm(&dq) - 1.0).abs() < 1e-5,
                    "set {set}: |dq| {}",
                    norm(&dq)
                );
                for k in 0..3 {
                    assert!(
                        (dq[k + 1] - w[k] * 0.005).abs() < 2e-5,
                        "set {set}: dq {dq:?} w {w:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn set5_rotation_matrix_equals_the_quaternion_in_the_same_message() {
    for s in set_samples(5) {
        if let (Some(q), Some(m)) = (s.quaternion, s.rotation_matrix) {
            let r = xbus::orientation::quat_to_matrix(q);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((r[i][j] - m[i][j]).abs() < 1e-5, "{r:?} vs {m:?}");
                }
            }
            // FreeAcc ≈ R·acc − g is not available (no acc in set 5); check
            // instead that gravity-free acceleration is small for a static device.
            let fa = s.free_acceleration_mps2.unwrap();
            assert!(norm(&fa) < 0.1, "{fa:?}");
        }
    }
}
