//! The named scenarios: the hard set every filter is scored on, and a static recording of
//! known noise for `attitude tune`.
//!
//! Every moving scenario starts with two seconds at rest (filters initialise from the first
//! accelerometer samples), most at a tilted attitude, and has a hobby-grade MEMS IMU: gyro white
//! noise 0.01 °/s/√Hz, a random turn-on bias of 0.5 °/s per axis and a slow Markov drift;
//! accelerometer white noise 150 µg/√Hz and a small bias. Each adds its own difficulty on top.
//! Rates are continuous except where a rotation at constant rate starts or ends (the banked
//! turns), so the gyro has no steps elsewhere.

use super::motion::{
    AngleProfile, AxisRotation, Frame, PulseShape, RotationSegment, TranslationEvent,
};
use super::scenario::ScenarioSpec;
use super::sensor::{MagDisturbance, MagModel, SensorModel, Tone, Vibration};
use shared::frames::V3;

const G: f64 = shared::frames::STANDARD_GRAVITY_MPS2;
const X: V3 = [1.0, 0.0, 0.0];
const Y: V3 = [0.0, 1.0, 0.0];
const Z: V3 = [0.0, 0.0, 1.0];

/// The hard set, in order: (profile name, scenario).
pub fn hard_set() -> Vec<(&'static str, ScenarioSpec)> {
    vec![
        ("flips", flips()),
        ("yaw-spins", yaw_spins()),
        ("tumble", tumble()),
        ("rotor-vibration", rotor_vibration()),
        ("dash", dash()),
        ("banked-turn", banked_turn()),
        ("impacts", impacts()),
        ("bias-drift", bias_drift()),
        ("mag-turns", mag_turns()),
        ("mag-disturbed", mag_disturbed()),
        ("vibration-start", vibration_start()),
        ("long-hover", long_hover()),
        ("long-turns", long_turns()),
    ]
}

fn dps(v: f64) -> f64 {
    v.to_radians()
}

/// A hobby-grade gyro: 0.01 °/s/√Hz, turn-on bias 0.5 °/s (random per seed), Markov drift
/// 0.05 °/s over 100 s.
fn hobby_gyro() -> SensorModel {
    SensorModel {
        noise_density: dps(0.01),
        bias_std: dps(0.5),
        markov_std: dps(0.05),
        markov_tau_s: 100.0,
        ..Default::default()
    }
}

/// A hobby-grade accelerometer: 150 µg/√Hz, turn-on bias 0.01 m/s² (random per seed).
fn hobby_acc() -> SensorModel {
    SensorModel {
        noise_density: 150e-6 * G,
        bias_std: 0.01,
        ..Default::default()
    }
}

fn base(description: &str, duration_s: f64, initial_rpy_deg: V3) -> ScenarioSpec {
    ScenarioSpec {
        description: description.to_owned(),
        rate_hz: 400.0,
        duration_s,
        initial_rpy_deg,
        gyro: hobby_gyro(),
        acc: hobby_acc(),
        ..Default::default()
    }
}

fn smooth(duration_s: f64, frame: Frame, axis: V3, angle_deg: f64) -> RotationSegment {
    RotationSegment::one(duration_s, frame, axis, AngleProfile::Smooth { angle_deg })
}

fn hold(duration_s: f64) -> RotationSegment {
    RotationSegment::hold(duration_s)
}

/// Swing about `axis` by ±`amplitude_deg` at `frequency_hz`; from rest to rest over a
/// segment of whole periods.
fn swing(frame: Frame, axis: V3, amplitude_deg: f64, frequency_hz: f64) -> AxisRotation {
    AxisRotation {
        axis,
        frame,
        profile: AngleProfile::Oscillation {
            amplitude_deg,
            frequency_hz,
            phase_deg: -90.0,
        },
    }
}

fn segment(duration_s: f64, rotations: Vec<AxisRotation>) -> RotationSegment {
    RotationSegment {
        duration_s,
        rotations,
    }
}

/// A mild rotor hum, for scenarios whose difficulty is elsewhere.
fn mild_vibration() -> Vibration {
    Vibration {
        start_s: 1.0,
        acc_tones: vec![Tone {
            frequency_hz: 137.0,
            amplitude: [0.3, 0.3, 0.6],
            phase_deg: [0.0, 60.0, 120.0],
            wander_hz: 5.0,
            wander_period_s: 7.0,
        }],
        gyro_tones: Vec::new(),
        acc_broadband_std_mps2: 0.1,
        gyro_broadband_std_radps: dps(0.1),
    }
}

/// Loops and rolls: pitch through ±90° (and held there), 180° rolls held upside down, a
/// full pitch loop, a barrel roll and flips about a diagonal axis at up to 720 °/s.
pub fn flips() -> ScenarioSpec {
    let mut s = base(
        "flips: a full pitch loop, 180° rolls held inverted, pitch held at ±90° with a yaw \
         turn there (gimbal lock), a barrel roll, diagonal flips, a fast back flip",
        40.0,
        [0.0, 0.0, 30.0],
    );
    s.rotation = vec![
        hold(2.0),
        smooth(2.0, Frame::Body, Y, 360.0),
        hold(1.0),
        smooth(1.0, Frame::Body, X, 180.0),
        hold(2.0),
        smooth(1.0, Frame::Body, X, -180.0),
        hold(1.0),
        smooth(1.5, Frame::Body, Y, 90.0),
        hold(1.0),
        smooth(2.0, Frame::World, Z, 180.0),
        hold(1.0),
        smooth(1.5, Frame::Body, Y, -90.0),
        hold(1.0),
        smooth(1.5, Frame::Body, X, 360.0),
        hold(1.0),
        smooth(1.2, Frame::Body, [1.0, 1.0, 0.0], 360.0),
        hold(1.0),
        smooth(1.0, Frame::Body, Y, -90.0),
        hold(1.5),
        smooth(1.0, Frame::Body, Y, 90.0),
        hold(1.0),
        smooth(1.0, Frame::Body, Y, -360.0),
        hold(1.0),
        smooth(1.5, Frame::Body, [0.0, 1.0, -1.0], -360.0),
        hold(1.0),
        smooth(1.0, Frame::Body, X, 180.0),
        smooth(1.0, Frame::Body, Y, 180.0),
        hold(4.3),
    ];
    s.vibration = mild_vibration();
    s
}

