//! Warm start: the filter state that outlives a run (`[fuser] state_file`).
//!
//! A gyro's turn-on bias is nearly the same from one power-up to the next, and the magnetic
//! field of a vehicle's usual place too; a filter that forgets them at every restart learns
//! them again while the vehicle flies. The fuser saves what [`WarmState`] holds when it stops
//! and every `state_save_period_s`, and takes it at the next start when it comes from the same
//! device and is recent enough, with the bias uncertainty grown by the time that passed (the
//! service's side of it: [`crate::keeper`]).
//!
//! The file is a line of JSON and a line `crc32 XXXXXXXX` over that JSON's bytes. It is written
//! whole to a temporary file beside it, flushed to the disk (fsync), renamed over the old one
//! and the directory flushed, so that a power cut leaves the old file or the new one, never a
//! mixture; and a file that is damaged anyway (a torn write on a storage that reorders, a
//! truncated copy, a bit flip) fails its checksum and is refused: the fuser then starts cold
//! and says why.
//!
//! ```
//! use fuser::warm::{StateFile, WarmState};
//! let file = StateFile {
//!     device: "mti:0380ABCD".into(),
//!     filter: "keel".into(),
//!     saved_unix_ns: 1_700_000_000_000_000_000,
//!     state: WarmState { gyro_bias_radps: [0.01, 0.0, -0.02], ..WarmState::default() },
//! };
//! let text = file.encode();
//! assert_eq!(StateFile::decode(&text).unwrap(), file);
//! assert!(StateFile::decode(&text[..text.len() - 3]).is_err());
//! ```

use serde::{Deserialize, Serialize};
use shared::frames::V3;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What a filter carries from one run to the next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmState {
    /// Gyro bias, rad/s, body frame.
    pub gyro_bias_radps: V3,
    /// Its covariance, (rad/s)², row-major.
    pub gyro_bias_cov: [[f64; 3]; 3],
    /// The learnt magnetic reference: the field's norm (the samples' unit) and dip (rad,
    /// positive down), when the filter had one.
    pub mag_norm: Option<f64>,
    /// See `mag_norm`.
    pub mag_dip_rad: Option<f64>,
    /// The accelerometer vibration level, m/s² RMS.
    pub vibration_mps2: f64,
}

impl Default for WarmState {
    fn default() -> Self {
        Self {
            gyro_bias_radps: [0.0; 3],
            gyro_bias_cov: [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]],
            mag_norm: None,
            mag_dip_rad: None,
            vibration_mps2: 0.0,
        }
    }
}

/// Largest plausible bias in a state file, rad/s (29 °/s: beyond it the gyro is broken or the
/// file is not a bias).
pub const MAX_BIAS_RADPS: f64 = 0.5;

impl WarmState {
    /// Why the values are implausible, if they are.
    pub fn implausible(&self) -> Option<String> {
        if let Some(b) = self
            .gyro_bias_radps
            .iter()
            .find(|b| !(b.is_finite() && b.abs() <= MAX_BIAS_RADPS))
        {
            return Some(format!(
                "gyro bias {b} rad/s (finite, |bias| ≤ {MAX_BIAS_RADPS} expected)"
            ));
        }
        let c = &self.gyro_bias_cov;
        let m = nalgebra::Matrix3::from_fn(|i, j| c[i][j]);
        let symmetric = (m - m.transpose()).abs().max() <= 1e-12 * m.abs().max().max(1e-300);
        let eig = m.symmetric_eigenvalues();
        if !(m.iter().all(|v| v.is_finite())
            && symmetric
            && eig.iter().all(|&l| l > 0.0 && l <= 1.0))
        {
            return Some(
                "bias covariance not symmetric positive definite with variances ≤ 1 (rad/s)²"
                    .into(),
            );
        }
        match (self.mag_norm, self.mag_dip_rad) {
            (None, None) => {}
            (Some(n), Some(d))
                if n.is_finite()
                    && n > 0.0
                    && n < 1e9
                    && d.is_finite()
                    && d.abs() <= std::f64::consts::FRAC_PI_2 => {}
            _ => return Some("magnetic reference (norm > 0, |dip| ≤ 90°, both or neither)".into()),
        }
        if !(self.vibration_mps2.is_finite() && (0.0..=1000.0).contains(&self.vibration_mps2)) {
            return Some(format!(
                "vibration {} m/s² (0 to 1000 expected)",
                self.vibration_mps2
            ));
        }
        None
    }

