//! The `ros2msg` schema texts of every channel the logger writes.
//!
//! A schema text is the top-level `.msg` body, then, for every type it uses (transitively), a
//! line of 80 `=`, a line `MSG: pkg/Type` and that type's body, as `ros2 bag` writes them, so
//! Foxglove, `mcap-ros2-support` and `ros2 bag` decode the CDR messages without any ROS install.
//! `recording/tests/layout.rs` decodes what every encoder of [`crate::cdr`] writes by these texts
//! alone and compares it with the message it came from, so a text cannot drift from its struct.
//!
//! ```
//! use recording::schemas::Schema;
//! let text = Schema::Imu.text();
//! assert!(text.starts_with("std_msgs/Header header\n"));
//! assert!(text.contains(&format!("{}\nMSG: builtin_interfaces/Time\n", "=".repeat(80))));
//! assert_eq!(Schema::Imu.name(), "sensor_msgs/msg/Imu");
//! ```

/// Schema encoding of every schema here (MCAP well-known encoding).
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of every channel here (MCAP well-known encoding).
pub const MESSAGE_ENCODING: &str = "cdr";

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const QUATERNION: &str = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const POSE: &str = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const KEY_VALUE: &str = "string key\nstring value\n";
const DIAGNOSTIC_STATUS: &str = "\
byte OK=0
byte WARN=1
byte ERROR=2
byte STALE=3
byte level
string name
string message
string hardware_id
diagnostic_msgs/KeyValue[] values
";

const IMU: &str = "\
std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
";
const QUATERNION_STAMPED: &str = "std_msgs/Header header\ngeometry_msgs/Quaternion quaternion\n";
const POSE_STAMPED: &str = "std_msgs/Header header\ngeometry_msgs/Pose pose\n";
const MAGNETIC_FIELD: &str = "\
std_msgs/Header header
geometry_msgs/Vector3 magnetic_field
float64[9] magnetic_field_covariance
";
const DIAGNOSTIC_ARRAY: &str =
    "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n";

const ATTITUDE_IMU_SAMPLE: &str = "\
# Every field of the pipeline's ImuSample, losslessly (attitude::ImuSample).
# header.stamp = device time (t_device_ns), frame_id = imu_link.
# t_host_measured_ns: the measurement time on the host's CLOCK_MONOTONIC (0 = unknown; in
# recordings made before it existed the message ends before it).
std_msgs/Header header
uint64 seq
uint64 t_device_ns
uint64 t_host_ns
float64[3] acc_mps2
float64[3] gyro_radps
float64[3] mag_au
float64[4] reference_q
float64 temperature_c
uint32 status_word
uint32 flags
uint64 t_host_measured_ns
";
const ATTITUDE_DETAIL: &str = "\
# Every field of the pipeline's Attitude, losslessly (attitude::Attitude).
# header.stamp = device time of the input sample, frame_id = world (ENU).
std_msgs/Header header
uint64 seq
float64 q_w
float64 q_x
float64 q_y
float64 q_z
float64 roll_rad
float64 pitch_rad
float64 yaw_rad
geometry_msgs/Vector3 gyro_bias_radps
float64[6] covariance_diag
uint32 status
uint64 t_device_ns
uint64 t_host_read_ns
uint64 t_host_publish_ns
float32 vibration_mps2
";

const ATTITUDE_ESTIMATE: &str = "\
# The estimate of every sample, losslessly: what the fuser published (attitude::Attitude)
# without the filter's internal state (bias, covariance, vibration: in AttitudeDetail, which
# a compact recording holds at a lower rate). roll/pitch/yaw follow from the orientation
# (Foxglove: /attitude/estimate.orientation.@rpy).
# header.stamp = device time of the input sample, frame_id = world (ENU).
std_msgs/Header header
uint64 seq
geometry_msgs/Quaternion orientation
uint32 status
uint64 t_device_ns
uint64 t_host_read_ns
uint64 t_host_publish_ns
";

/// One schema the logger writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Schema {
    /// `sensor_msgs/msg/Imu`.
    Imu,
    /// `geometry_msgs/msg/QuaternionStamped`.
    QuaternionStamped,
    /// `geometry_msgs/msg/PoseStamped`.
    PoseStamped,
    /// `sensor_msgs/msg/MagneticField`.
    MagneticField,
    /// `diagnostic_msgs/msg/DiagnosticArray`.
    DiagnosticArray,
    /// `attitude_msgs/msg/ImuSample`: the full-fidelity copy of `shared::ImuSample`.
    ImuSample,
    /// `attitude_msgs/msg/AttitudeDetail`: the full-fidelity copy of `shared::Attitude`.
    AttitudeDetail,
    /// `attitude_msgs/msg/AttitudeEstimate`: the published estimate of `shared::Attitude`
    /// (quaternion, status, times), without the filter's internal state.
    AttitudeEstimate,
}