/// Full yaw turns: six turns at 360 °/s, fast spins about the tilted body z at 720 °/s, and
/// turns about the vertical while the pitch swings.
pub fn yaw_spins() -> ScenarioSpec {
    let mut s = base(
        "yaw-spins: spin-up to 360 °/s for six turns, a 720 °/s spin about the body z tilted \
         30°, yaw turns while pitching ±40°",
        40.0,
        [10.0, 0.0, -60.0],
    );
    let ramp = |from_dps, to_dps| AngleProfile::Ramp { from_dps, to_dps };
    s.rotation = vec![
        hold(2.0),
        RotationSegment::one(2.0, Frame::World, Z, ramp(0.0, 360.0)),
        RotationSegment::one(
            6.0,
            Frame::World,
            Z,
            AngleProfile::ConstantRate { rate_dps: 360.0 },
        ),
        RotationSegment::one(2.0, Frame::World, Z, ramp(360.0, 0.0)),
        hold(1.0),
        smooth(1.0, Frame::Body, X, 20.0),
        RotationSegment::one(1.5, Frame::Body, Z, ramp(0.0, -720.0)),
        RotationSegment::one(
            4.0,
            Frame::Body,
            Z,
            AngleProfile::ConstantRate { rate_dps: -720.0 },
        ),
        RotationSegment::one(1.5, Frame::Body, Z, ramp(-720.0, 0.0)),
        hold(1.0),
        smooth(1.0, Frame::Body, X, -30.0),
        hold(1.0),
        segment(
            8.0,
            vec![
                AxisRotation {
                    axis: Z,
                    frame: Frame::World,
                    profile: AngleProfile::Smooth { angle_deg: -900.0 },
                },
                swing(Frame::Body, Y, 40.0, 0.5),
            ],
        ),
        hold(8.0),
    ];
    s.vibration = mild_vibration();
    s
}

/// Tumbling: three rotations at once about non-commuting axes, up to about 25 rad/s.
pub fn tumble() -> ScenarioSpec {
    let mut s = base(
        "tumble: simultaneous rotations about three non-commuting axes (coning), peak rate \
         about 25 rad/s",
        36.0,
        [-15.0, 10.0, 120.0],
    );
    s.rotation = vec![
        hold(2.0),
        segment(
            6.0,
            vec![
                swing(Frame::World, Z, 150.0, 0.5),
                swing(Frame::Body, X, 80.0, 1.0),
                swing(Frame::Body, Y, 50.0, 1.5),
            ],
        ),
        hold(2.0),
        segment(
            4.0,
            vec![
                swing(Frame::World, [0.3, -0.2, 1.0], 120.0, 1.0),
                swing(Frame::Body, [1.0, 1.0, 0.0], 90.0, 2.0),
                swing(Frame::Body, [0.0, 1.0, 1.0], 45.0, 3.0),
            ],
        ),
        hold(2.0),
        segment(
            8.0,
            vec![
                AxisRotation {
                    axis: Z,
                    frame: Frame::World,
                    profile: AngleProfile::Smooth { angle_deg: 1080.0 },
                },
                swing(Frame::Body, X, 170.0, 0.5),
                swing(Frame::Body, Y, 60.0, 2.0),
            ],
        ),
        hold(2.0),
        segment(
            6.0,
            vec![
                swing(Frame::Body, [1.0, 0.0, 0.3], 200.0, 1.0),
                swing(Frame::Body, [0.0, 1.0, 0.0], 100.0, 1.5),
            ],
        ),
        hold(4.0),
    ];
    s.vibration = mild_vibration();
    s
}

/// Hover-like motion under strong rotor vibration: tones from 87 to 261 Hz (wandering with
/// rotor speed; aliased at 100 and 400 Hz), one at 201 Hz that aliases to about 1 Hz at a
/// 100 Hz rate, vibration on the gyro, and broadband noise, from t = 3 s (motors on).
pub fn rotor_vibration() -> ScenarioSpec {
    let mut s = base(
        "rotor-vibration: gentle hover motion; from 3 s rotor tones 87–261 Hz on the \
         accelerometer (to ±4 m/s², wandering ±10 Hz, one at 201 Hz aliasing to ~1 Hz at \
         100 Hz), gyro tones, broadband noise",
        40.0,
        [3.0, -4.0, 75.0],
    );
    s.rotation = vec![
        hold(2.0),
        segment(
            20.0,
            vec![
                swing(Frame::World, Z, 60.0, 0.05),
                swing(Frame::Body, X, 15.0, 0.3),
                swing(Frame::Body, Y, 12.0, 0.2),
            ],
        ),
        segment(
            10.0,
            vec![
                swing(Frame::Body, X, 30.0, 0.5),
                swing(Frame::Body, Y, 25.0, 0.4),
            ],
        ),
        hold(8.0),
    ];
    let tone = |f, a: V3, wander_hz, phase_deg| Tone {
        frequency_hz: f,
        amplitude: a,
        phase_deg,
        wander_hz,
        wander_period_s: 6.0,
    };
    s.vibration = Vibration {
        start_s: 3.0,
        acc_tones: vec![
            tone(87.0, [2.0, 2.0, 4.0], 10.0, [0.0, 90.0, 45.0]),
            tone(173.0, [1.5, 1.5, 3.0], 10.0, [30.0, 0.0, 200.0]),
            tone(261.0, [1.0, 1.0, 2.0], 8.0, [10.0, 100.0, 0.0]),
            tone(201.0, [0.5, 0.5, 1.0], 1.5, [0.0, 120.0, 240.0]),
        ],
        gyro_tones: vec![
            tone(87.0, [0.05, 0.05, 0.02], 10.0, [0.0, 90.0, 0.0]),
            tone(173.0, [0.03, 0.03, 0.01], 10.0, [45.0, 0.0, 0.0]),
        ],
        acc_broadband_std_mps2: 1.0,
        gyro_broadband_std_radps: dps(0.5),
    };
    s
}