    /// The state after `elapsed_s` without measurements: each bias variance grown by
    /// `bias_var_rate`·elapsed ((rad/s)²/s, the bias instability's random walk), at most to
    /// `max_var` (the filter's initial variance: the state never claims less than a cold start
    /// would know).
    pub fn aged(&self, elapsed_s: f64, bias_var_rate: f64, max_var: f64) -> Self {
        let mut out = *self;
        let grow = (bias_var_rate * elapsed_s.max(0.0)).max(0.0);
        for i in 0..3 {
            out.gyro_bias_cov[i][i] = (out.gyro_bias_cov[i][i] + grow).min(max_var.max(1e-300));
        }
        // A diagonal cut down to max_var may leave off-diagonal terms too large for it.
        for i in 0..3 {
            for j in 0..3 {
                if i != j {
                    let lim = (out.gyro_bias_cov[i][i] * out.gyro_bias_cov[j][j]).sqrt() * 0.99;
                    out.gyro_bias_cov[i][j] = out.gyro_bias_cov[i][j].clamp(-lim, lim);
                }
            }
        }
        out
    }

    /// The state as flat `warm.*` metadata entries (shortest round-trip numbers, so that
    /// [`WarmState::from_entries`] gives back the same bits).
    pub fn entries(&self) -> Vec<(String, String)> {
        let text = |v: &serde_json::Value| v.to_string();
        let mut out = vec![
            (
                "warm.gyro_bias_radps".to_owned(),
                text(&serde_json::json!(self.gyro_bias_radps)),
            ),
            (
                "warm.gyro_bias_cov".to_owned(),
                text(&serde_json::json!(self.gyro_bias_cov)),
            ),
            (
                "warm.vibration_mps2".to_owned(),
                text(&serde_json::json!(self.vibration_mps2)),
            ),
        ];
        if let (Some(n), Some(d)) = (self.mag_norm, self.mag_dip_rad) {
            out.push(("warm.mag_norm".to_owned(), text(&serde_json::json!(n))));
            out.push(("warm.mag_dip_rad".to_owned(), text(&serde_json::json!(d))));
        }
        out
    }

    /// The warm state a recording's `fuser` metadata says the run started from: `Ok(None)`
    /// for a cold start (no `warm.*` entries).
    pub fn from_entries(
        values: &std::collections::BTreeMap<String, String>,
    ) -> Result<Option<Self>, String> {
        let Some(bias) = values.get("warm.gyro_bias_radps") else {
            return Ok(None);
        };
        let parse = |key: &str| -> Result<serde_json::Value, String> {
            let text = values.get(key).ok_or_else(|| {
                format!("the fuser metadata has warm.gyro_bias_radps but no {key}")
            })?;
            serde_json::from_str(text).map_err(|e| format!("{key}: {e}"))
        };
        let bias_v: serde_json::Value =
            serde_json::from_str(bias).map_err(|e| format!("warm.gyro_bias_radps: {e}"))?;
        let opt = |key: &str| -> Result<Option<f64>, String> {
            match values.get(key) {
                None => Ok(None),
                Some(t) => t
                    .parse::<f64>()
                    .map(Some)
                    .map_err(|e| format!("{key}: {e}")),
            }
        };
        let state = WarmState {
            gyro_bias_radps: serde_json::from_value(bias_v)
                .map_err(|e| format!("warm.gyro_bias_radps: {e}"))?,
            gyro_bias_cov: serde_json::from_value(parse("warm.gyro_bias_cov")?)
                .map_err(|e| format!("warm.gyro_bias_cov: {e}"))?,
            vibration_mps2: serde_json::from_value(parse("warm.vibration_mps2")?)
                .map_err(|e| format!("warm.vibration_mps2: {e}"))?,
            mag_norm: opt("warm.mag_norm")?,
            mag_dip_rad: opt("warm.mag_dip_rad")?,
        };
        if let Some(why) = state.implausible() {
            return Err(format!("the recorded warm state is implausible: {why}"));
        }
        Ok(Some(state))
    }
}

