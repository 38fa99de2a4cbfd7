//! One definition of each layout: the `ros2msg` schema texts (what Foxglove, `ros2 bag` and
//! Python decode by), the CDR structs that write the bytes, and the messages of `shared` must
//! say the same thing. Here every encoder's bytes are decoded by a small CDR walker that knows
//! nothing but the schema text, and what it reads is compared with the message it came from:
//! a field added, removed, renamed, retyped or moved in any one of the three fails a test.

use recording::cdr;
use recording::schemas::Schema;
use serde_json::{json, Map, Value};
use shared::{Attitude, AttitudeStatus, Health, ImuSample, ProcessRole, SampleFlags};
use std::collections::BTreeMap;

/// A schema text's types: the top-level body under `""`, every `MSG:` type under its name;
/// each a list of (type, field name). Comments and constants are left out.
struct Types(BTreeMap<String, Vec<(String, String)>>);

impl Types {
    fn parse(text: &str) -> Self {
        let mut types = BTreeMap::from([(String::new(), Vec::new())]);
        let mut current = String::new();
        for line in text.lines() {
            if line.starts_with("====") {
                continue;
            }
            if let Some(name) = line.strip_prefix("MSG: ") {
                current = name.to_owned();
                types.insert(current.clone(), Vec::new());
                continue;
            }
            let line = line.split('#').next().unwrap_or_default().trim();
            if line.is_empty() || line.contains('=') {
                continue;
            }
            let mut words = line.split_whitespace();
            let (ty, name) = (words.next().unwrap(), words.next().unwrap());
            let fields = types.get_mut(&current).unwrap();
            fields.push((ty.to_owned(), name.to_owned()));
        }
        Self(types)
    }

    fn fields(&self, ty: &str) -> &[(String, String)] {
        self.0
            .get(ty)
            .unwrap_or_else(|| panic!("the schema text uses {ty} without defining it"))
    }
}

/// Little-endian CDR read by the schema: every primitive aligned to its size from the start of
/// the body (after the 4-byte encapsulation header), as ROS 2 writes it.
struct Walker<'a> {
    types: &'a Types,
    body: &'a [u8],
    at: usize,
}

impl Walker<'_> {
    fn take<const N: usize>(&mut self, align: usize) -> [u8; N] {
        self.at = self.at.next_multiple_of(align);
        let bytes = self.body[self.at..self.at + N].try_into().unwrap();
        self.at += N;
        bytes
    }

    fn length(&mut self) -> usize {
        u32::from_le_bytes(self.take(4)) as usize
    }

    fn primitive(&mut self, ty: &str) -> Option<Value> {
        Some(match ty {
            "byte" | "uint8" => json!(self.take::<1>(1)[0]),
            "int32" => json!(i32::from_le_bytes(self.take(4))),
            "uint32" => json!(u32::from_le_bytes(self.take(4))),
            "uint64" => json!(u64::from_le_bytes(self.take(8))),
            "float32" => json!(f32::from_le_bytes(self.take(4))),
            "float64" => json!(f64::from_le_bytes(self.take(8))),
            "string" => {
                let n = self.length();
                let bytes = &self.body[self.at..self.at + n];
                self.at += n;
                let text = bytes.strip_suffix(&[0]).expect("a NUL-terminated string");
                json!(std::str::from_utf8(text).expect("UTF-8"))
            }
            _ => return None,
        })
    }

    fn value(&mut self, ty: &str) -> Value {
        if let Some((element, count)) = ty.strip_suffix(']').and_then(|t| t.split_once('[')) {
            let n = match count {
                "" => self.length(),
                n => n.parse().expect("an array length"),
            };
            return Value::Array((0..n).map(|_| self.value(element)).collect());
        }
        if let Some(v) = self.primitive(ty) {
            return v;
        }
        let types = self.types;
        let fields = types.fields(ty).iter();
        Value::Object(
            fields
                .map(|(t, name)| (name.clone(), self.value(t)))
                .collect(),
        )
    }
}

/// `bytes` decoded by `schema`'s text alone, to the last byte.
fn decode_by_schema(schema: Schema, bytes: &[u8]) -> Map<String, Value> {
    let types = Types::parse(&schema.text());
    let body = bytes
        .strip_prefix(&[0, 1, 0, 0])
        .expect("little-endian CDR");
    let mut walker = Walker {
        types: &types,
        body,
        at: 0,
    };
    let Value::Object(fields) = walker.value("") else {
        unreachable!("a message is an object")
    };
    assert_eq!(
        walker.at,
        body.len(),
        "{}: the schema text accounts for {} of the {} bytes the encoder wrote",
        schema.name(),
        walker.at,
        body.len()
    );
    fields
}