/// Linear acceleration: a forward dash at 7 m/s² for seconds and back, a sideways dash while
/// rolling, a climb, a dash while yawing, and a tilted (multirotor-like) dash.
pub fn dash() -> ScenarioSpec {
    let mut s = base(
        "dash: sustained 5–8 m/s² accelerations for 2–3 s (forward and back, sideways while \
         rolling, vertical, while yawing, tilted as a multirotor)",
        40.0,
        [0.0, 0.0, 30.0],
    );
    let push = |start_s, duration_s, accel_mps2| TranslationEvent::Push {
        start_s,
        duration_s,
        accel_mps2,
        shape: PulseShape::Plateau,
    };
    let (c, sn) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    // Body x at yaw 30° points (cos 30°, sin 30°, 0) in ENU, body y (−sin 30°, cos 30°, 0).
    let fwd = |a: f64| [a * c, a * sn, 0.0];
    let left = |a: f64| [-a * sn, a * c, 0.0];
    s.translation = vec![
        push(3.0, 3.0, fwd(7.0)),
        push(6.5, 3.0, fwd(-7.0)),
        push(11.0, 2.5, left(6.0)),
        push(14.0, 2.5, left(-6.0)),
        push(18.0, 2.0, [0.0, 0.0, 5.0]),
        push(20.5, 2.0, [0.0, 0.0, -5.0]),
        push(24.0, 3.0, fwd(8.0)),
        push(27.5, 3.0, fwd(-8.0)),
        push(32.0, 2.5, fwd(6.0)),
        push(35.0, 2.5, fwd(-6.0)),
    ];
    s.rotation = vec![
        hold(11.0),
        segment(6.0, vec![swing(Frame::Body, X, 20.0, 0.5)]),
        hold(7.0),
        segment(
            7.0,
            vec![AxisRotation {
                axis: Z,
                frame: Frame::World,
                profile: AngleProfile::Smooth { angle_deg: 360.0 },
            }],
        ),
        hold(0.5),
        // A multirotor tilts nose down into the dash and nose up to brake (31° = atan(6/g)).
        smooth(0.5, Frame::Body, Y, 31.0),
        hold(1.5),
        smooth(1.0, Frame::Body, Y, -62.0),
        hold(3.0),
        smooth(0.5, Frame::Body, Y, 31.0),
        hold(2.0),
    ];
    s.vibration = mild_vibration();
    s
}

/// The banked turn's speed, m/s.
pub const TURN_SPEED_MPS: f64 = 12.0;

/// The turn rate (°/s, positive to the left) of a coordinated level turn at `bank_deg`
/// (positive = right side down, so a right turn) at [`TURN_SPEED_MPS`].
pub fn coordinated_turn_rate_dps(bank_deg: f64) -> f64 {
    -(G * bank_deg.to_radians().tan() / TURN_SPEED_MPS).to_degrees()
}

/// Coordinated banked turns: speed up to 12 m/s, one full circle to the right banked 30°
/// and one to the left banked 45°, the accelerometer along the body z with |a| = g/cos(bank).
pub fn banked_turn() -> ScenarioSpec {
    let (r1, r2) = (
        coordinated_turn_rate_dps(30.0),
        coordinated_turn_rate_dps(-45.0),
    );
    coordinated_turns(
        "banked-turn: 12 m/s, a full circle to the right at 30° bank, one to the left at 45°: \
         coordinated (the accelerometer reads g/cos(bank) along the body z for 13 s and 8 s)",
        (30.0, 360.0 / r1.abs()),
        (-45.0, 360.0 / r2.abs()),
    )
}

/// Two coordinated turns at 12 m/s, `(bank_deg, duration_s)` each (positive bank: to the
/// right): 0–2 s rest, 2–7 s speed up (heading 0 = East), 7–8.5 s roll in, the first turn, 2 s
/// rolling across, the second, 1.5 s rolling out, slowing down.
fn coordinated_turns(description: &str, first: (f64, f64), second: (f64, f64)) -> ScenarioSpec {
    let mut s = base(description, 0.0, [0.0, 0.0, 0.0]);
    let v = TURN_SPEED_MPS;
    let ((b1, d1), (b2, d2)) = (first, second);
    let (r1, r2) = (coordinated_turn_rate_dps(b1), coordinated_turn_rate_dps(b2));
    let t1 = 8.5;
    let t2 = t1 + d1 + 2.0;
    let t3 = t2 + d2 + 1.5;
    s.translation = vec![
        TranslationEvent::Push {
            start_s: 2.0,
            duration_s: 5.0,
            accel_mps2: [v / 4.0, 0.0, 0.0],
            shape: PulseShape::Plateau,
        },
        TranslationEvent::Turn {
            start_s: t1,
            duration_s: d1,
            speed_mps: v,
            heading_deg: 0.0,
            turn_rate_dps: r1,
        },
        TranslationEvent::Turn {
            start_s: t2,
            duration_s: d2,
            speed_mps: v,
            heading_deg: 0.0,
            turn_rate_dps: r2,
        },
        TranslationEvent::Push {
            start_s: t3 + 0.5,
            duration_s: 5.0,
            accel_mps2: [-v / 4.0, 0.0, 0.0],
            shape: PulseShape::Plateau,
        },
    ];
    let turn = |d, r| {
        RotationSegment::one(
            d,
            Frame::World,
            Z,
            AngleProfile::ConstantRate { rate_dps: r },
        )
    };
    s.rotation = vec![
        hold(7.0),
        smooth(1.5, Frame::Body, X, b1),
        turn(d1, r1),
        smooth(2.0, Frame::Body, X, b2 - b1),
        turn(d2, r2),
        smooth(1.5, Frame::Body, X, -b2),
    ];
    s.duration_s = (t3 + 8.0).round();
    s.vibration = mild_vibration();
    s
}