/// A state file: the state, whose it is, and when it was saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateFile {
    /// The device the state belongs to (the source's identity: an MTi's serial number, …).
    pub device: String,
    /// The filter that saved it.
    pub filter: String,
    /// Wall-clock time of the save, ns since 1970.
    pub saved_unix_ns: u64,
    /// The state.
    pub state: WarmState,
}

/// The format's name and version, first in the file.
const MAGIC: &str = "attitude-fuser-state/1";

/// Why a state file was not taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    /// No file (the first run).
    #[error("no state file at {0}")]
    Missing(PathBuf),
    /// It could not be read.
    #[error("cannot read the state file {path}: {reason}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        reason: String,
    },
    /// Its checksum or structure is wrong.
    #[error("the state file is damaged: {0}")]
    Damaged(String),
    /// Its values are implausible.
    #[error("the state file holds an implausible {0}")]
    Implausible(String),
    /// Another device saved it.
    #[error("the state file is of device {saved:?}, this is {running:?}")]
    OtherDevice {
        /// The device in the file.
        saved: String,
        /// The device now.
        running: String,
    },
    /// Another filter saved it.
    #[error("the state file was saved by filter {saved:?}, this is {running:?}")]
    OtherFilter {
        /// The filter in the file.
        saved: String,
        /// The filter now.
        running: String,
    },
    /// Too old, or from the future (a clock set back).
    #[error("the state file was saved {age_s:.0} s ago (taken from 0 to {max_age_s} s)")]
    Age {
        /// Seconds since it was saved (negative: in the future).
        age_s: f64,
        /// `state_max_age_s`.
        max_age_s: f64,
    },
    /// The source's identity is unknown: no state can be matched to it.
    #[error("the source's identity is unknown (no imu-reader session record)")]
    UnknownDevice,
}

impl StateFile {
    /// The file's text.
    pub fn encode(&self) -> String {
        let body = serde_json::json!({ "format": MAGIC, "file": self }).to_string();
        format!("{body}\ncrc32 {:08x}\n", crc32fast::hash(body.as_bytes()))
    }

    /// The state of a file's text; a damaged or implausible one is refused.
    pub fn decode(text: &str) -> Result<Self, Refused> {
        let damaged = |why: &str| Refused::Damaged(why.to_owned());
        let mut lines = text.split('\n');
        let body = lines.next().ok_or_else(|| damaged("empty"))?;
        let crc_line = lines
            .next()
            .ok_or_else(|| damaged("no checksum line (truncated?)"))?;
        if lines.any(|l| !l.is_empty()) {
            return Err(damaged("text after the checksum line"));
        }
        let crc = crc_line
            .strip_prefix("crc32 ")
            .ok_or_else(|| damaged("no checksum line (truncated?)"))?;
        // Compared as the text written, so that any change to the line is damage.
        if format!("{:08x}", crc32fast::hash(body.as_bytes())) != crc {
            return Err(damaged("checksum mismatch"));
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Outer {
            format: String,
            file: StateFile,
        }
        let outer: Outer =
            serde_json::from_str(body).map_err(|e| Refused::Damaged(e.to_string()))?;
        if outer.format != MAGIC {
            return Err(Refused::Damaged(format!(
                "format {:?}, this build reads {MAGIC:?}",
                outer.format
            )));
        }
        if let Some(why) = outer.file.state.implausible() {
            return Err(Refused::Implausible(why));
        }
        Ok(outer.file)
    }

    /// Reads and decodes `path`. A file over 64 kB is refused unread (a state file is
    /// a few hundred bytes).
    pub fn load(path: &Path) -> Result<Self, Refused> {
        let unreadable = |e: std::io::Error| Refused::Unreadable {
            path: path.to_owned(),
            reason: e.to_string(),
        };
        let meta = match std::fs::metadata(path) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Refused::Missing(path.to_owned()))
            }
            Err(e) => return Err(unreadable(e)),
        };
        if !meta.is_file() {
            return Err(Refused::Unreadable {
                path: path.to_owned(),
                reason: "not a regular file".into(),
            });
        }
        if meta.len() > 65_536 {
            return Err(Refused::Damaged(format!("{} bytes long", meta.len())));
        }
        let bytes = std::fs::read(path).map_err(unreadable)?;
        let text = std::str::from_utf8(&bytes).map_err(|_| damaged_utf8())?;
        Self::decode(text)
    }

    /// Whether the state may be taken by `device` running `filter` at `now_unix_ns`; the
    /// state, aged, when it may.
    pub fn take(
        &self,
        device: Option<&str>,
        filter: &str,
        now_unix_ns: u64,
        max_age_s: f64,
    ) -> Result<f64, Refused> {
        let device = device.ok_or(Refused::UnknownDevice)?;
        if self.device != device {
            return Err(Refused::OtherDevice {
                saved: self.device.clone(),
                running: device.to_owned(),
            });
        }
        if self.filter != filter {
            return Err(Refused::OtherFilter {
                saved: self.filter.clone(),
                running: filter.to_owned(),
            });
        }
        let age_s = (now_unix_ns as f64 - self.saved_unix_ns as f64) * 1e-9;
        // A few seconds in the future is clock noise between two saves; more is a clock set
        // back, and nothing says how old the state really is.
        if !(-5.0..=max_age_s).contains(&age_s) {
            return Err(Refused::Age { age_s, max_age_s });
        }
        Ok(age_s.max(0.0))
    }

    /// Writes the file at `path` atomically: a temporary file beside it, fsync, rename over
    /// `path`, fsync of the directory.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
            _ => PathBuf::from("."),
        };
        let name = path
            .file_name()
            .ok_or_else(|| std::io::Error::other("the state file's path has no file name"))?;
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".{}.tmp", std::process::id()));
        let tmp = dir.join(tmp_name);
        let result = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(self.encode().as_bytes())?;
            f.sync_all()?;
            drop(f);
            std::fs::rename(&tmp, path)?;
            std::fs::File::open(&dir)?.sync_all()
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result
    }
}