/// The top-level field names of `schema`, in order.
fn schema_field_names(schema: Schema) -> Vec<String> {
    let types = Types::parse(&schema.text());
    types.fields("").iter().map(|(_, n)| n.clone()).collect()
}

/// A sample whose every field holds a value no other field holds, so that two fields swapped
/// anywhere cannot go unnoticed.
fn distinct_sample() -> ImuSample {
    ImuSample {
        seq: 1 << 60,
        t_device_ns: 1_700_000_000_123_456_789,
        t_host_ns: 3,
        acc_mps2: [4.5, 5.5, 6.5],
        gyro_radps: [7.25, 8.25, 9.25],
        mag_au: [10.125, 11.125, 12.125],
        reference_q: [0.5, 0.25, 0.125, 0.0625],
        temperature_c: 17.75,
        status_word: 18,
        flags: SampleFlags::ACC
            | SampleFlags::GYRO
            | SampleFlags::MAG
            | SampleFlags::REFERENCE
            | SampleFlags::TEMPERATURE
            | SampleFlags::STATUS,
        t_host_measured_ns: 19,
    }
}

fn distinct_attitude() -> Attitude {
    Attitude {
        seq: 1 << 61,
        t_device_ns: 1_700_000_000_987_654_321,
        t_host_read_ns: 3,
        t_host_publish_ns: 4,
        q: [0.5, -0.5, 0.25, -0.25],
        rpy_rad: [0.125, -0.125, 0.0625],
        gyro_bias_radps: [1.5e-3, -2.5e-3, 3.5e-3],
        covariance_diag: [1e-6, 2e-6, 3e-6, 4e-6, 5e-6, 6e-6],
        status: AttitudeStatus::from_bits_retain(0b10_0100_0001),
        vibration_mps2: 0.375,
    }
}

/// The stamp every project message carries: the device time, split.
fn stamp(ns: u64) -> Value {
    let t = cdr::Time::from_ns(ns);
    json!({ "sec": t.sec, "nanosec": t.nanosec })
}

/// Field names of a message in their serde order (the order of its declaration).
fn serde_field_names<T: serde::Serialize>(value: &T) -> Vec<String> {
    let text = serde_json::to_string(value).unwrap();
    let Value::Object(map) = serde_json::from_str(&text).unwrap() else {
        unreachable!("a struct is an object")
    };
    let mut names: Vec<String> = map.keys().cloned().collect();
    names.sort_by_key(|k| text.find(&format!("\"{k}\":")).unwrap());
    names
}

/// Removes `key` from `fields`, failing when the schema has no such field.
fn take(fields: &mut Map<String, Value>, key: &str) -> Value {
    fields
        .remove(key)
        .unwrap_or_else(|| panic!("the schema has no field {key}"))
}

#[test]
fn the_imu_sample_schema_is_a_header_then_the_samples_own_fields_in_their_order() {
    let s = distinct_sample();
    let mut names = schema_field_names(Schema::ImuSample);
    assert_eq!(names.remove(0), "header");
    assert_eq!(names, serde_field_names(&s));

    let mut fields = decode_by_schema(Schema::ImuSample, &cdr::encode_imu(&s).unwrap().sample);
    let header = take(&mut fields, "header");
    assert_eq!(
        header,
        json!({ "stamp": stamp(s.t_device_ns), "frame_id": cdr::IMU_FRAME })
    );
    assert_eq!(Value::Object(fields), serde_json::to_value(s).unwrap());
}

#[test]
fn the_attitude_detail_schema_holds_every_attitude_field_and_nothing_else() {
    let a = distinct_attitude();
    let mut d = decode_by_schema(
        Schema::AttitudeDetail,
        &cdr::encode_attitude(&a).unwrap().detail,
    );
    assert_eq!(
        take(&mut d, "header"),
        json!({ "stamp": stamp(a.t_device_ns), "frame_id": cdr::WORLD_FRAME })
    );
    let bias = take(&mut d, "gyro_bias_radps");
    // AttitudeDetail's fields, put back into Attitude's shape.
    let as_attitude = json!({
        "seq": take(&mut d, "seq"),
        "t_device_ns": take(&mut d, "t_device_ns"),
        "t_host_read_ns": take(&mut d, "t_host_read_ns"),
        "t_host_publish_ns": take(&mut d, "t_host_publish_ns"),
        "q": [take(&mut d, "q_w"), take(&mut d, "q_x"), take(&mut d, "q_y"), take(&mut d, "q_z")],
        "rpy_rad": [take(&mut d, "roll_rad"), take(&mut d, "pitch_rad"), take(&mut d, "yaw_rad")],
        "gyro_bias_radps": [bias["x"], bias["y"], bias["z"]],
        "covariance_diag": take(&mut d, "covariance_diag"),
        "status": take(&mut d, "status"),
        "vibration_mps2": take(&mut d, "vibration_mps2"),
    });
    assert!(d.is_empty(), "fields the test does not know: {d:?}");
    assert_eq!(as_attitude, serde_json::to_value(a).unwrap());
}

