//! Configuration common to every process (`[pipeline]` in the TOML file), and the loader every
//! binary uses.
//!
//! ```
//! use shared::config::{CommonConfig, FlowMode};
//! let c: CommonConfig = toml::from_str("prefix = \"bench1\"\nflow = \"as-fast-as-possible\"").unwrap();
//! assert_eq!(c.flow, FlowMode::AsFastAsPossible);
//! c.validate().unwrap();
//! ```

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How producers and consumers share the load (DESIGN.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FlowMode {
    /// No consumer ever slows a producer: one that falls behind loses the oldest samples, and the
    /// loss shows as a gap in `seq`. For a device or a real-time source.
    #[default]
    Live,
    /// Producers wait for their consumers, so nothing is lost and the run is as fast as its
    /// slowest stage. For replay at full speed and tests.
    AsFastAsPossible,
}

/// Settings every process must agree on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommonConfig {
    /// Namespace of every service (and the iceoryx2 domain): two pipelines with different
    /// prefixes never see each other. 1–48 characters of `A–Z a–z 0–9 _ -`. Default `attitude`.
    pub prefix: String,
    /// Flow control; every process of one pipeline must use the same. Default `live`.
    pub flow: FlowMode,
    /// iceoryx2's root path (node and service records, event sockets): a directory of this
    /// user that no one else can enter, created 0700 when missing; e.g. systemd's
    /// `RuntimeDirectory=` (`/run/attitude`). Every process of one pipeline must use the same.
    /// Default: `$ATTITUDE_IOX2_ROOT`, else iceoryx2's own (`/tmp/iceoryx2/`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iceoryx2_root: Option<PathBuf>,
}

impl Default for CommonConfig {
    fn default() -> Self {
        Self {
            prefix: "attitude".to_owned(),
            flow: FlowMode::Live,
            iceoryx2_root: None,
        }
    }
}

impl CommonConfig {
    /// Checks what serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_prefix(&self.prefix)?;
        match &self.iceoryx2_root {
            Some(root) if !root.is_absolute() || root.as_os_str().len() > MAX_ROOT_LEN => {
                Err(ConfigError::OutOfRange {
                    key: "pipeline.iceoryx2_root",
                    value: root.display().to_string(),
                    expected: "an absolute path of at most 64 bytes",
                })
            }
            _ => Ok(()),
        }
    }
}

/// Longest accepted iceoryx2 root path: iceoryx2's event sockets live under it, with names of
/// about 40 bytes plus the prefix, and a unix socket's path holds at most 108 bytes.
const MAX_ROOT_LEN: usize = 64;

/// Longest accepted prefix: node and service names must stay within iceoryx2's limits.
pub const MAX_PREFIX_LEN: usize = 48;

/// Checks that `prefix` can name files, nodes and services.
pub fn validate_prefix(prefix: &str) -> Result<(), ConfigError> {
    let ok_chars = prefix
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if prefix.is_empty() || prefix.len() > MAX_PREFIX_LEN || !ok_chars {
        return Err(ConfigError::BadPrefix {
            prefix: prefix.to_owned(),
        });
    }
    Ok(())
}

/// What can go wrong reading configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read configuration file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML for this configuration.
    #[error("configuration file {path} is invalid: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message, naming the key and line.
        message: String,
    },
    /// The prefix cannot be used as a namespace.
    #[error("prefix {prefix:?} is not usable: it must be 1–{MAX_PREFIX_LEN} characters of A–Z a–z 0–9 _ -")]
    BadPrefix {
        /// The rejected prefix.
        prefix: String,
    },
    /// A value is out of its valid range.
    #[error("{key} = {value} is out of range: {expected}")]
    OutOfRange {
        /// The configuration key.
        key: &'static str,
        /// The rejected value, as text.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
}

impl crate::exit::ExitStatus for ConfigError {
    fn exit_code(&self) -> Option<u8> {
        Some(crate::exit::USAGE)
    }
}