/// A hover whose rotor vibration is there from the very first sample and strong enough that a
/// single accelerometer sample points on average tens of degrees off the vertical: a filter
/// that starts from one sample starts far off, and one that then judges the accelerometer
/// disturbed for good never comes back.
pub fn vibration_start() -> ScenarioSpec {
    let mut s = base(
        "vibration-start: hover wobble under strong rotor vibration from the first sample \
         (tones 87–201 Hz to ±8 m/s² across the rotor plane, aliased; broadband 2 m/s²)",
        60.0,
        [4.0, -3.0, 30.0],
    );
    // Still for the first two seconds, as every scenario, but vibrating from the first sample.
    s.rotation = vec![
        hold(2.0),
        segment(
            58.0,
            vec![
                swing(Frame::World, Z, 20.0, 0.05),
                swing(Frame::Body, X, 5.0, 0.3),
                swing(Frame::Body, Y, 4.0, 0.2),
            ],
        ),
    ];
    s.vibration = strong_vibration(0.0, 2.0);
    s
}

/// Rotor tones across the rotor plane (the body's x and y) and along the thrust, aliased at
/// every rate of the set, from `start_s`, `scale` times the amplitudes of a mid-size
/// quad-rotor's.
fn strong_vibration(start_s: f64, scale: f64) -> Vibration {
    let tone = |f, a: V3, wander_hz, phase_deg| Tone {
        frequency_hz: f,
        amplitude: a.map(|x| x * scale),
        phase_deg,
        wander_hz,
        wander_period_s: 9.0,
    };
    Vibration {
        start_s,
        acc_tones: vec![
            tone(87.0, [4.0, 4.0, 3.0], 8.0, [0.0, 90.0, 45.0]),
            tone(173.0, [2.5, 2.5, 2.0], 8.0, [30.0, 0.0, 200.0]),
            tone(201.0, [1.0, 1.0, 0.5], 1.5, [0.0, 120.0, 240.0]),
        ],
        gyro_tones: vec![tone(87.0, [0.02, 0.02, 0.01], 8.0, [0.0, 90.0, 0.0])],
        acc_broadband_std_mps2: scale,
        gyro_broadband_std_radps: dps(0.3),
    }
}

/// Ten minutes of hover under strong rotor vibration (the accelerometer more than 2 m/s² off
/// g on most samples) with a gyro bias that drifts by a good fraction of a degree per second:
/// the product's own case, where an error that grows with time shows.
pub fn long_hover() -> ScenarioSpec {
    let mut s = base(
        "long-hover: 10 min of hover wobble under strong rotor vibration (from 3 s), the gyro \
         bias drifting (Markov 0.3 °/s over 60 s plus a rate random walk)",
        600.0,
        [2.0, 3.0, -40.0],
    );
    s.gyro = SensorModel {
        markov_std: dps(0.3),
        markov_tau_s: 60.0,
        random_walk: dps(0.005),
        ..hobby_gyro()
    };
    s.rotation = vec![
        hold(2.0),
        segment(
            590.0,
            vec![
                swing(Frame::World, Z, 45.0, 6.0 / 590.0),
                swing(Frame::Body, X, 8.0, 0.2),
                swing(Frame::Body, Y, 6.0, 0.1),
            ],
        ),
        hold(8.0),
    ];
    s.vibration = strong_vibration(3.0, 1.0);
    s
}

/// Coordinated turns held for long: 12 m/s, 40 s banked at 45° (five full circles), then 30 s
/// at 30° the other way, the accelerometer along the body z with |a| = g/cos(bank) throughout.
pub fn long_turns() -> ScenarioSpec {
    coordinated_turns(
        "long-turns: 12 m/s, 40 s banked 45° to the right, 30 s banked 30° to the left: \
         sustained coordinated turns (the accelerometer reads g/cos(bank) along the body z)",
        (45.0, 40.0),
        (-30.0, 30.0),
    )
}

/// Impacts of 5 to 30 g lasting 2–8 ms (half-sine knocks and full-sine jolts) in every
/// direction, during slow swings.
pub fn impacts() -> ScenarioSpec {
    let mut s = base(
        "impacts: knocks and jolts of 5–30 g lasting 2–8 ms in every direction, every ~2.5 s, \
         during slow swings",
        36.0,
        [-8.0, 6.0, 200.0],
    );
    let hits: [(f64, f64, V3, PulseShape); 12] = [
        (3.0037, 0.004, [0.0, 0.0, -5.0], PulseShape::HalfSine),
        (5.5071, 0.003, [10.0, 0.0, 0.0], PulseShape::HalfSine),
        (8.0013, 0.002, [0.0, 20.0, 0.0], PulseShape::FullSine),
        (10.5049, 0.005, [-7.0, 7.0, 3.0], PulseShape::HalfSine),
        (13.0021, 0.003, [0.0, 0.0, 30.0], PulseShape::HalfSine),
        (15.5093, 0.008, [5.0, -5.0, 0.0], PulseShape::FullSine),
        (18.0057, 0.002, [-25.0, 0.0, 10.0], PulseShape::HalfSine),
        (20.5031, 0.004, [0.0, -15.0, -15.0], PulseShape::HalfSine),
        (23.0077, 0.006, [8.0, 0.0, -8.0], PulseShape::FullSine),
        (25.5011, 0.003, [0.0, 0.0, -20.0], PulseShape::HalfSine),
        (28.0043, 0.005, [12.0, 12.0, 0.0], PulseShape::HalfSine),
        (30.5069, 0.002, [0.0, 30.0, 0.0], PulseShape::FullSine),
    ];
    s.translation = hits
        .iter()
        .map(|&(start_s, duration_s, g, shape)| TranslationEvent::Push {
            start_s,
            duration_s,
            accel_mps2: g.map(|x| x * G),
            shape,
        })
        .collect();
    s.rotation = vec![
        hold(2.0),
        segment(
            30.0,
            vec![
                swing(Frame::Body, X, 20.0, 0.2),
                swing(Frame::Body, Y, 15.0, 0.3),
            ],
        ),
        hold(4.0),
    ];
    s
}

