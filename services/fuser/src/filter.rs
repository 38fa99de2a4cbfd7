//! The `Filter` trait the runner drives, the filters there are, and their configuration.
//!
//! Every filter is an [`Estimator`](crate::harness::Estimator) inside the one
//! [`Harness`](crate::harness::Harness): it turns each [`ImuSample`](shared::ImuSample) into one [`Attitude`], takes
//! `dt` from `t_device_ns` (never the host clock, so a replay is deterministic), rejects bad input
//! at the door, and resets and flags a diverged state; it never panics and never emits NaN.
//!
//! ```
//! use fuser::filter::{Filter, FilterConfig};
//! use shared::{ImuSample, SampleFlags};
//! let mut f = FilterConfig::default().build().unwrap();
//! let mut s = ImuSample::default();
//! s.acc_mps2 = [0.0, 0.0, 9.80665];
//! s.flags = SampleFlags::ACC | SampleFlags::GYRO;
//! let a = f.step(&s);
//! assert!(a.rpy_rad.iter().all(|v| v.abs() < 1e-9));
//! ```

use crate::calibration::SensorCalibration;
use crate::harness::{Harness, InputLimits, WarmOps};
use crate::{keel, keel_v1, mekf, multirotor, paper};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use shared::{Attitude, AttitudeStatus};
use std::collections::BTreeMap;

// The runner's interface and the parameters' error live below the registry (the filters and the
// harness use them, and must not import the registry); they are re-exported here, where a user
// of the crate looks for them.
pub use crate::harness::{Filter, FilterCounters};
pub use crate::params::ParamError;

/// The filters there are.
///
/// A new filter (a module beside `keel`, with its `Params` and an
/// [`Estimator`](crate::harness::Estimator)) registers here and nowhere else: a variant below,
/// its name in [`FilterKind::name`] and [`FilterKind::ALL`], its parameters as a field of
/// [`FilterConfig`] (with its key in [`FilterConfig::KEYS`] and [`FilterConfig::read_value`]),
/// its check in [`FilterConfig::validate`] and its arm in [`FilterConfig::build`] (the compiler
/// or this module's tests point at a missing name, `ALL` entry, key or arm). The CLI, the TOML
/// file, the recorded metadata, `verify` and `attitude bench` then know it without a change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// The paper's 6-state Euler-angle Kalman filter, exactly as written (small-angle
    /// observation, gimbal lock at pitch ±90°, starts level).
    Paper,
    /// A multiplicative quaternion Kalman filter with gyro-bias states and the full non-linear
    /// gravity observation; fixed accelerometer trust.
    Mekf,
    /// The default: the accelerometer averaged in the world frame and always used, over a
    /// time constant chosen per sample; bias learning at rest and in motion with no clip;
    /// initialisation from the mean of the first samples; magnetometer heading with
    /// disturbance rejection.
    #[default]
    Keel,
    /// The default until 2026-12-22 (recorded then as `keel`): kept to reproduce the
    /// recordings made with it. In sustained motion it stops using the accelerometer.
    KeelV1,
    /// For a multirotor in flight: rotor drag in the accelerometer model, with body-velocity
    /// and drag-coefficient states, so that banked turns and dashes held for seconds keep their
    /// tilt. Wrong for a hand-held sensor, a ground vehicle or a fixed-wing; no magnetometer.
    Multirotor,
}

impl FilterKind {
    /// Every filter.
    pub const ALL: [FilterKind; 5] = [
        FilterKind::Paper,
        FilterKind::Mekf,
        FilterKind::Keel,
        FilterKind::KeelV1,
        FilterKind::Multirotor,
    ];

    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            FilterKind::Paper => "paper",
            FilterKind::Mekf => "mekf",
            FilterKind::Keel => "keel",
            FilterKind::KeelV1 => "keel-v1",
            FilterKind::Multirotor => "multirotor",
        }
    }

    /// The filter of a configuration name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Whether a run's attitudes have a heading reference (a magnetometer), so that their yaw is an
