//! Magnetometer heading with disturbance rejection: the field's norm and dip are learnt, and a
//! field whose norm or dip departs from them, or whose heading disagrees with the gyro, is not
//! used, for at most `mag_max_rejection_s`, after which the new field becomes the reference.

use crate::error_state::{heading_residual, ErrorState, HEADING, INITIAL_HEADING_SIGMA, STATE_DIM};
use shared::AttitudeStatus;

/// How much longer than the longest rejection the learnt reference remembers: a reference
/// that followed every field within a rejection's time would follow the disturbance itself.
pub const REFERENCE_MEMORY_PER_REJECTION: f64 = 10.0;
/// The rejection time that memory is reckoned from when `mag_max_rejection_s` is shorter, s:
/// with no rejection at all the reference must still not follow each sample.
pub const MIN_REJECTION_FOR_MEMORY_S: f64 = 1.0;

/// The tolerances of [`Params`](super::Params) the monitor uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingTolerances {
    pub norm_fraction: f64,
    pub dip_rad: f64,
    /// Squared gate on the mean heading residual, in standard deviations².
    pub gate2: f64,
    pub max_rejection_s: f64,
    /// Heading noise PSD of the correction, rad²·s.
    pub psd: f64,
    /// Heading noise PSD of a field sample, rad²·s (for the gate).
    pub sensor_psd: f64,
    /// Time constant of the mean heading residual, s.
    pub residual_time_constant_s: f64,
}

/// Per-step gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingGains {
    /// Of the mean heading residual.
    pub residual: f64,
    /// Of the learnt norm and dip.
    pub reference: f64,
}

/// The learnt magnetic reference: norm and dip of the undisturbed field.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reference {
    norm: f64,
    dip_rad: f64,
}

/// The monitor's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadingMonitor {
    reference: Option<Reference>,
    /// Seconds of fields rejected in a row.
    rejected_s: f64,
    /// Mean heading residual, rad: a disturbance shows in it long before a single sample,
    /// whose noise is large, stands out.
    residual_mean: f64,
}

impl HeadingMonitor {
    /// Corrects the heading of `state` from the field `mag` (body frame) seen `dt_s` after the
    /// last sample. Returns [`AttitudeStatus`] bits.
    pub fn correct(
        &mut self,
        state: &mut ErrorState,
        mag: [f64; 3],
        dt_s: f64,
        gains: HeadingGains,
        tol: &HeadingTolerances,
    ) -> AttitudeStatus {
        /// See the comment on the first field below.
        const FIRST_FIELD_MIN_DT_S: f64 = 1e-3;
        let m_world = state.to_world(mag);
        let norm = m_world.norm();
        if norm.is_nan() || norm <= 0.0 {
            return AttitudeStatus::empty();
        }
        let dip = (m_world.z / norm).clamp(-1.0, 1.0).asin();
        let Some(residual) = heading_residual(&state.q, mag) else {
            return AttitudeStatus::empty();
        };
        let Some(reference) = self.reference else {
            // The first field defines north: the heading is then that field's, with its noise
            // over one step (of at least a millisecond: a first sample has no step before it),
            // and no longer correlated with the tilt or the bias.
            state.rotate_heading(residual);
            for j in 0..STATE_DIM {
                state.p[(HEADING, j)] = 0.0;
                state.p[(j, HEADING)] = 0.0;
            }
            // Never more uncertain than a heading nothing has observed (a noisier one would
            // read as a diverged state).
            state.p[(HEADING, HEADING)] =
                (tol.psd / dt_s.max(FIRST_FIELD_MIN_DT_S)).min(INITIAL_HEADING_SIGMA.powi(2));
            self.reference = Some(Reference { norm, dip_rad: dip });
            return AttitudeStatus::HEADING_OBSERVED;
        };
        if dt_s <= 0.0 {
            return AttitudeStatus::HEADING_OBSERVED;
        }
        let r = tol.psd / dt_s;
        self.residual_mean += (residual - self.residual_mean) * gains.residual;
        // The mean's variance: the heading's own, plus the noise averaged over the mean's time
        // constant.
        let mean_var =
            state.p[(HEADING, HEADING)] + tol.sensor_psd / (2.0 * tol.residual_time_constant_s);
        let disturbed = (norm / reference.norm - 1.0).abs() > tol.norm_fraction
            || (dip - reference.dip_rad).abs() > tol.dip_rad
            || self.residual_mean.powi(2) > tol.gate2 * mean_var;
        if disturbed && self.rejected_s < tol.max_rejection_s {
            self.rejected_s += dt_s;
            return AttitudeStatus::HEADING_OBSERVED | AttitudeStatus::MAG_DISTURBED;
        }
        if disturbed {
            // Disturbed for too long: the field has changed for good. Take it as it is now,
            // with a heading uncertainty that lets the filter follow it.
            self.reference = Some(Reference { norm, dip_rad: dip });
            let p = &mut state.p[(HEADING, HEADING)];
            *p = p.max(self.residual_mean.powi(2));
        } else {
            let k = gains.reference;
            self.reference = Some(Reference {
                norm: reference.norm + (norm - reference.norm) * k,
                dip_rad: reference.dip_rad + (dip - reference.dip_rad) * k,
            });
        }
        self.rejected_s = 0.0;
        state.apply_heading(residual, r);
        AttitudeStatus::HEADING_OBSERVED
    }
}