/// A large turn-on gyro bias (4, −5, 3 °/s, as on EuRoC's flights) plus a fast Markov drift
/// (std 1 °/s, 30 s) and a rate random walk, during moderate motion with rests in between.
pub fn bias_drift() -> ScenarioSpec {
    let mut s = base(
        "bias-drift: turn-on gyro bias (4, −5, 3) °/s plus a first-order Markov drift of \
         1 °/s std over 30 s and a rate random walk; moderate motion with rests",
        60.0,
        [12.0, -7.0, 10.0],
    );
    s.gyro = SensorModel {
        noise_density: dps(0.01),
        bias: [dps(4.0), dps(-5.0), dps(3.0)],
        markov_std: dps(1.0),
        markov_tau_s: 30.0,
        random_walk: dps(0.01),
        ..Default::default()
    };
    s.rotation = vec![
        hold(4.0),
        smooth(3.0, Frame::World, Z, 90.0),
        hold(3.0),
        segment(
            8.0,
            vec![
                swing(Frame::Body, X, 30.0, 0.25),
                swing(Frame::Body, Y, 20.0, 0.5),
            ],
        ),
        hold(4.0),
        smooth(4.0, Frame::World, Z, -180.0),
        hold(3.0),
        smooth(2.0, Frame::Body, Y, 45.0),
        hold(3.0),
        smooth(2.0, Frame::Body, Y, -45.0),
        hold(4.0),
        segment(
            10.0,
            vec![
                AxisRotation {
                    axis: Z,
                    frame: Frame::World,
                    profile: AngleProfile::Smooth { angle_deg: 360.0 },
                },
                swing(Frame::Body, X, 25.0, 0.3),
            ],
        ),
        hold(10.0),
    ];
    s
}

/// Earth's field with noise and no disturbance, during full yaw turns, tilts and a 180° roll:
/// heading must be right at any attitude.
pub fn mag_turns() -> ScenarioSpec {
    let mut s = base(
        "mag-turns: magnetometer without disturbances; full yaw turns both ways, tilted \
         turns, a 180° roll held inverted",
        40.0,
        [4.0, 6.0, -100.0],
    );
    s.mag = Some(MagModel::default());
    s.rotation = vec![
        hold(2.0),
        smooth(4.0, Frame::World, Z, 360.0),
        hold(2.0),
        smooth(3.0, Frame::World, Z, -450.0),
        hold(2.0),
        segment(
            8.0,
            vec![
                AxisRotation {
                    axis: Z,
                    frame: Frame::World,
                    profile: AngleProfile::Smooth { angle_deg: 360.0 },
                },
                swing(Frame::Body, X, 35.0, 0.5),
                swing(Frame::Body, Y, 25.0, 0.25),
            ],
        ),
        hold(2.0),
        smooth(1.5, Frame::Body, X, 180.0),
        hold(3.0),
        smooth(3.0, Frame::World, Z, 120.0),
        hold(2.0),
        smooth(1.5, Frame::Body, X, -180.0),
        hold(6.0),
    ];
    s.vibration = mild_vibration();
    s
}

/// Magnetic disturbances in the world frame (flying past steel) and in the body frame (motor
/// currents, a payload), during yaw turns and tilts, with clean stretches to recover in.
pub fn mag_disturbed() -> ScenarioSpec {
    let mut s = base(
        "mag-disturbed: magnetometer with disturbances: world-frame (steel, 0.6 and 1.3 a.u.), \
         body-frame (0.5 a.u.), one during a yaw turn; clean stretches between",
        50.0,
        [-5.0, 3.0, 45.0],
    );
    let world = |start_s, duration_s, field_au, ramp_s| MagDisturbance {
        start_s,
        duration_s,
        field_au,
        frame: Frame::World,
        ramp_s,
    };
    s.mag = Some(MagModel {
        disturbances: vec![
            world(8.0, 6.0, [0.6, 0.0, 0.0], 1.0),
            MagDisturbance {
                start_s: 20.0,
                duration_s: 6.0,
                field_au: [0.3, -0.2, 0.35],
                frame: Frame::Body,
                ramp_s: 0.3,
            },
            world(31.0, 3.0, [0.0, -1.2, 0.5], 0.2),
            world(40.0, 5.0, [-0.4, 0.4, -0.3], 2.0),
        ],
        ..MagModel::default()
    });
    s.rotation = vec![
        hold(3.0),
        smooth(4.0, Frame::World, Z, 180.0),
        hold(2.0),
        segment(
            8.0,
            vec![
                swing(Frame::Body, X, 25.0, 0.25),
                swing(Frame::Body, Y, 20.0, 0.5),
            ],
        ),
        hold(1.0),
        smooth(5.0, Frame::World, Z, -360.0),
        hold(3.0),
        smooth(4.0, Frame::World, Z, 90.0),
        hold(2.0),
        smooth(3.0, Frame::World, Z, -135.0),
        hold(3.0),
        smooth(4.0, Frame::World, Z, 270.0),
        hold(8.0),
    ];
    s.vibration = mild_vibration();
    s
}