impl Schema {
    /// Every schema.
    pub const ALL: [Schema; 8] = [
        Schema::Imu,
        Schema::QuaternionStamped,
        Schema::PoseStamped,
        Schema::MagneticField,
        Schema::DiagnosticArray,
        Schema::ImuSample,
        Schema::AttitudeDetail,
        Schema::AttitudeEstimate,
    ];

    /// The schema name as MCAP and ROS 2 spell it (`pkg/msg/Type`).
    pub fn name(self) -> &'static str {
        match self {
            Schema::Imu => "sensor_msgs/msg/Imu",
            Schema::QuaternionStamped => "geometry_msgs/msg/QuaternionStamped",
            Schema::PoseStamped => "geometry_msgs/msg/PoseStamped",
            Schema::MagneticField => "sensor_msgs/msg/MagneticField",
            Schema::DiagnosticArray => "diagnostic_msgs/msg/DiagnosticArray",
            Schema::ImuSample => "attitude_msgs/msg/ImuSample",
            Schema::AttitudeDetail => "attitude_msgs/msg/AttitudeDetail",
            Schema::AttitudeEstimate => "attitude_msgs/msg/AttitudeEstimate",
        }
    }

    /// The full `ros2msg` text: top-level body, then every dependency.
    pub fn text(self) -> String {
        let header: Dep = ("std_msgs/Header", HEADER);
        let time: Dep = ("builtin_interfaces/Time", TIME);
        let quaternion: Dep = ("geometry_msgs/Quaternion", QUATERNION);
        let vector3: Dep = ("geometry_msgs/Vector3", VECTOR3);
        let (body, deps): (&str, Vec<Dep>) = match self {
            Schema::Imu => (IMU, vec![header, time, quaternion, vector3]),
            Schema::QuaternionStamped => (QUATERNION_STAMPED, vec![header, time, quaternion]),
            Schema::PoseStamped => (
                POSE_STAMPED,
                vec![
                    header,
                    time,
                    ("geometry_msgs/Pose", POSE),
                    ("geometry_msgs/Point", POINT),
                    quaternion,
                ],
            ),
            Schema::MagneticField => (MAGNETIC_FIELD, vec![header, time, vector3]),
            Schema::DiagnosticArray => (
                DIAGNOSTIC_ARRAY,
                vec![
                    header,
                    time,
                    ("diagnostic_msgs/DiagnosticStatus", DIAGNOSTIC_STATUS),
                    ("diagnostic_msgs/KeyValue", KEY_VALUE),
                ],
            ),
            Schema::ImuSample => (ATTITUDE_IMU_SAMPLE, vec![header, time]),
            Schema::AttitudeDetail => (ATTITUDE_DETAIL, vec![header, time, vector3]),
            Schema::AttitudeEstimate => (ATTITUDE_ESTIMATE, vec![header, time, quaternion]),
        };
        compose(body, &deps)
    }
}

type Dep = (&'static str, &'static str);

fn compose(body: &str, deps: &[Dep]) -> String {
    let separator = "=".repeat(80);
    let mut text = body.to_owned();
    for (name, dep_body) in deps {
        text.push_str(&separator);
        text.push_str("\nMSG: ");
        text.push_str(name);
        text.push('\n');
        text.push_str(dep_body);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_a_schema_uses_is_defined_in_it_exactly_once() {
        for schema in Schema::ALL {
            let text = schema.text();
            let defined: Vec<&str> = text
                .lines()
                .filter_map(|l| l.strip_prefix("MSG: "))
                .collect();
            let mut unique = defined.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), defined.len(), "{}", schema.name());
            for line in text.lines() {
                let Some(ty) = line.split_whitespace().next() else {
                    continue;
                };
                if ty.contains('/') && !line.starts_with("MSG:") {
                    let ty = ty.trim_end_matches("[]");
                    assert!(
                        defined.contains(&ty),
                        "{} uses {ty} without defining it",
                        schema.name()
                    );
                }
            }
        }
    }

    #[test]
    fn separators_are_80_equals_signs_on_their_own_line() {
        let text = Schema::DiagnosticArray.text();
        let seps = text.lines().filter(|l| l.starts_with('=')).count();
        assert_eq!(seps, 4);
        assert!(text
            .lines()
            .filter(|l| l.starts_with('='))
            .all(|l| l.len() == 80 && l.chars().all(|c| c == '=')));
    }
}
