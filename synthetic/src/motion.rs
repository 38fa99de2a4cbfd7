//! The truth of the motion model, in closed form: the attitude from segments of body rotation,
//! the position from world-frame acceleration events.
//!
//! **Attitude.** A timeline of segments, one after the other from t = 0; after the last one the
//! body holds still. A segment composes rotations about fixed axes, each with an analytic angle
//! θₖ(τ) (τ = time into the segment):
//!
//! ```text
//! q(τ) = q_start ⊗ exp(u₁θ₁(τ)/2) ⊗ exp(u₂θ₂(τ)/2) ⊗ …
//! ω(τ) = Σₖ (Fₖ₊₁ ⊗ … ⊗ Fₙ)ᵀ · uₖ·θ̇ₖ(τ)          (body frame, Fₖ = exp(uₖθₖ/2))
//! ```
//!
//! so the attitude and the body rate are exact at any time, at any attitude (no Euler angles,
//! nothing to integrate), and the same at every sample rate. The first rotation of a segment
//! turns about an axis fixed in the world; each further one about its axis as carried along by
//! the ones before (intrinsic composition): two of them make a coning or tumbling motion.
//!
//! **Position.** A sum of world-frame events, each with closed-form position, velocity and
//! acceleration: pushes (a pulse of acceleration along a fixed direction) and level turns (the
//! centripetal acceleration of a circle flown at a constant speed).

use serde::{Deserialize, Serialize};
use shared::frames::{norm, quat_mul, rotate, Quat, V3};
use std::f64::consts::{PI, TAU};

/// How the angle of one rotation evolves over its segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum AngleProfile {
    /// Turn by `angle_deg` (degrees) from rest to rest: the rate is a raised cosine, zero at
    /// both ends, peak 2·angle/duration.
    Smooth {
        /// Total angle, degrees.
        angle_deg: f64,
    },
    /// Turn at a constant rate, °/s.
    ConstantRate {
        /// Rate, °/s.
        rate_dps: f64,
    },
    /// Change the rate from `from_dps` to `to_dps` (°/s) along a half cosine.
    Ramp {
        /// Rate at the segment's start, °/s.
        from_dps: f64,
        /// Rate at the segment's end, °/s.
        to_dps: f64,
    },
    /// Swing: θ(τ) = A·(sin(2πfτ + φ) − sin φ), so the angle starts at 0. With φ = −90° and a
    /// whole number of periods the swing starts and ends at rest.
    Oscillation {
        /// Amplitude A, degrees.
        amplitude_deg: f64,
        /// Frequency f, Hz.
        frequency_hz: f64,
        /// Phase φ, degrees. Default 0.
        #[serde(default)]
        phase_deg: f64,
    },
}

impl AngleProfile {
    /// Angle (rad) and rate (rad/s) at `tau` seconds into a segment of `duration` seconds.
    pub fn at(&self, tau: f64, duration: f64) -> (f64, f64) {
        match *self {
            AngleProfile::Smooth { angle_deg } => {
                let a = angle_deg.to_radians();
                let x = TAU * tau / duration;
                (
                    a * (tau / duration - x.sin() / TAU),
                    a / duration * (1.0 - x.cos()),
                )
            }
            AngleProfile::ConstantRate { rate_dps } => {
                let r = rate_dps.to_radians();
                (r * tau, r)
            }
            AngleProfile::Ramp { from_dps, to_dps } => {
                let (r0, r1) = (from_dps.to_radians(), to_dps.to_radians());
                let x = PI * tau / duration;
                (
                    r0 * tau + 0.5 * (r1 - r0) * (tau - duration * x.sin() / PI),
                    r0 + 0.5 * (r1 - r0) * (1.0 - x.cos()),
                )
            }
            AngleProfile::Oscillation {
                amplitude_deg,
                frequency_hz,
                phase_deg,
            } => {
                let (a, w, ph) = (
                    amplitude_deg.to_radians(),
                    TAU * frequency_hz,
                    phase_deg.to_radians(),
                );
                (
                    a * ((w * tau + ph).sin() - ph.sin()),
                    a * w * (w * tau + ph).cos(),
                )
            }
        }
    }