/// The hard iron of the calibration profiles: (0.2, −0.15, 0.16) a.u., 30 % of the unit field.
pub const CALIBRATION_HARD_IRON_AU: V3 = [0.2, -0.15, 0.16];

/// The soft iron of the calibration profiles: ±15 % on x and y (eigenvalues 0.84, 1.0, 1.16),
/// symmetric, with cross terms of a few per cent.
pub const CALIBRATION_SOFT_IRON: [[f64; 3]; 3] =
    [[1.15, 0.05, -0.03], [0.05, 0.85, 0.04], [-0.03, 0.04, 1.0]];

/// The magnetometer of the calibration profiles: Earth's field as in [`MagModel::default`],
/// distorted by [`CALIBRATION_HARD_IRON_AU`] and [`CALIBRATION_SOFT_IRON`].
pub fn distorted_mag() -> MagModel {
    MagModel {
        hard_iron_au: CALIBRATION_HARD_IRON_AU,
        soft_iron: CALIBRATION_SOFT_IRON,
        ..MagModel::default()
    }
}

/// A magnetometer calibration by hand: the vehicle rolled through a full turn at every pitch
/// from −90° to +90° in steps of 30°, then yawed level, so the field is seen from every
/// direction; hard and soft iron of known values ([`distorted_mag`]), motors off.
pub fn mag_calibration() -> ScenarioSpec {
    let mut s = base(
        "mag-calibration: full rolls at every pitch from −90° to +90° (30° steps), a level yaw \
         turn; magnetometer with hard iron 30 % of the field and soft iron ±15 %",
        52.0,
        [0.0, -90.0, 0.0],
    );
    s.rate_hz = 100.0;
    s.mag = Some(distorted_mag());
    let mut rotation = vec![hold(1.0)];
    for step in 0..7 {
        if step > 0 {
            rotation.push(smooth(1.5, Frame::Body, Y, 30.0));
        }
        rotation.push(smooth(5.0, Frame::Body, X, 360.0));
    }
    rotation.push(smooth(1.5, Frame::Body, Y, -90.0));
    rotation.push(smooth(5.0, Frame::World, Z, 360.0));
    rotation.push(hold(1.0));
    s.rotation = rotation;
    s
}

/// `mag-turns` with the magnetometer of [`mag_calibration`]: the heading test of a
/// calibration (fuse it with and without the fitted `[fuser.calibration]`).
pub fn mag_distorted() -> ScenarioSpec {
    let mut s = mag_turns();
    s.description = format!(
        "mag-distorted: {} (hard iron 30 %, soft iron ±15 %)",
        s.description.trim_start_matches("mag-turns: ")
    );
    s.mag = Some(distorted_mag());
    s
}

/// The accelerometer bias of [`six_position`], m/s².
pub const SIX_POSITION_ACC_BIAS: V3 = [0.2, -0.2, 0.2];
/// Its scale errors (the sensor reads (1 + e)·the truth).
pub const SIX_POSITION_ACC_SCALE: V3 = [0.01, -0.01, 0.01];
/// Its gyro bias, rad/s.
pub const SIX_POSITION_GYRO_BIAS: V3 = [0.02, -0.03, 0.01];

/// The six-position test and four poses between the faces, 5 s still each: an accelerometer
/// with the biases [`SIX_POSITION_ACC_BIAS`] and scale errors [`SIX_POSITION_ACC_SCALE`], a gyro
/// with the bias [`SIX_POSITION_GYRO_BIAS`], no vibration (100 Hz, 70 s).
pub fn six_position() -> ScenarioSpec {
    let mut s = base(
        "six-position: each axis up and down, then four poses between, 5 s still each; \
         accelerometer bias 0.2 m/s² and scale error 1 % per axis",
        70.0,
        [0.0, 0.0, 30.0],
    );
    s.rate_hz = 100.0;
    s.acc = SensorModel {
        noise_density: 150e-6 * G,
        bias: SIX_POSITION_ACC_BIAS,
        scale_error: SIX_POSITION_ACC_SCALE,
        ..Default::default()
    };
    s.gyro = SensorModel {
        noise_density: hobby_gyro().noise_density,
        bias: SIX_POSITION_GYRO_BIAS,
        ..Default::default()
    };
    let still = || hold(5.0);
    s.rotation = vec![
        still(),
        smooth(2.0, Frame::Body, X, 90.0),
        still(),
        smooth(2.0, Frame::Body, X, 90.0),
        still(),
        smooth(2.0, Frame::Body, X, 90.0),
        still(),
        smooth(2.0, Frame::Body, X, 90.0),
        smooth(2.0, Frame::Body, Y, 90.0),
        still(),
        smooth(3.0, Frame::Body, Y, 180.0),
        still(),
        smooth(2.0, Frame::Body, Y, -45.0),
        still(),
        smooth(2.0, Frame::Body, X, 45.0),
        still(),
        smooth(2.0, Frame::Body, Y, -60.0),
        still(),
        smooth(2.0, Frame::Body, X, -100.0),
        still(),
    ];
    s
}

/// The static recording's default noise: an MTi-class gyro (white 1e-4 rad/s/√Hz, bias
/// instability 5e-5 rad/s, rate random walk 1e-6 rad/s/√s) and accelerometer (white 1e-3
/// m/s²/√Hz, bias instability 2e-4 m/s², random walk 1e-5 m/s²/√s), flicker between 0.5 s
/// and 20000 s, so the Allan curves show each term in its own decade.
pub fn static_noise() -> (SensorModel, SensorModel) {
    let model = |white, instability, walk| SensorModel {
        noise_density: white,
        bias_instability: instability,
        bias_instability_tau_s: [0.5, 20000.0],
        random_walk: walk,
        ..Default::default()
    };
    (model(1e-4, 5e-5, 1e-6), model(1e-3, 2e-4, 1e-5))
}