/// estimate rather than an integral of the gyro that drifts: the filter says so per estimate
/// with [`AttitudeStatus::HEADING_OBSERVED`]. The one answer that `eval`, the run summary and
/// `plot` use.
pub fn heading_observed(attitudes: &[Attitude]) -> bool {
    let observed = attitudes
        .iter()
        .filter(|a| a.status.contains(AttitudeStatus::HEADING_OBSERVED))
        .count();
    !attitudes.is_empty() && observed * 2 >= attitudes.len()
}

/// Why a filter configuration cannot be built, changed or read back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// A parameter is out of range.
    #[error("invalid filter parameter: {0}")]
    Param(#[from] ParamError),
    /// A `KEY=VALUE` override or a recorded entry names no parameter, or its value has the
    /// wrong type.
    #[error("filter parameter {key:?}: {reason}")]
    Key {
        /// The key as given.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A key the selected filter always records is not in the recorded configuration.
    #[error("the fuser metadata has no {0:?} entry")]
    Missing(String),
    /// The filter name is not one this build knows.
    #[error("the fuser metadata names filter {0:?}, which this build does not have")]
    UnknownFilter(String),
}

/// Which filter to run, with its parameters (`[fuser]` in the TOML file: `filter = "keel"` and a
/// table per filter, `[fuser.keel]`, `[fuser.mekf]`, `[fuser.paper]`, plus `[fuser.limits]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Filter name: `keel` (default), `mekf` or `paper`.
    pub filter: FilterKind,
    /// Physical limits of a sample, shared by every filter.
    pub limits: InputLimits,
    /// Parameters of the `paper` filter.
    pub paper: paper::Params,
    /// Parameters of the `mekf` filter.
    pub mekf: mekf::Params,
    /// Parameters of the `keel` filter.
    pub keel: keel::Params,
    /// Parameters of the `keel-v1` filter.
    #[serde(rename = "keel-v1")]
    pub keel_v1: keel_v1::Params,
    /// Parameters of the `multirotor` filter.
    pub multirotor: multirotor::Params,
    /// The sensor calibration applied to every sample before the filter (every filter).
    pub calibration: SensorCalibration,
}

/// `keel`'s warm start.
const KEEL_WARM: WarmOps<keel::Keel> = WarmOps {
    export: keel::Keel::export_warm_state,
    import: keel::Keel::import_warm_state,
    growth: keel::Keel::warm_bias_growth,
};

impl FilterConfig {
    /// Its keys in a configuration table, in the order of the fields above (a test keeps them
    /// equal to what serde writes): the table that holds a `FilterConfig` beside other settings
    /// (`[fuser]`, [`crate::service::Config`]) reads these with [`FilterConfig::read_value`].
    pub const KEYS: [&'static str; 8] = [
        "filter",
        "limits",
        "paper",
        "mekf",
        "keel",
        "keel-v1",
        "multirotor",
        "calibration",
    ];

    /// Reads the value of `key` (one of [`FilterConfig::KEYS`]) from `map`, where it stands (so
    /// that an error is reported at its line).
    pub fn read_value<'de, A: serde::de::MapAccess<'de>>(
        &mut self,
        key: &str,
        map: &mut A,
    ) -> Result<(), A::Error> {
        match key {
            "filter" => self.filter = map.next_value()?,
            "limits" => self.limits = map.next_value()?,
            "paper" => self.paper = map.next_value()?,
            "mekf" => self.mekf = map.next_value()?,
            "keel" => self.keel = map.next_value()?,
            "keel-v1" => self.keel_v1 = map.next_value()?,
            "multirotor" => self.multirotor = map.next_value()?,
            "calibration" => self.calibration = map.next_value()?,
            other => {
                return Err(serde::de::Error::unknown_field(other, &Self::KEYS));
            }
        }
        Ok(())
    }
}

impl FilterConfig {
    /// Checks every value of every filter's section, not only the selected one's: a typo in a
    /// configuration is an error before anything starts, whichever filter it belongs to.
    pub fn validate(&self) -> Result<(), FilterError> {
        self.limits.validate()?;
        self.calibration.validate()?;
        self.paper.validate()?;
        self.mekf.validate()?;
        self.keel.validate()?;
        self.keel_v1.validate()?;
        self.multirotor.validate()?;
        Ok(())
    }