    fn values(&self) -> Vec<f64> {
        match *self {
            AngleProfile::Smooth { angle_deg } => vec![angle_deg],
            AngleProfile::ConstantRate { rate_dps } => vec![rate_dps],
            AngleProfile::Ramp { from_dps, to_dps } => vec![from_dps, to_dps],
            AngleProfile::Oscillation {
                amplitude_deg,
                frequency_hz,
                phase_deg,
            } => vec![amplitude_deg, frequency_hz, phase_deg],
        }
    }
}

/// Which frame a vector is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Frame {
    /// The body frame (x forward, y left, z up); for a rotation, the body at the segment's start.
    #[default]
    Body,
    /// The world frame (ENU).
    World,
}

/// One rotation of a segment: an axis and how far the body turns about it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisRotation {
    /// The axis (any length but zero; normalised).
    pub axis: V3,
    /// The frame the axis is given in, at the segment's start. Default `body`.
    #[serde(default)]
    pub frame: Frame,
    /// The angle over time.
    pub profile: AngleProfile,
}

/// A stretch of time with its rotations (none: the body holds its attitude).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationSegment {
    /// Length, s (> 0).
    pub duration_s: f64,
    /// Rotations composed in order (see the module docs). Default: none.
    #[serde(default)]
    pub rotations: Vec<AxisRotation>,
}

impl RotationSegment {
    /// A segment that holds the attitude for `duration_s`.
    pub fn hold(duration_s: f64) -> Self {
        Self {
            duration_s,
            rotations: Vec::new(),
        }
    }

    /// A segment of one rotation.
    pub fn one(duration_s: f64, frame: Frame, axis: V3, profile: AngleProfile) -> Self {
        Self {
            duration_s,
            rotations: vec![AxisRotation {
                axis,
                frame,
                profile,
            }],
        }
    }
}

/// A motion definition that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A segment's length is not finite and positive.
    #[error("rotation segment {index}: duration_s = {value} must be finite and > 0")]
    SegmentDuration {
        /// The segment, from 0.
        index: usize,
        /// The value.
        value: f64,
    },
    /// An axis is zero or not finite.
    #[error("rotation segment {index}: axis {axis:?} must be finite and non-zero")]
    Axis {
        /// The segment, from 0.
        index: usize,
        /// The axis.
        axis: V3,
    },
    /// A profile value is not finite.
    #[error("rotation segment {index}: the angle profile has a value that is not finite")]
    Profile {
        /// The segment, from 0.
        index: usize,
    },
    /// A translation event has a bad value.
    #[error("translation event {index}: {what}")]
    Event {
        /// The event, from 0.
        index: usize,
        /// What is wrong.
        what: &'static str,
    },
}

#[derive(Debug, Clone)]
struct BuiltSegment {
    start_s: f64,
    duration_s: f64,
    q_start: Quat,
    /// Unit axes in the segment-start body frame, with their profiles.
    factors: Vec<(V3, AngleProfile)>,
}

/// The attitude over time: exact quaternion (body → ENU) and body rate at any time.
#[derive(Debug, Clone)]
pub struct AttitudeTimeline {
    initial: Quat,
    segments: Vec<BuiltSegment>,
    end_q: Quat,
}

impl AttitudeTimeline {
    /// Builds the timeline from the attitude at t = 0 and the segments.
    pub fn new(initial: Quat, segments: &[RotationSegment]) -> Result<Self, MotionError> {
        let mut q = normalized(initial);
        let mut start_s = 0.0;
        let mut built = Vec::with_capacity(segments.len());
        for (index, seg) in segments.iter().enumerate() {
            if !(seg.duration_s.is_finite() && seg.duration_s > 0.0) {
                return Err(MotionError::SegmentDuration {
                    index,
                    value: seg.duration_s,
                });
            }
            let mut factors = Vec::with_capacity(seg.rotations.len());
            for r in &seg.rotations {
                let n = norm(r.axis);
                if !(n.is_finite() && n > 0.0) {
                    return Err(MotionError::Axis {
                        index,
                        axis: r.axis,
                    });
                }
                if !r.profile.values().iter().all(|v| v.is_finite()) {
                    return Err(MotionError::Profile { index });
                }
                let unit = r.axis.map(|c| c / n);
                let body = match r.frame {
                    Frame::Body => unit,
                    Frame::World => rotate(conj(q), unit),
                };
                factors.push((body, r.profile));
            }
            let b = BuiltSegment {
                start_s,
                duration_s: seg.duration_s,
                q_start: q,
                factors,
            };
            q = normalized(b.at(seg.duration_s).0);
            start_s += seg.duration_s;
            built.push(b);
        }
        Ok(Self {
            initial: normalized(initial),
            segments: built,
            end_q: q,
        })
    }