/// A static recording (no motion, slightly tilted) with the given gyro and accelerometer
/// noise, for `attitude tune`: 100 Hz, one hour by default.
pub fn static_recording(gyro: SensorModel, acc: SensorModel) -> ScenarioSpec {
    ScenarioSpec {
        description: "static: at rest, tilted 2°/−1°, known white noise, bias instability and \
                      random walk on both sensors"
            .to_owned(),
        rate_hz: 100.0,
        duration_s: 3600.0,
        initial_rpy_deg: [2.0, -1.0, 40.0],
        gyro,
        acc,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::super::scenario::{ScenarioSynth, TruthSample};
    use super::*;
    use shared::frames::{norm, rpy_from_quat, up_in_body};

    fn run(spec: ScenarioSpec, rate_hz: f64) -> (ScenarioSynth, Vec<TruthSample>) {
        let spec = ScenarioSpec { rate_hz, ..spec };
        let g = ScenarioSynth::new(spec.clone(), 1, spec.duration_s).unwrap();
        let v = g.clone().collect();
        (g, v)
    }

    fn t(s: &TruthSample) -> f64 {
        s.sample.t_device_ns as f64 * 1e-9
    }

    /// Longest stretch (s) over which `pred` holds sample after sample.
    fn longest(samples: &[TruthSample], dt: f64, pred: impl Fn(&TruthSample) -> bool) -> f64 {
        let (mut best, mut run) = (0usize, 0usize);
        for s in samples {
            run = if pred(s) { run + 1 } else { 0 };
            best = best.max(run);
        }
        best as f64 * dt
    }

    #[test]
    fn every_scenario_starts_at_rest_and_stays_finite_and_unit_at_1_khz() {
        for (name, spec) in hard_set() {
            let natural = spec.duration_s;
            let (g, v) = run(spec, 1000.0);
            assert_eq!(v.len() as f64, natural * 1000.0, "{name}");
            for s in &v {
                let q = s.sample.reference_q;
                let n = (q.iter().map(|c| c * c).sum::<f64>()).sqrt();
                assert!((n - 1.0).abs() < 1e-12, "{name}: |q| = {n}");
                let all = s.sample.gyro_radps.iter().chain(&s.sample.acc_mps2);
                assert!(all.chain(&s.sample.mag_au).all(|x| x.is_finite()), "{name}");
            }
            for k in 0..20 {
                let truth = g.truth_at(0.1 * k as f64);
                assert_eq!(truth.rate_radps, [0.0; 3], "{name} moves before 2 s");
                assert_eq!(
                    truth.kinematics.a, [0.0; 3],
                    "{name} accelerates before 2 s"
                );
            }
            assert!(
                g.boundaries_s().last().copied().unwrap_or(0.0) <= natural + 1e-9,
                "{name}: the motion outlasts the scenario"
            );
        }
    }

    #[test]
    fn flips_pitch_through_plus_and_minus_90_and_roll_to_180_held_inverted() {
        let (_, v) = run(flips(), 400.0);
        let rpy: Vec<_> = v
            .iter()
            .map(|s| rpy_from_quat(s.sample.reference_q).map(f64::to_degrees))
            .collect();
        assert!(rpy.iter().any(|a| a[1] > 89.9), "pitch +90° reached");
        assert!(rpy.iter().any(|a| a[1] < -89.9), "pitch −90° reached");
        assert!(rpy.iter().any(|a| a[0].abs() > 179.9), "roll 180° reached");
        let inverted = longest(&v, 1.0 / 400.0, |s| {
            up_in_body(s.sample.reference_q)[2] < -0.999
        });
        assert!(inverted >= 2.0, "held inverted {inverted} s");
        let nose_down = longest(&v, 1.0 / 400.0, |s| {
            rpy_from_quat(s.sample.reference_q)[1].to_degrees() > 89.0
        });
        assert!(nose_down >= 3.0, "held at pitch 90° {nose_down} s");
        let peak = v
            .iter()
            .map(|s| norm(s.sample.gyro_radps))
            .fold(0.0, f64::max);
        assert!(
            peak.to_degrees() > 700.0,
            "peak rate {} °/s",
            peak.to_degrees()
        );
    }

    #[test]
    fn yaw_spins_turn_the_heading_many_full_turns_at_up_to_720_dps() {
        let (_, v) = run(yaw_spins(), 400.0);
        // Heading of the body x axis projected on the horizontal, unwrapped.
        let mut total = 0.0f64;
        let mut most = 0.0f64;
        let mut prev = None;
        for s in &v {
            let x = shared::frames::rotate(s.sample.reference_q, [1.0, 0.0, 0.0]);
            let h = x[1].atan2(x[0]);
            if let Some(p) = prev {
                total += shared::frames::wrap_pi(h - p);
                most = most.max(total.abs());
            }
            prev = Some(h);
        }
        assert!(
            most.to_degrees() > 6.0 * 360.0,
            "{} turns",
            most.to_degrees() / 360.0
        );
        let peak = v
            .iter()
            .map(|s| norm(s.sample.gyro_radps))
            .fold(0.0, f64::max);
        assert!(
            (peak.to_degrees() - 720.0).abs() < 30.0,
            "peak {} °/s",
            peak.to_degrees()
        );
    }

    #[test]
    fn tumble_rotates_about_several_axes_at_once_at_about_25_rad_per_s() {
        let (g, v) = run(tumble(), 1000.0);
        let peak = v
            .iter()
            .map(|s| norm(g.truth_at(t(s)).rate_radps))
            .fold(0.0, f64::max);
        assert!((18.0..=30.0).contains(&peak), "peak {peak} rad/s");
        let multi = v
            .iter()
            .filter(|s| {
                let w = g.truth_at(t(s)).rate_radps;
                w.iter().filter(|c| c.abs() > 3.0).count() >= 2
            })
            .count();
        assert!(multi > 5000, "{multi} samples with two axes above 3 rad/s");
    }

    #[test]
    fn rotor_vibration_shakes_the_accelerometer_from_3_s_on() {
        let (g, v) = run(rotor_vibration(), 400.0);
        let rms = |from: f64, to: f64| {
            let d: Vec<f64> = v
                .iter()
                .filter(|s| t(s) >= from && t(s) < to)
                .map(|s| {
                    let f = g.truth_at(t(s)).specific_force_mps2;
                    (0..3)
                        .map(|k| (s.sample.acc_mps2[k] - f[k]).powi(2))
                        .sum::<f64>()
                })
                .collect();
            (d.iter().sum::<f64>() / d.len() as f64).sqrt()
        };
        assert!(
            rms(0.0, 3.0) < 0.1,
            "quiet before the motors: {}",
            rms(0.0, 3.0)
        );
        assert!(rms(3.0, 40.0) > 3.0, "shaking after: {}", rms(3.0, 40.0));
    }

    #[test]
    fn dash_accelerates_at_5_to_8_mps2_for_seconds() {
        let (g, v) = run(dash(), 100.0);
        let horizontal = |s: &TruthSample| {
            let a = g.truth_at(t(s)).kinematics.a;
            a[0].hypot(a[1])
        };
        let sustained = longest(&v, 0.01, |s| horizontal(s) >= 5.0);
        assert!(sustained >= 2.0, "5 m/s² held for {sustained} s");
        let peak = v.iter().map(horizontal).fold(0.0, f64::max);
        assert!((7.9..=8.0 + 1e-9).contains(&peak), "peak {peak}");
    }

    #[test]
    fn banked_turn_is_coordinated_the_accelerometer_along_body_z_at_g_over_cos_bank() {
        let spec = banked_turn();
        let (g, v) = run(spec, 100.0);
        for bank in [30f64, 45.0] {
            let expected = 9.80665 / bank.to_radians().cos();
            let held = longest(&v, 0.01, |s| {
                let f = g.truth_at(t(s)).specific_force_mps2;
                f[0].abs() < 1e-9 && f[1].abs() < 1e-9 && (f[2] - expected).abs() < 1e-9
            });
            let turn = 360.0 / coordinated_turn_rate_dps(bank).abs();
            assert!(held >= turn - 0.05, "bank {bank}: {held} s of {turn}");
        }
    }

    #[test]
    fn impacts_reach_30_g_and_a_1_khz_sensor_sees_them() {
        let (g, v) = run(impacts(), 1000.0);
        let fine = g
            .spec()
            .translation
            .iter()
            .flat_map(|e| {
                let (a, b) = e.span_s();
                (0..=100).map(move |k| a + (b - a) * k as f64 / 100.0)
            })
            .map(|t| norm(g.truth_at(t).specific_force_mps2))
            .fold(0.0, f64::max);
        assert!(fine / 9.80665 > 29.0, "peak {} g", fine / 9.80665);
        let sampled = v
            .iter()
            .filter(|s| norm(s.sample.acc_mps2) > 5.0 * 9.80665)
            .count();
        assert!(sampled >= 8, "{sampled} samples above 5 g");
    }

    #[test]
    fn bias_drift_starts_near_its_turn_on_bias_and_drifts() {
        let (_, v) = run(bias_drift(), 100.0);
        let b0 = v[0].gyro_bias_radps.map(f64::to_degrees);
        for (k, want) in [4.0, -5.0, 3.0].into_iter().enumerate() {
            assert!((b0[k] - want).abs() < 3.0, "axis {k}: {} °/s", b0[k]);
        }
        let spread = (0..3)
            .map(|k| {
                let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| {
                    let b = s.gyro_bias_radps[k].to_degrees();
                    (lo.min(b), hi.max(b))
                });
                hi - lo
            })
            .fold(0.0, f64::max);
        assert!(spread > 0.5, "the bias moves by {spread} °/s");
    }

    #[test]
    fn mag_scenarios_carry_the_field_and_mag_disturbed_disturbs_it() {
        let field_error = |spec: ScenarioSpec| {
            let (_, v) = run(spec, 100.0);
            assert!(v.iter().all(|s| s.sample.has(shared::SampleFlags::MAG)));
            v.iter()
                .map(|s| {
                    let expected = shared::frames::rotate(
                        super::super::motion::conj(s.sample.reference_q),
                        MagModel::default().field_enu_au,
                    );
                    let d: V3 = std::array::from_fn(|k| s.sample.mag_au[k] - expected[k]);
                    norm(d)
                })
                .fold(0.0, f64::max)
        };
        assert!(field_error(mag_turns()) < 0.05);
        assert!(field_error(mag_disturbed()) > 1.0);
        let no_mag = hard_set()
            .into_iter()
            .filter(|(_, s)| s.mag.is_none())
            .count();
        assert_eq!(no_mag, 11);
    }

    #[test]
    fn static_recording_does_not_move() {
        let (gyro, acc) = static_noise();
        let mut spec = static_recording(gyro, acc);
        spec.duration_s = 10.0;
        let (g, v) = run(spec, 100.0);
        assert!(v
            .iter()
            .all(|s| s.sample.reference_q == v[0].sample.reference_q));
        assert_eq!(g.truth_at(5.0).rate_radps, [0.0; 3]);
    }
}