    /// Validates the parameters and builds the filter.
    pub fn build(&self) -> Result<Box<dyn Filter>, FilterError> {
        self.limits.validate()?;
        self.calibration.validate()?;
        let cal = self.calibration;
        Ok(match self.filter {
            FilterKind::Paper => Box::new(
                Harness::new(paper::PaperEstimator::new(self.paper)?, self.limits)
                    .with_calibration(cal),
            ),
            FilterKind::Mekf => Box::new(
                Harness::new(mekf::Mekf::new(self.mekf)?, self.limits).with_calibration(cal),
            ),
            FilterKind::Keel => Box::new(
                Harness::new(keel::Keel::new(self.keel)?, self.limits)
                    .with_calibration(cal)
                    .with_warm_start(KEEL_WARM),
            ),
            FilterKind::KeelV1 => Box::new(
                Harness::new(keel_v1::Keel::new(self.keel_v1)?, self.limits).with_calibration(cal),
            ),
            FilterKind::Multirotor => Box::new(
                Harness::new(multirotor::Multirotor::new(self.multirotor)?, self.limits)
                    .with_calibration(cal),
            ),
        })
    }

    /// The configuration as flat `section.key` entries: the filter's name, the limits and the
    /// selected filter's parameters (what the fuser records in its metadata). Numbers are written
    /// in shortest round-trip form, so [`FilterConfig::from_entries`] gives back the same bits.
    pub fn entries(&self) -> BTreeMap<String, String> {
        let mut out = BTreeMap::new();
        out.insert("filter".to_owned(), self.filter.name().to_owned());
        let tree = serde_json::to_value(self).unwrap_or(Value::Null);
        for section in ["limits", "calibration", self.filter.name()] {
            if let Some(Value::Object(fields)) = tree.get(section) {
                for (k, v) in fields {
                    out.insert(format!("{section}.{k}"), scalar_text(v));
                }
            }
        }
        out
    }

    /// The configuration recorded by [`FilterConfig::entries`]. Every parameter of the named
    /// filter must be there (a recording that does not say how it was made cannot be
    /// reproduced); `limits.*` may be missing (recordings older than the limits), and other
    /// entries are ignored.
    pub fn from_entries(values: &BTreeMap<String, String>) -> Result<Self, FilterError> {
        let name = values
            .get("filter")
            .ok_or_else(|| FilterError::Missing("filter".to_owned()))?;
        let mut kind =
            FilterKind::from_name(name).ok_or_else(|| FilterError::UnknownFilter(name.clone()))?;
        // Recordings made before 2026-12-22 say `keel` for what is now `keel-v1`: its own
        // parameters tell them apart.
        let renamed;
        let values = if kind == FilterKind::Keel && values.contains_key(KEEL_V1_ONLY_KEY) {
            kind = FilterKind::KeelV1;
            renamed = values
                .iter()
                .map(|(k, v)| match k.strip_prefix("keel.") {
                    Some(rest) => (format!("keel-v1.{rest}"), v.clone()),
                    None if k == "filter" => (k.clone(), kind.name().to_owned()),
                    None => (k.clone(), v.clone()),
                })
                .collect::<BTreeMap<_, _>>();
            &renamed
        } else {
            values
        };
        let mut cfg = FilterConfig {
            filter: kind,
            ..FilterConfig::default()
        };
        let expected = cfg.entries();
        for key in expected.keys() {
            match values.get(key) {
                Some(text) => cfg.set(key, text)?,
                // Recordings older than the limits or the calibration: the defaults (no
                // calibration was applied then).
                None if key.starts_with("limits.") || key.starts_with("calibration.") => {}
                None => return Err(FilterError::Missing(key.clone())),
            }
        }
        Ok(cfg)
    }