fn damaged_utf8() -> Refused {
    Refused::Damaged("not UTF-8 text".into())
}

/// The source's identity in an imu-reader session record: an MTi's serial number (device
/// id), an autopilot's system, a replayed file, the synthetic profile.
pub fn device_identity(record: &serde_json::Map<String, serde_json::Value>) -> Option<String> {
    let get = |k: &str| record.get(k).and_then(|v| v.as_str());
    if let Some(id) = get("device_id") {
        return Some(format!("mti:{id}"));
    }
    let source = get("source")?;
    Some(match source {
        "synthetic" => format!("synthetic:{}", get("profile").unwrap_or("?")),
        "mavlink" => format!("mavlink:{}", get("autopilot").unwrap_or("?")),
        "replay" => format!("replay:{}", get("replay.path").unwrap_or("?")),
        other => format!("source:{other}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn file() -> StateFile {
        StateFile {
            device: "mti:0380ABCD".into(),
            filter: "keel".into(),
            saved_unix_ns: 1_766_000_000_000_000_000,
            state: WarmState {
                gyro_bias_radps: [0.07, -0.01, 0.1 / 3.0],
                gyro_bias_cov: [[1e-6, 1e-8, 0.0], [1e-8, 2e-6, 0.0], [0.0, 0.0, 3e-6]],
                mag_norm: Some(48.5),
                mag_dip_rad: Some(1.1),
                vibration_mps2: 0.3,
            },
        }
    }

    #[test]
    fn a_saved_file_reads_back_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fuser.state");
        file().save(&path).unwrap();
        assert_eq!(StateFile::load(&path).unwrap(), file());
        // Nothing left beside it.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn another_device_another_filter_or_an_old_state_is_refused() {
        let f = file();
        let now = f.saved_unix_ns + 10_000_000_000;
        assert_eq!(f.take(Some("mti:0380ABCD"), "keel", now, 86400.0), Ok(10.0));
        assert!(matches!(
            f.take(Some("mti:0380FFFF"), "keel", now, 86400.0),
            Err(Refused::OtherDevice { .. })
        ));
        assert!(matches!(
            f.take(None, "keel", now, 86400.0),
            Err(Refused::UnknownDevice)
        ));
        assert!(matches!(
            f.take(Some("mti:0380ABCD"), "mekf", now, 86400.0),
            Err(Refused::OtherFilter { .. })
        ));
        assert!(matches!(
            f.take(Some("mti:0380ABCD"), "keel", now, 5.0),
            Err(Refused::Age { .. })
        ));
        let past = f.saved_unix_ns - 3_600_000_000_000;
        assert!(matches!(
            f.take(Some("mti:0380ABCD"), "keel", past, 86400.0),
            Err(Refused::Age { .. })
        ));
    }

    #[test]
    fn every_truncation_of_a_file_is_refused() {
        let text = file().encode();
        for cut in 0..text.len() - 1 {
            // The last byte is the final newline: without it the file is still whole.
            assert!(StateFile::decode(&text[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn implausible_values_are_refused_even_with_a_good_checksum() {
        for bad in [f64::NAN, 1.0, -1e300] {
            let mut f = file();
            f.state.gyro_bias_radps[1] = bad;
            let text = f.encode();
            assert!(
                matches!(
                    StateFile::decode(&text),
                    Err(Refused::Implausible(_)) | Err(Refused::Damaged(_))
                ),
                "{bad}"
            );
        }
        let mut f = file();
        f.state.gyro_bias_cov[0][0] = -1.0;
        assert!(matches!(
            StateFile::decode(&f.encode()),
            Err(Refused::Implausible(_))
        ));
    }

    #[test]
    fn the_bias_uncertainty_grows_with_the_time_elapsed_up_to_the_cold_start() {
        let s = file().state;
        let aged = s.aged(100.0, 1e-8, 0.01);
        assert!((aged.gyro_bias_cov[0][0] - (1e-6 + 1e-6)).abs() < 1e-18);
        let very = s.aged(1e12, 1e-8, 0.01);
        assert_eq!(very.gyro_bias_cov[2][2], 0.01);
        assert!(very.implausible().is_none());
    }

    #[test]
    fn the_metadata_entries_give_back_the_state_bit_for_bit() {
        let s = file().state;
        let m: std::collections::BTreeMap<String, String> = s.entries().into_iter().collect();
        assert_eq!(WarmState::from_entries(&m), Ok(Some(s)));
        assert_eq!(WarmState::from_entries(&Default::default()), Ok(None));
    }

    /// The child of [`a_save_killed_at_any_moment_leaves_the_old_file_or_the_new_one`]: saves
    /// in a loop until killed.
    const SAVE_LOOP_ENV: &str = "FUSER_WARM_SAVE_LOOP";

    #[test]
    fn a_save_killed_at_any_moment_leaves_the_old_file_or_the_new_one() {
        if let Ok(path) = std::env::var(SAVE_LOOP_ENV) {
            let mut f = file();
            for k in 0.. {
                f.saved_unix_ns = 1_766_000_000_000_000_000 + k;
                f.state.gyro_bias_radps[0] = (k % 1000) as f64 * 1e-4;
                let _ = f.save(Path::new(&path));
            }
            return;
        }
        // GIVEN a process saving the state over and over, SIGKILLed at a different moment in
        // each round (this process's own test binary, running only this test as the child).
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fuser.state");
        let exe = std::env::current_exe().unwrap();
        let mut whole = 0;
        for round in 0..30u64 {
            let mut child = std::process::Command::new(&exe)
                .args([
                    "--exact",
                    "warm::tests::a_save_killed_at_any_moment_leaves_the_old_file_or_the_new_one",
                    "--test-threads=1",
                ])
                .env(SAVE_LOOP_ENV, &path)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20 + (round * 37) % 90));
            child.kill().unwrap();
            child.wait().unwrap();
            // THEN the file is missing (killed before the first rename) or whole, never a
            // part of one that a start would take or would have to guess at.
            match StateFile::load(&path) {
                Ok(f) => {
                    assert_eq!(f.device, "mti:0380ABCD");
                    whole += 1;
                }
                Err(Refused::Missing(_)) => {}
                Err(e) => panic!("round {round}: {e}"),
            }
        }
        assert!(whole > 0, "no round got as far as a save");
    }

    proptest! {
        #[test]
        fn a_flipped_bit_anywhere_is_refused(pos in 0usize..10_000, bit in 0u8..8) {
            let mut bytes = file().encode().into_bytes();
            let pos = pos % (bytes.len() - 1);
            bytes[pos] ^= 1 << bit;
            if let Ok(text) = std::str::from_utf8(&bytes) {
                // A flip that makes the text whole and valid again would need a CRC collision.
                prop_assert!(StateFile::decode(text).is_err());
            }
        }
    }
}