/// The learnt reference out and back in, for a warm start (`keel::warm`).
impl HeadingMonitor {
    /// The learnt reference: the field's norm (unit of the samples) and dip (rad), if any.
    pub fn reference(&self) -> Option<(f64, f64)> {
        self.reference.map(|r| (r.norm, r.dip_rad))
    }

    /// A monitor that starts from a reference learnt before: the first field is checked
    /// against it instead of becoming it.
    pub fn with_reference(norm: f64, dip_rad: f64) -> Self {
        Self {
            reference: Some(Reference { norm, dip_rad }),
            ..Self::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    const DT: f64 = 0.01;

    fn tolerances() -> HeadingTolerances {
        HeadingTolerances {
            norm_fraction: 0.1,
            dip_rad: 0.175,
            gate2: 25.0,
            max_rejection_s: 2.0,
            psd: 0.25,
            sensor_psd: 0.0025,
            residual_time_constant_s: 0.5,
        }
    }

    fn gains() -> HeadingGains {
        HeadingGains {
            residual: 1.0 - (-DT / 0.5f64).exp(),
            reference: 1.0 - (-DT / 20.0f64).exp(),
        }
    }

    /// A field of norm 1 dipping 60° towards north (+y), seen by a level body yawed by `yaw`.
    fn field(yaw: f64, scale: f64) -> [f64; 3] {
        let north = Vector3::new(0.0, 0.5, -0.866) * scale;
        (UnitQuaternion::from_euler_angles(0.0, 0.0, yaw).inverse() * north).into()
    }

    #[test]
    fn the_first_field_defines_north_and_leaves_the_heading_uncorrelated() {
        let mut state = ErrorState::unknown(0.1);
        // Correlations as a prediction builds them, then the first field.
        for _ in 0..100 {
            state.predict([0.0, 0.0, 0.3], DT, 1e-6, 1e-8);
        }
        let mut m = HeadingMonitor::default();
        let status = m.correct(&mut state, field(1.0, 1.0), DT, gains(), &tolerances());
        assert_eq!(status, AttitudeStatus::HEADING_OBSERVED);
        let yaw = shared::frames::rpy_from_quat(state.quat())[2];
        assert!((yaw - 1.0).abs() < 1e-9, "yaw {yaw}");
        for j in 0..STATE_DIM {
            if j != HEADING {
                assert_eq!(state.p[(HEADING, j)], 0.0);
                assert_eq!(state.p[(j, HEADING)], 0.0);
            }
        }
        assert!(state.p[(HEADING, HEADING)] > 0.0);
        assert!(state.p.cholesky().is_some());
        assert!((m.reference().unwrap().0 - 1.0).abs() < 1e-4);
    }

    #[test]
    fn a_field_of_another_norm_is_rejected_for_at_most_the_longest_rejection() {
        let tol = tolerances();
        let mut state = ErrorState::unknown(0.1);
        let mut m = HeadingMonitor::default();
        m.correct(&mut state, field(0.0, 1.0), DT, gains(), &tol);
        // A steel beam doubles the field: rejected, then taken as the new reference.
        let mut rejected = 0;
        for _ in 0..300 {
            let status = m.correct(&mut state, field(0.0, 2.0), DT, gains(), &tol);
            if status.contains(AttitudeStatus::MAG_DISTURBED) {
                rejected += 1;
            }
        }
        let longest = (tol.max_rejection_s / DT).round() as i32;
        assert!(
            (longest - 1..=longest + 1).contains(&rejected),
            "{rejected}"
        );
        assert!((m.reference().unwrap().0 - 2.0).abs() < 1e-3);
    }

    #[test]
    fn a_heading_that_disagrees_with_the_gyro_for_a_while_is_a_disturbance() {
        let tol = tolerances();
        let mut state = ErrorState::unknown(0.1);
        let mut m = HeadingMonitor::default();
        // 30 s of agreement: the heading is known to a few degrees.
        for _ in 0..3000 {
            m.correct(&mut state, field(0.0, 1.0), DT, gains(), &tol);
            state.predict([0.0; 3], DT, 1e-6, 1e-10);
        }
        // The same norm and dip, turned by 86°: only the mean innovation shows it.
        let mut first_disturbed = None;
        for k in 0..100 {
            let status = m.correct(&mut state, field(1.5, 1.0), DT, gains(), &tol);
            if status.contains(AttitudeStatus::MAG_DISTURBED) && first_disturbed.is_none() {
                first_disturbed = Some(k);
            }
            state.predict([0.0; 3], DT, 1e-6, 1e-10);
        }
        let k = first_disturbed.expect("never disturbed");
        let yaw = shared::frames::rpy_from_quat(state.quat())[2];
        // Within a second, and turned by less than a tenth of the disagreement.
        assert!(
            k < 100 && yaw.abs() < 0.15,
            "disturbed from sample {k}, yaw {yaw}"
        );
    }
}