    /// Sets one parameter by its `section.key` name (`keel.acc_noise_density`,
    /// `limits.max_gyro_radps`, `filter`) from its text, through serde: the same names and types
    /// as the TOML file.
    pub fn set(&mut self, key: &str, text: &str) -> Result<(), FilterError> {
        let bad = |reason: String| FilterError::Key {
            key: key.to_owned(),
            reason,
        };
        let mut tree = serde_json::to_value(*self).map_err(|e| bad(e.to_string()))?;
        let value = serde_json::from_str::<Value>(text.trim())
            .unwrap_or_else(|_| Value::String(text.to_owned()));
        let slot = key
            .split('.')
            .try_fold(&mut tree, |node, part| node.get_mut(part))
            .filter(|slot| !slot.is_object())
            .ok_or_else(|| bad("no such parameter".to_owned()))?;
        *slot = value;
        *self = serde_json::from_value(tree).map_err(|e| bad(e.to_string()))?;
        Ok(())
    }
}

fn scalar_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A parameter that `keel-v1` records and `keel` does not (see [`FilterConfig::from_entries`]).
const KEEL_V1_ONLY_KEY: &str = "keel.disturbance_gain";

/// The recorded fuser metadata of a session as a JSON object: `process`, `version` and the
/// configuration's [`FilterConfig::entries`].
pub fn session_object(cfg: &FilterConfig) -> Map<String, Value> {
    let mut obj = Map::new();
    obj.insert("process".into(), "fuser".into());
    obj.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    for (k, v) in cfg.entries() {
        obj.insert(k, Value::String(v));
    }
    obj
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::{ImuSample, SampleFlags};

    fn level_sample(seq: u64, t_ns: u64) -> ImuSample {
        ImuSample {
            seq,
            t_device_ns: t_ns,
            acc_mps2: [0.0, 0.0, 9.80665],
            flags: SampleFlags::ACC | SampleFlags::GYRO,
            ..ImuSample::default()
        }
    }

    fn every_filter() -> impl Iterator<Item = Box<dyn Filter>> {
        FilterKind::ALL.into_iter().map(|filter| {
            FilterConfig {
                filter,
                ..Default::default()
            }
            .build()
            .unwrap()
        })
    }

    #[test]
    fn rejects_nan_gyro_and_counts_it() {
        for mut f in every_filter() {
            let mut s = level_sample(0, 0);
            s.gyro_radps[1] = f64::NAN;
            let a = f.step(&s);
            assert!(
                a.status.contains(AttitudeStatus::REJECTED_INPUT),
                "{}",
                f.name()
            );
            assert!(a.q.iter().all(|v| v.is_finite()));
            assert_eq!(f.counters().rejected, 1);
        }
    }

    #[test]
    fn rejects_infinite_acc_and_keeps_the_state() {
        for mut f in every_filter() {
            let before = f.step(&level_sample(0, 0));
            let mut s = level_sample(1, 10_000_000);
            s.acc_mps2[0] = f64::INFINITY;
            let after = f.step(&s);
            assert_eq!(before.q, after.q, "{}", f.name());
            assert_eq!(f.counters().rejected, 1);
        }
    }

    #[test]
    fn rejects_a_gyro_beyond_the_physical_limit_and_keeps_the_state() {
        for mut f in every_filter() {
            let before = f.step(&level_sample(0, 0));
            let mut s = level_sample(1, 10_000_000);
            s.gyro_radps = [1e30, 0.0, 0.0];
            let after = f.step(&s);
            assert!(after.status.contains(AttitudeStatus::REJECTED_INPUT));
            assert_eq!(before.q, after.q, "{}", f.name());
            let next = f.step(&level_sample(2, 20_000_000));
            assert!(shared::frames::inclination_between(next.q, [1.0, 0.0, 0.0, 0.0]) < 1e-6);
        }
    }

    #[test]
    fn a_long_gap_is_clamped_and_flagged_not_integrated() {
        for mut f in every_filter() {
            let mut s = level_sample(0, 0);
            s.gyro_radps = [0.0, 0.0, 1.0];
            f.step(&s);
            s.seq = 1;
            s.t_device_ns = 1_500_000_000; // within limits.max_gap_s: lost data, not a new clock
            let a = f.step(&s);
            assert!(a.status.contains(AttitudeStatus::GAP));
            // At most max_dt_s (0.1 s) of 1 rad/s was integrated into yaw.
            assert!(
                a.rpy_rad[2].abs() <= 0.1 + 1e-9,
                "{}: yaw {}",
                f.name(),
                a.rpy_rad[2]
            );
            assert_eq!(f.counters().gaps, 1);
        }
    }

    #[test]
    fn time_going_back_by_less_than_a_period_does_not_predict() {
        for mut f in every_filter() {
            let mut s = level_sample(0, 1_000_000_000);
            s.gyro_radps = [0.0, 0.0, 1.0];
            f.step(&s);
            s.seq = 1;
            s.t_device_ns = 1_010_000_000;
            f.step(&s);
            s.seq = 2;
            s.t_device_ns = 1_005_000_000;
            let a = f.step(&s);
            assert!(a.status.contains(AttitudeStatus::TIME_NOT_ADVANCING));
            assert!(!a.status.contains(AttitudeStatus::RESET));
            // Only the one good step of 10 ms at 1 rad/s.
            assert!((a.rpy_rad[2] - 0.01).abs() < 1e-9, "{}", f.name());
            assert_eq!(f.counters().time_jumps, 0);
        }
    }

    #[test]
    fn no_nan_when_pitched_to_90_degrees_and_rotating() {
        for mut f in every_filter() {
            for k in 0..5000u64 {
                // Nose straight up (MTi pitch −90°): gravity along +x; rotating about every axis.
                let s = ImuSample {
                    seq: k,
                    t_device_ns: k * 10_000_000,
                    acc_mps2: [9.80665, 0.0, 0.0],
                    gyro_radps: [0.3, -0.2, 0.5],
                    flags: SampleFlags::ACC | SampleFlags::GYRO,
                    ..ImuSample::default()
                };
                let a = f.step(&s);
                assert!(
                    a.q.iter()
                        .chain(&a.rpy_rad)
                        .chain(&a.covariance_diag)
                        .chain(&a.gyro_bias_radps)
                        .all(|v| v.is_finite()),
                    "{} step {k}: {a:?}",
                    f.name()
                );
            }
        }
    }

    #[test]
    fn free_fall_skips_the_accelerometer_update() {
        for mut f in every_filter() {
            let mut s = level_sample(0, 0);
            s.acc_mps2 = [0.0; 3];
            let a = f.step(&s);
            assert!(
                a.status.contains(AttitudeStatus::NO_ACC_UPDATE),
                "{}",
                f.name()
            );
            assert!(a.q.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn the_recorded_entries_give_back_every_parameter_bit_for_bit() {
        for filter in FilterKind::ALL {
            let mut cfg = FilterConfig {
                filter,
                ..Default::default()
            };
            cfg.paper.acc_noise_var = 0.1 + 0.2; // not a short decimal
            cfg.keel.acc_noise_density = std::f64::consts::PI / 3e3;
            cfg.mekf.gyro_noise_density = 1.234_567_890_123_456_7e-5;
            cfg.limits.max_gyro_radps = 1.0 / 3.0;
            let back = FilterConfig::from_entries(&cfg.entries()).unwrap();
            let mut expected = FilterConfig {
                filter,
                limits: cfg.limits,
                ..Default::default()
            };
            match filter {
                FilterKind::Paper => expected.paper = cfg.paper,
                FilterKind::Mekf => expected.mekf = cfg.mekf,
                FilterKind::Keel => expected.keel = cfg.keel,
                FilterKind::KeelV1 => expected.keel_v1 = cfg.keel_v1,
                FilterKind::Multirotor => expected.multirotor = cfg.multirotor,
            }
            assert_eq!(back, expected);
        }
    }

    #[test]
    fn a_recording_made_by_keel_before_2026_12_22_is_read_as_keel_v1() {
        let v1 = FilterConfig {
            filter: FilterKind::KeelV1,
            ..FilterConfig::default()
        };
        // What such a recording says: `keel`, and keel-v1's parameters under `keel.`.
        let old: BTreeMap<String, String> = v1
            .entries()
            .into_iter()
            .map(|(k, v)| match k.strip_prefix("keel-v1.") {
                Some(rest) => (format!("keel.{rest}"), v),
                None if k == "filter" => (k, "keel".to_owned()),
                None => (k, v),
            })
            .collect();
        assert_eq!(FilterConfig::from_entries(&old).unwrap(), v1);
        // And today's keel is still keel.
        let now = FilterConfig::default();
        assert_eq!(FilterConfig::from_entries(&now.entries()).unwrap(), now);
    }

    #[test]
    fn a_recorded_configuration_without_a_parameter_names_it() {
        let mut m = FilterConfig {
            filter: FilterKind::Paper,
            ..Default::default()
        }
        .entries();
        m.remove("paper.max_dt_s");
        let err = FilterConfig::from_entries(&m).unwrap_err();
        assert!(err.to_string().contains("paper.max_dt_s"), "{err}");
        m.insert("paper.max_dt_s".into(), "fast".into());
        let err = FilterConfig::from_entries(&m).unwrap_err();
        assert!(err.to_string().contains("paper.max_dt_s"), "{err}");
        m.insert("filter".into(), "vqf".into());
        assert_eq!(
            FilterConfig::from_entries(&m),
            Err(FilterError::UnknownFilter("vqf".into()))
        );
    }

    #[test]
    fn a_recording_older_than_the_limits_reads_with_the_default_limits() {
        let mut m = FilterConfig {
            filter: FilterKind::Paper,
            ..Default::default()
        }
        .entries();
        m.retain(|k, _| !k.starts_with("limits."));
        let cfg = FilterConfig::from_entries(&m).unwrap();
        assert_eq!(cfg.limits, InputLimits::default());
    }

    #[test]
    fn a_parameter_is_set_by_its_dotted_name_and_a_wrong_one_is_named() {
        let mut cfg = FilterConfig::default();
        cfg.set("keel.acc_noise_density", "0.25").unwrap();
        assert_eq!(cfg.keel.acc_noise_density, 0.25);
        cfg.set("filter", "mekf").unwrap();
        assert_eq!(cfg.filter, FilterKind::Mekf);
        let err = cfg.set("keel.no_such_thing", "1").unwrap_err();
        assert!(err.to_string().contains("keel.no_such_thing"), "{err}");
        let err = cfg.set("keel.acc_noise_density", "loud").unwrap_err();
        assert!(err.to_string().contains("keel.acc_noise_density"), "{err}");
        assert!(cfg.set("keel", "1").is_err());
    }

    #[test]
    fn every_filter_is_in_the_list_of_all() {
        use clap::ValueEnum;
        assert_eq!(FilterKind::value_variants(), FilterKind::ALL);
        for kind in FilterKind::ALL {
            assert_eq!(FilterKind::from_name(kind.name()), Some(kind));
        }
    }

    #[test]
    fn the_keys_read_one_by_one_are_every_field_serde_writes_in_its_order() {
        let written = serde_json::to_value(FilterConfig::default()).unwrap();
        let keys: Vec<&str> = written
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let mut expected = FilterConfig::KEYS.to_vec();
        expected.sort_unstable(); // serde_json's map is sorted
        assert_eq!(keys, expected);
        // The text keeps the fields' order (the map above is sorted).
        let text = serde_json::to_string(&FilterConfig::default()).unwrap();
        let positions: Vec<usize> = FilterConfig::KEYS
            .iter()
            .map(|k| text.find(&format!("\"{k}\":")).unwrap())
            .collect();
        assert!(positions.windows(2).all(|w| w[0] < w[1]), "{text}");
    }

    #[test]
    fn out_of_range_parameters_are_refused_by_name() {
        let mut cfg = FilterConfig::default();
        cfg.keel.acc_noise_density = -1.0;
        let err = cfg.build().err().unwrap();
        assert!(err.to_string().contains("keel.acc_noise_density"), "{err}");
    }
}