/// The one check of a configured number: finite and within `lo..=hi` (the range the key's line
/// in `attitude config default` states as `expected`); the error names the key. Every duration
/// and rate of every section goes through here (or [`seconds`]), so that nothing `config check`
/// accepts can fail later as a duration or a count.
pub fn in_range(
    key: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<f64, ConfigError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(ConfigError::OutOfRange {
            key,
            value: value.to_string(),
            expected,
        })
    }
}

/// A configured number of seconds, checked as [`in_range`] (with `hi` at most a year, so that
/// the instant it gives added to now still exists), as a [`Duration`].
pub fn seconds(
    key: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<std::time::Duration, ConfigError> {
    let s = in_range(key, value, lo.max(0.0), hi.min(MAX_SECONDS), expected)?;
    Ok(duration_s(s))
}

/// Longest duration any key accepts, s: a year.
pub const MAX_SECONDS: f64 = 366.0 * 86_400.0;

/// Seconds as a [`Duration`], never panicking: NaN and negatives are 0, anything beyond
/// [`MAX_SECONDS`] is [`MAX_SECONDS`]. For values already checked with [`in_range`], where a
/// bug elsewhere must not turn into an abort.
pub fn duration_s(value: f64) -> std::time::Duration {
    let clamped = if value.is_nan() {
        0.0
    } else {
        value.clamp(0.0, MAX_SECONDS)
    };
    std::time::Duration::from_secs_f64(clamped)
}

/// The text of a configuration file; `-` reads standard input (how a supervisor hands its
/// children their configuration without a file).
pub fn read_config_text(path: &Path) -> Result<String, ConfigError> {
    let read = if path == Path::new("-") {
        std::io::read_to_string(std::io::stdin())
    } else {
        std::fs::read_to_string(path)
    };
    read.map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })
}

/// Reads a TOML file into `T` (see [`read_config_text`]); a missing `path` gives
/// `T::default()`.
pub fn load_toml<T: serde::de::DeserializeOwned + Default>(
    path: Option<&Path>,
) -> Result<T, ConfigError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = read_config_text(path)?;
    toml::from_str(&text).map_err(|e| ConfigError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_number_out_of_range_is_refused_by_key_and_none_panics_as_a_duration() {
        for bad in [
            f64::NAN,
            f64::INFINITY,
            -1.0,
            1e20,
            1e300,
            f64::NEG_INFINITY,
        ] {
            let err = seconds("x.wait_s", bad, 0.0, 60.0, "0–60 s").unwrap_err();
            assert!(err.to_string().contains("x.wait_s"), "{err}");
            assert!(duration_s(bad) <= std::time::Duration::from_secs_f64(MAX_SECONDS));
        }
        assert_eq!(
            seconds("x", 1.5, 0.0, 60.0, "").unwrap(),
            std::time::Duration::from_millis(1500)
        );
        assert!(in_range("x", 1e300, 0.0, f64::MAX, "").is_ok());
    }

    #[test]
    fn prefix_with_a_slash_is_rejected_by_name() {
        let err = validate_prefix("a/b").unwrap_err();
        assert!(err.to_string().contains("\"a/b\""), "{err}");
    }

    #[test]
    fn empty_and_overlong_prefixes_are_rejected() {
        assert!(validate_prefix("").is_err());
        assert!(validate_prefix(&"x".repeat(MAX_PREFIX_LEN + 1)).is_err());
        assert!(validate_prefix("test-1_a").is_ok());
    }

    #[test]
    fn unknown_key_is_an_error_that_names_it() {
        let err = toml::from_str::<CommonConfig>("prefx = \"a\"").unwrap_err();
        assert!(err.to_string().contains("prefx"), "{err}");
    }

    #[test]
    fn missing_file_path_gives_defaults_and_a_missing_file_an_error() {
        let c: CommonConfig = load_toml(None).unwrap();
        assert_eq!(c, CommonConfig::default());
        let err = load_toml::<CommonConfig>(Some(Path::new("/nonexistent/x.toml"))).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/x.toml"));
    }
}