    /// When the last segment ends, s.
    pub fn end_s(&self) -> f64 {
        self.segments
            .last()
            .map_or(0.0, |s| s.start_s + s.duration_s)
    }

    /// The times at which one segment ends and the next begins (the rate may jump there).
    pub fn boundaries_s(&self) -> Vec<f64> {
        self.segments
            .iter()
            .map(|s| s.start_s + s.duration_s)
            .collect()
    }

    /// Attitude (body → ENU, scalar first) and body rate (rad/s) at `t` seconds.
    pub fn at(&self, t: f64) -> (Quat, V3) {
        if t <= 0.0 || self.segments.is_empty() {
            return (self.initial, [0.0; 3]);
        }
        // The last segment that starts at or before t.
        let i = self.segments.partition_point(|s| s.start_s <= t) - 1;
        let seg = &self.segments[i];
        let tau = t - seg.start_s;
        if tau >= seg.duration_s {
            return (self.end_q, [0.0; 3]);
        }
        seg.at(tau)
    }
}

impl BuiltSegment {
    fn at(&self, tau: f64) -> (Quat, V3) {
        let mut q = self.q_start;
        let mut parts: Vec<(Quat, V3)> = Vec::with_capacity(self.factors.len());
        for (axis, profile) in &self.factors {
            let (angle, rate) = profile.at(tau, self.duration_s);
            let f = axis_angle(*axis, angle);
            q = quat_mul(q, f);
            parts.push((f, axis.map(|c| c * rate)));
        }
        // ω = Σₖ (Fₖ₊₁⋯Fₙ)ᵀ uₖθ̇ₖ, accumulated from the innermost rotation outwards.
        let mut omega = [0.0; 3];
        let mut inner = [1.0, 0.0, 0.0, 0.0];
        for (f, w) in parts.iter().rev() {
            let seen = rotate(conj(inner), *w);
            for k in 0..3 {
                omega[k] += seen[k];
            }
            inner = quat_mul(*f, inner);
        }
        (q, omega)
    }
}

/// The shape of a push's acceleration over its duration T.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PulseShape {
    /// Cosine edges of T/5 each and a flat top between: a sustained acceleration.
    /// Velocity change = peak·0.8·T.
    Plateau,
    /// Half a sine: an impact. Velocity change = peak·2T/π.
    HalfSine,
    /// One full sine: forward then back, no net velocity change (a jolt).
    FullSine,
}

impl PulseShape {
    /// Shape s(τ), its integral S₁ and double integral S₂ from 0, for τ in [0, T].
    fn integrals(self, tau: f64, t: f64) -> [f64; 3] {
        match self {
            PulseShape::HalfSine => {
                let x = PI * tau / t;
                let k = t / PI;
                [x.sin(), k * (1.0 - x.cos()), k * (tau - k * x.sin())]
            }
            PulseShape::FullSine => {
                let x = TAU * tau / t;
                let k = t / TAU;
                [x.sin(), k * (1.0 - x.cos()), k * (tau - k * x.sin())]
            }
            PulseShape::Plateau => {
                let e = t / 5.0;
                let rise = |u: f64| {
                    let x = PI * u / e;
                    [
                        0.5 * (1.0 - x.cos()),
                        0.5 * u - e / TAU * x.sin(),
                        0.25 * u * u - e * e / (2.0 * PI * PI) * (1.0 - x.cos()),
                    ]
                };
                if tau <= e {
                    return rise(tau);
                }
                let [_, s1e, s2e] = rise(e);
                let top = t - 2.0 * e;
                if tau <= e + top {
                    let u = tau - e;
                    return [1.0, s1e + u, s2e + s1e * u + 0.5 * u * u];
                }
                let (s1f, s2f) = (s1e + top, s2e + s1e * top + 0.5 * top * top);
                let u = tau - e - top;
                let x = PI * u / e;
                [
                    0.5 * (1.0 + x.cos()),
                    s1f + 0.5 * u + e / TAU * x.sin(),
                    s2f + s1f * u + 0.25 * u * u + e * e / (2.0 * PI * PI) * (1.0 - x.cos()),
                ]
            }
        }
    }
}

