//! The fuser's warm start while it runs ([`Keeper`]): the state file loaded at start, the
//! decision at the first sample, the saves. What is saved and how: [`crate::warm`]. Apart from
//! it because it drives a [`Filter`], which the warm state itself (a part of the filter's
//! interface) must not depend on.

use crate::harness::Filter;
use crate::warm::{Refused, StateFile, WarmState};
use std::path::PathBuf;

/// The fuser's warm start while it runs: the state loaded at start, the decision at the first
/// sample (the device is known only then, from the reader's session record), the saves.
#[derive(Debug)]
pub struct Keeper {
    path: PathBuf,
    loaded: Option<Result<StateFile, Refused>>,
    filter: String,
    max_age_s: f64,
    period: std::time::Duration,
    device: Option<String>,
    last_save: Option<std::time::Instant>,
    decided: bool,
    told_unknown: bool,
}

impl Keeper {
    /// Loads `path` (a missing or refused file is kept as the reason, told at the decision).
    pub fn new(path: PathBuf, filter: &str, max_age_s: f64, save_period_s: f64) -> Self {
        let loaded = Some(StateFile::load(&path));
        Self {
            path,
            loaded,
            filter: filter.to_owned(),
            max_age_s,
            period: std::time::Duration::from_secs_f64(save_period_s.clamp(1.0, 86_400.0)),
            device: None,
            last_save: None,
            decided: false,
            told_unknown: false,
        }
    }

    /// Whether the decision is still to be made.
    pub fn undecided(&self) -> bool {
        !self.decided
    }

    /// At the first sample: takes the loaded state into `filter` when it is of `device` and
    /// recent enough, aged by the time since it was saved. Returns the state taken (for the
    /// session record, so that `verify` starts from it too); every refusal is logged with its
    /// reason, and the filter starts cold.
    pub fn decide(
        &mut self,
        device: Option<String>,
        filter: &mut dyn Filter,
        now_unix_ns: u64,
    ) -> Option<WarmState> {
        self.decided = true;
        self.device = device;
        let path = self.path.display().to_string();
        let file = match self.loaded.take()? {
            Ok(f) => f,
            Err(Refused::Missing(_)) => {
                tracing::info!(state_file = path, "no saved filter state: a cold start");
                return None;
            }
            Err(why) => {
                tracing::warn!(
                    state_file = path,
                    "saved filter state refused, a cold start: {why}"
                );
                return None;
            }
        };
        let age_s = match file.take(
            self.device.as_deref(),
            &self.filter,
            now_unix_ns,
            self.max_age_s,
        ) {
            Ok(age) => age,
            Err(why) => {
                tracing::warn!(
                    state_file = path,
                    "saved filter state refused, a cold start: {why}"
                );
                return None;
            }
        };
        let Some((rate, max_var)) = filter.warm_bias_growth() else {
            tracing::warn!(
                state_file = path,
                filter = filter.name(),
                "this filter has no warm start: a cold start"
            );
            return None;
        };
        let state = file.state.aged(age_s, rate, max_var);
        if !filter.set_warm_start(state) {
            return None;
        }
        tracing::info!(
            state_file = path,
            device = file.device,
            age_s,
            bias_radps = ?state.gyro_bias_radps,
            "warm start from the saved filter state"
        );
        Some(state)
    }

    /// Saves the filter's state when a period has passed since the last save (or `now` is
    /// true: the stop), atomically. Nothing is saved before the device is known.
    pub fn save_if_due(&mut self, filter: &dyn Filter, now: bool, unix_ns: u64) {
        if !self.decided {
            return;
        }
        if !now && self.last_save.is_some_and(|t| t.elapsed() < self.period) {
            return;
        }
        if self.last_save.is_none() && !now {
            // The first save waits a period: the state right after the start says little.
            self.last_save = Some(std::time::Instant::now());
            return;
        }
        self.last_save = Some(std::time::Instant::now());
        let Some(device) = self.device.clone() else {
            if !self.told_unknown {
                self.told_unknown = true;
                tracing::warn!(
                    "the source's identity is unknown (no imu-reader session record): the \
                     filter state is not saved"
                );
            }
            return;
        };
        let Some(state) = filter.warm_state() else {
            return;
        };
        if state.implausible().is_some() {
            // A state no start would take is not worth a write (and must not replace a good one).
            return;
        }
        let file = StateFile {
            device,
            filter: self.filter.clone(),
            saved_unix_ns: unix_ns,
            state,
        };
        if let Err(e) = file.save(&self.path) {
            tracing::warn!(state_file = %self.path.display(), "cannot save the filter state: {e}");
        }
    }
}