#[test]
fn the_attitude_estimate_schema_holds_the_published_fields_and_decodes_back_to_them() {
    let a = distinct_attitude();
    let bytes = cdr::encode_attitude(&a).unwrap().estimate;
    let mut d = decode_by_schema(Schema::AttitudeEstimate, &bytes);
    assert_eq!(
        take(&mut d, "header"),
        json!({ "stamp": stamp(a.t_device_ns), "frame_id": cdr::WORLD_FRAME })
    );
    let q = take(&mut d, "orientation");
    let estimate = json!({
        "seq": take(&mut d, "seq"),
        "q": [q["w"], q["x"], q["y"], q["z"]],
        "status": take(&mut d, "status"),
        "t_device_ns": take(&mut d, "t_device_ns"),
        "t_host_read_ns": take(&mut d, "t_host_read_ns"),
        "t_host_publish_ns": take(&mut d, "t_host_publish_ns"),
    });
    assert!(d.is_empty(), "fields the test does not know: {d:?}");
    let all = serde_json::to_value(a).unwrap();
    for key in [
        "seq",
        "q",
        "status",
        "t_device_ns",
        "t_host_read_ns",
        "t_host_publish_ns",
    ] {
        assert_eq!(estimate[key], all[key], "{key}");
    }
    // AND our decoder gives those fields back exactly, the internal state unknown (NaN) and
    // roll/pitch/yaw from the quaternion
    let back = cdr::decode_attitude_estimate(&bytes).unwrap();
    assert_eq!((back.seq, back.q, back.status), (a.seq, a.q, a.status));
    assert_eq!(
        (
            back.t_device_ns,
            back.t_host_read_ns,
            back.t_host_publish_ns
        ),
        (a.t_device_ns, a.t_host_read_ns, a.t_host_publish_ns)
    );
    assert_eq!(back.rpy_rad, shared::frames::rpy_from_quat(a.q));
    assert!(!recording::estimate::has_detail(&back));
    assert!(back
        .gyro_bias_radps
        .iter()
        .chain(&back.covariance_diag)
        .all(|v| v.is_nan()));
    assert!(back.vibration_mps2.is_nan());
}

#[test]
fn every_schema_text_reads_what_its_encoder_writes_to_the_last_byte() {
    let s = distinct_sample();
    let a = distinct_attitude();
    let imu = cdr::encode_imu(&s).unwrap();
    let attitude = cdr::encode_attitude(&a).unwrap();
    let mut health = Health::new(ProcessRole::Fuser);
    health.samples_in = 5;
    let examples = [
        (Schema::Imu, imu.imu),
        (Schema::QuaternionStamped, imu.reference.unwrap()),
        (Schema::MagneticField, imu.mag.unwrap()),
        (Schema::ImuSample, imu.sample),
        (Schema::QuaternionStamped, attitude.quaternion),
        (Schema::PoseStamped, attitude.pose),
        (Schema::AttitudeDetail, attitude.detail),
        (Schema::AttitudeEstimate, attitude.estimate),
        (
            Schema::DiagnosticArray,
            cdr::encode_health(&health, None, "host").unwrap(),
        ),
    ];
    for schema in Schema::ALL {
        assert!(
            examples.iter().any(|(s, _)| *s == schema),
            "no example of {}",
            schema.name()
        );
    }
    let decoded: Vec<(Schema, Map<String, Value>)> = examples
        .iter()
        .map(|(schema, bytes)| (*schema, decode_by_schema(*schema, bytes)))
        .collect();
    // The standard messages carry what their encoders say they carry.
    let xyz = |v: [f64; 3]| json!({ "x": v[0], "y": v[1], "z": v[2] });
    let imu_msg = &decoded[0].1;
    assert_eq!(imu_msg["angular_velocity"], xyz(s.gyro_radps));
    assert_eq!(imu_msg["linear_acceleration"], xyz(s.acc_mps2));
    let q = s.reference_q;
    let reference = json!({ "x": q[1], "y": q[2], "z": q[3], "w": q[0] });
    assert_eq!(decoded[1].1["quaternion"], reference);
    assert_eq!(decoded[2].1["magnetic_field"], xyz(s.mag_au));
    let q = a.q;
    let orientation = json!({ "x": q[1], "y": q[2], "z": q[3], "w": q[0] });
    assert_eq!(decoded[4].1["quaternion"], orientation);
    assert_eq!(decoded[5].1["pose"]["orientation"], orientation);
    let status = &decoded[8].1["status"][0];
    assert_eq!(status["name"], "attitude/fuser");
    let values = status["values"].as_array().unwrap();
    assert!(values.contains(&json!({ "key": "samples_in", "value": "5" })));
}