/// Something that moves the body's position (all vectors in the world frame, ENU).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TranslationEvent {
    /// A pulse of acceleration along a fixed world direction.
    Push {
        /// Start, s.
        start_s: f64,
        /// Length, s (> 0).
        duration_s: f64,
        /// Peak acceleration, m/s², world frame.
        accel_mps2: V3,
        /// Shape over time.
        shape: PulseShape,
    },
    /// A level circle at constant speed: adds the centripetal acceleration and the change of
    /// velocity direction to a body already moving at `speed_mps` along `heading_deg` (an
    /// earlier push must give it that velocity).
    Turn {
        /// Start, s.
        start_s: f64,
        /// Length, s (> 0).
        duration_s: f64,
        /// Ground speed, m/s.
        speed_mps: f64,
        /// Direction of travel at the start, degrees counter-clockwise from East (= yaw).
        heading_deg: f64,
        /// Turn rate, °/s (≠ 0; positive = counter-clockwise seen from above = to the left).
        turn_rate_dps: f64,
    },
}

/// Position, velocity and acceleration, world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Kinematics {
    /// Position, m.
    pub p: V3,
    /// Velocity, m/s.
    pub v: V3,
    /// Acceleration, m/s².
    pub a: V3,
}

impl TranslationEvent {
    /// Checks the event's values.
    pub fn check(&self, index: usize) -> Result<(), MotionError> {
        let bad = |what| Err(MotionError::Event { index, what });
        let (start, duration, finite) = match *self {
            TranslationEvent::Push {
                start_s,
                duration_s,
                accel_mps2,
                ..
            } => (
                start_s,
                duration_s,
                accel_mps2.iter().all(|v| v.is_finite()),
            ),
            TranslationEvent::Turn {
                start_s,
                duration_s,
                speed_mps,
                heading_deg,
                turn_rate_dps,
            } => {
                if !(turn_rate_dps.is_finite() && turn_rate_dps != 0.0) {
                    return bad("turn_rate_dps must be finite and non-zero");
                }
                (
                    start_s,
                    duration_s,
                    speed_mps.is_finite() && heading_deg.is_finite(),
                )
            }
        };
        if !(start.is_finite() && duration.is_finite() && duration > 0.0) {
            return bad("start_s must be finite and duration_s finite and > 0");
        }
        if !finite {
            return bad("every value must be finite");
        }
        Ok(())
    }

    /// When the event starts and ends, s (its acceleration may jump or kink there).
    pub fn span_s(&self) -> (f64, f64) {
        let (start, duration) = self.start_and_duration();
        (start, start + duration)
    }

    fn start_and_duration(&self) -> (f64, f64) {
        match *self {
            TranslationEvent::Push {
                start_s,
                duration_s,
                ..
            }
            | TranslationEvent::Turn {
                start_s,
                duration_s,
                ..
            } => (start_s, duration_s),
        }
    }

    /// This event's contribution at `t` seconds.
    pub fn at(&self, t: f64) -> Kinematics {
        let (start, duration) = self.start_and_duration();
        if t <= start {
            return Kinematics::default();
        }
        let tau = (t - start).min(duration);
        let after = (t - start - duration).max(0.0);
        let mut k = match *self {
            TranslationEvent::Push {
                accel_mps2, shape, ..
            } => {
                let [s, s1, s2] = shape.integrals(tau, duration);
                Kinematics {
                    p: accel_mps2.map(|c| c * s2),
                    v: accel_mps2.map(|c| c * s1),
                    a: accel_mps2.map(|c| c * s),
                }
            }
            TranslationEvent::Turn {
                speed_mps,
                heading_deg,
                turn_rate_dps,
                ..
            } => {
                let (v, r) = (speed_mps, turn_rate_dps.to_radians());
                let h0 = heading_deg.to_radians();
                let h = h0 + r * tau;
                let (s0, c0) = h0.sin_cos();
                let (s, c) = h.sin_cos();
                Kinematics {
                    p: [
                        v * ((s - s0) / r - c0 * tau),
                        v * ((c0 - c) / r - s0 * tau),
                        0.0,
                    ],
                    v: [v * (c - c0), v * (s - s0), 0.0],
                    a: [-v * r * s, v * r * c, 0.0],
                }
            }
        };
        if after > 0.0 {
            // Past its end an event leaves its velocity change: position goes on linearly.
            k.a = [0.0; 3];
            for i in 0..3 {
                k.p[i] += k.v[i] * after;
            }
        }
        k
    }
}

/// The sum of all events at `t` seconds.
pub fn kinematics_at(events: &[TranslationEvent], t: f64) -> Kinematics {
    let mut sum = Kinematics::default();
    for e in events {
        let k = e.at(t);
        for i in 0..3 {
            sum.p[i] += k.p[i];
            sum.v[i] += k.v[i];
            sum.a[i] += k.a[i];
        }
    }
    sum
}

/// The conjugate (inverse of a unit quaternion).
pub fn conj(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// The rotation by `angle` (rad) about unit `axis`.
pub fn axis_angle(axis: V3, angle: f64) -> Quat {
    let (s, c) = (0.5 * angle).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}

fn normalized(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    q.map(|c| c / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Body rate from the truth by central differences: ω = 2·vec(q* ⊗ q̇).
    fn rate_by_difference(tl: &AttitudeTimeline, t: f64, h: f64) -> V3 {
        let (a, b) = (tl.at(t - h).0, tl.at(t + h).0);
        let (q, _) = tl.at(t);
        let dq: Quat = std::array::from_fn(|i| (b[i] - a[i]) / (2.0 * h));
        let w = quat_mul(conj(q), dq);
        [2.0 * w[1], 2.0 * w[2], 2.0 * w[3]]
    }

    #[test]
    fn every_angle_profile_rate_is_the_derivative_of_its_angle() {
        let profiles = [
            AngleProfile::Smooth { angle_deg: 270.0 },
            AngleProfile::ConstantRate { rate_dps: -400.0 },
            AngleProfile::Ramp {
                from_dps: 30.0,
                to_dps: -250.0,
            },
            AngleProfile::Oscillation {
                amplitude_deg: 40.0,
                frequency_hz: 1.3,
                phase_deg: -90.0,
            },
        ];
        let (d, h) = (2.5, 1e-5);
        for p in profiles {
            for i in 1..50 {
                let tau = d * i as f64 / 50.0;
                let fd = (p.at(tau + h, d).0 - p.at(tau - h, d).0) / (2.0 * h);
                assert!((fd - p.at(tau, d).1).abs() < 1e-6, "{p:?} at {tau}");
            }
        }
        let (angle, rate) = AngleProfile::Smooth { angle_deg: 270.0 }.at(d, d);
        assert!((angle - 270f64.to_radians()).abs() < 1e-12 && rate.abs() < 1e-12);
    }

    #[test]
    fn a_composed_tumble_has_the_body_rate_of_its_quaternion() {
        let seg = RotationSegment {
            duration_s: 4.0,
            rotations: vec![
                AxisRotation {
                    axis: [0.0, 0.0, 1.0],
                    frame: Frame::World,
                    profile: AngleProfile::ConstantRate { rate_dps: 200.0 },
                },
                AxisRotation {
                    axis: [1.0, 0.5, 0.0],
                    frame: Frame::Body,
                    profile: AngleProfile::Oscillation {
                        amplitude_deg: 120.0,
                        frequency_hz: 0.7,
                        phase_deg: 10.0,
                    },
                },
                AxisRotation {
                    axis: [0.0, 1.0, 0.2],
                    frame: Frame::Body,
                    profile: AngleProfile::Ramp {
                        from_dps: 0.0,
                        to_dps: 600.0,
                    },
                },
            ],
        };
        let initial = axis_angle([0.6, 0.0, 0.8], 1.0);
        let tl = AttitudeTimeline::new(initial, &[RotationSegment::hold(0.5), seg]).unwrap();
        for i in 1..400 {
            let t = 0.5 + 4.0 * i as f64 / 400.0;
            let fd = rate_by_difference(&tl, t, 1e-6);
            let (_, w) = tl.at(t);
            for k in 0..3 {
                assert!((fd[k] - w[k]).abs() < 1e-6, "t {t}: {fd:?} vs {w:?}");
            }
        }
    }

    #[test]
    fn a_world_axis_turns_about_the_world_whatever_the_tilt() {
        // Tilted 60° about x, then 90° about world z: the world-up axis is unchanged, and
        // the body x axis has turned from East to North.
        let tilt = axis_angle([1.0, 0.0, 0.0], 60f64.to_radians());
        let tl = AttitudeTimeline::new(
            tilt,
            &[RotationSegment::one(
                2.0,
                Frame::World,
                [0.0, 0.0, 1.0],
                AngleProfile::Smooth { angle_deg: 90.0 },
            )],
        )
        .unwrap();
        let (q, w) = tl.at(10.0);
        let x = rotate(q, [1.0, 0.0, 0.0]);
        assert!((x[0]).abs() < 1e-12 && (x[1] - 1.0).abs() < 1e-12, "{x:?}");
        assert_eq!(w, [0.0; 3]);
        let up_before = rotate(conj(tilt), [0.0, 0.0, 1.0]);
        let up_after = rotate(conj(q), [0.0, 0.0, 1.0]);
        for k in 0..3 {
            assert!((up_before[k] - up_after[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn every_pulse_shape_integrates_to_its_velocity_and_position() {
        for shape in [
            PulseShape::Plateau,
            PulseShape::HalfSine,
            PulseShape::FullSine,
        ] {
            let e = TranslationEvent::Push {
                start_s: 1.0,
                duration_s: 3.0,
                accel_mps2: [6.0, -2.0, 1.0],
                shape,
            };
            let h = 1e-4;
            for i in 0..=100 {
                let t = 0.5 + 5.0 * i as f64 / 100.0;
                if t == 1.0 || t == 4.0 {
                    continue; // a sine starts and ends with a kink in the acceleration
                }
                let (a, b, c) = (e.at(t - h), e.at(t), e.at(t + h));
                for k in 0..3 {
                    let v = (c.p[k] - a.p[k]) / (2.0 * h);
                    let acc = (c.p[k] - 2.0 * b.p[k] + a.p[k]) / (h * h);
                    assert!((v - b.v[k]).abs() < 1e-6, "{shape:?} v at {t}");
                    assert!((acc - b.a[k]).abs() < 1e-4, "{shape:?} a at {t}");
                }
            }
        }
        let plateau = TranslationEvent::Push {
            start_s: 0.0,
            duration_s: 5.0,
            accel_mps2: [2.0, 0.0, 0.0],
            shape: PulseShape::Plateau,
        };
        assert!((plateau.at(9.0).v[0] - 2.0 * 0.8 * 5.0).abs() < 1e-12);
    }

    #[test]
    fn a_turn_flies_a_circle_at_its_speed() {
        let (v, r) = (10.0f64, 20.0f64);
        let base = TranslationEvent::Push {
            start_s: 0.0,
            duration_s: 1.0,
            accel_mps2: [v / 0.8, 0.0, 0.0],
            shape: PulseShape::Plateau,
        };
        let turn = TranslationEvent::Turn {
            start_s: 2.0,
            duration_s: 18.0,
            speed_mps: v,
            heading_deg: 0.0,
            turn_rate_dps: r,
        };
        let events = [base, turn];
        let h = 1e-4;
        for i in 0..=90 {
            let t = 2.0 + 0.2 * i as f64;
            let k = kinematics_at(&events, t);
            assert!((norm(k.v) - v).abs() < 1e-9, "speed at {t}");
            if t > 2.0 + h && t < 20.0 - h {
                assert!((norm(k.a) - v * r.to_radians()).abs() < 1e-9);
                let (a, c) = (kinematics_at(&events, t - h), kinematics_at(&events, t + h));
                for j in 0..3 {
                    let acc = (c.p[j] - 2.0 * k.p[j] + a.p[j]) / (h * h);
                    assert!((acc - k.a[j]).abs() < 1e-4, "a at {t}");
                }
            }
        }
    }

    #[test]
    fn bad_segments_are_refused_by_index() {
        let e = AttitudeTimeline::new(
            [1.0, 0.0, 0.0, 0.0],
            &[
                RotationSegment::hold(1.0),
                RotationSegment::one(
                    1.0,
                    Frame::Body,
                    [0.0; 3],
                    AngleProfile::ConstantRate { rate_dps: 1.0 },
                ),
            ],
        )
        .unwrap_err();
        assert!(matches!(e, MotionError::Axis { index: 1, .. }), "{e}");
    }
}
