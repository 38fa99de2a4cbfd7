//! The one TOML file every process reads: each process takes its own section.
//!
//! ```toml
//! [pipeline]
//! prefix = "attitude"
//! flow = "live"
//! [reader]
//! source = "synthetic"
//! [reader.synthetic]
//! profile = "paper-sim2"
//! duration_s = 10.0
//! [fuser]
//! filter = "paper"
//! [fuser.paper]
//! acc_noise_var = 0.01
//! [logger]
//! output = "session.mcap"
//! [mavlink]
//! url = "udpout:127.0.0.1:14550"
//! rate = 50
//! ```

use serde::{Deserialize, Serialize};
use shared::config::{load_toml, ConfigError};
use shared::CommonConfig;
use std::path::Path;

/// The whole configuration file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FileConfig {
    /// Settings every process shares.
    pub pipeline: CommonConfig,
    /// The imu-reader and its sources.
    pub reader: imu_reader::service::Config,
    /// The fuser.
    pub fuser: fuser::service::Config,
    /// The logger.
    pub logger: logger::service::Config,
    /// How `launch` and `run` restart services that die.
    pub supervisor: crate::supervisor::RestartPolicy,
    /// The bridge to Foxglove and Zenoh: kept as written and handed to `attitude-bridge`, which
    /// checks it (its keys: `bridge/src/config.rs`). Present = `run` starts the bridge.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bridge: Option<toml::Table>,
    /// The MAVLink output (`attitude mavlink`; `attitude run` starts it when `url` is set).
    pub mavlink: attitude_mavlink::service::Config,
}

/// The documented configuration `attitude config default` prints: every key at its default,
/// each with a comment saying what it is, its unit, its range and its default. The tests below
/// keep it equal to [`FileConfig::default`] and complete.
pub const DEFAULT_TOML: &str = include_str!("../assets/attitude.default.toml");

impl FileConfig {
    /// Reads `path` (defaults when `None`).
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        load_toml(path)
    }

    /// One line saying what this configuration runs (for `attitude config check`).
    pub fn describe(&self) -> String {
        use imu_reader::source::SourceKind;
        let reader = &self.reader;
        let source = match &reader.source {
            SourceKind::Synthetic => {
                let s = &reader.synthetic;
                let rate = s
                    .scenario_spec()
                    .map_or_else(|| s.spec().rate_hz, |spec| spec.rate_hz);
                let pace = if s.realtime { "real time" } else { "unpaced" };
                format!(
                    "synthetic {} for {} s at {rate} Hz ({pace})",
                    s.profile.name(),
                    s.duration_s
                )
            }
            SourceKind::Mti => {
                let m = &reader.mti;
                let length = m
                    .duration_s
                    .map_or_else(|| "until stopped".to_owned(), |d| format!("for {d} s"));
                format!(
                    "MTi on {} at {} bit/s, {} Hz, {length}",
                    m.port, m.baud, m.rate_hz
                )
            }
            SourceKind::Mavlink(url) => {
                let m = &reader.mavlink;
                let url = url
                    .as_ref()
                    .or(m.url.as_ref())
                    .map_or_else(|| "?".to_owned(), |u| u.to_string());
                let length = m
                    .duration_s
                    .map_or_else(|| "until stopped".to_owned(), |d| format!("for {d} s"));
                format!("a flight controller over MAVLink at {url}, {length}")
            }
            SourceKind::Replay(_) => format!(
                "replay of {} at speed {}",
                reader
                    .replay_path()
                    .map_or_else(|| "?".into(), |p| p.display().to_string()),
                reader.replay.speed
            ),
        };
        let realtime = |name: &str, rt: &shared::realtime::RealtimeConfig| {
            if !rt.is_set() {
                return String::new();
            }
            let priority = rt
                .priority
                .map_or_else(String::new, |p| format!(" SCHED_FIFO {p}"));
            let cpus = if rt.cpus.is_empty() {
                String::new()
            } else {
                format!(" on CPUs {:?}", rt.cpus)
            };
            format!(" ({name}{priority}{cpus})")
        };
        let logger = &self.logger;
        let mut split = Vec::new();
        if let Some(bytes) = logger.split_size_bytes {
            split.push(format!("{bytes} bytes"));
        }
        if let Some(s) = logger.split_duration_s {
            split.push(format!("{s} s"));
        }
        let split = if split.is_empty() {
            String::new()
        } else {
            format!(" in parts of {}", split.join(" or "))
        };
        format!(
            "{source}{} → fuser {}{} → logger {}{split}; prefix {}, flow {}",
            realtime("reader", &reader.realtime),
            self.fuser.filter.filter.name(),
            realtime("fuser", &self.fuser.realtime),
            logger.output.display(),
            self.pipeline.prefix,
            match self.pipeline.flow {
                shared::FlowMode::Live => "live",
                shared::FlowMode::AsFastAsPossible => "as-fast-as-possible",
            },
        )
    }
}

/// Command-line overrides of `[pipeline]`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Configuration file (TOML); command-line options override it.
    #[arg(long, short = 'c', value_name = "FILE", global = true)]
    pub config: Option<std::path::PathBuf>,
    /// Namespace of every service: pipelines with different prefixes never see each other.
    #[arg(long, value_name = "NAME", global = true)]
    pub prefix: Option<String>,
    /// Flow control: `live` (a slow consumer loses the oldest samples, counted) or
    /// `as-fast-as-possible` (producers wait for consumers; nothing is lost).
    #[arg(long, value_enum, global = true)]
    pub flow: Option<shared::FlowMode>,
}

impl CommonArgs {
    /// Loads the file and applies the overrides.
    pub fn load(&self) -> Result<FileConfig, ConfigError> {
        let mut cfg = FileConfig::load(self.config.as_deref())?;
        if let Some(p) = &self.prefix {
            cfg.pipeline.prefix = p.clone();
        }
        if let Some(f) = self.flow {
            cfg.pipeline.flow = f;
        }
        cfg.pipeline.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses() {
        let text = include_str!("config.rs")
            .lines()
            .skip_while(|l| !l.starts_with("//! ```toml"))
            .skip(1)
            .take_while(|l| !l.starts_with("//! ```"))
            .map(|l| l.trim_start_matches("//!").trim_start())
            .collect::<Vec<_>>()
            .join("\n");
        let cfg: FileConfig = toml::from_str(&text).unwrap();
        assert_eq!(cfg.fuser.filter.paper.acc_noise_var, 0.01);
    }

    #[test]
    fn a_serialised_configuration_reads_back_equal() {
        let cfg = FileConfig::default();
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(toml::from_str::<FileConfig>(&text).unwrap(), cfg);
    }

    #[test]
    fn a_misspelt_section_key_is_named_in_the_error() {
        let err = toml::from_str::<FileConfig>("[fuser]\nfilterr = \"paper\"").unwrap_err();
        assert!(err.to_string().contains("filterr"), "{err}");
    }

    /// One key line of [`DEFAULT_TOML`]: set (`key = value`) or absent (`#key = value`).
    struct KeyLine {
        /// `table.key`.
        path: String,
        /// The line's index.
        line: usize,
        /// Whether it is `#key = value`.
        commented_out: bool,
        /// Whether the line above is a comment (`# …`).
        documented: bool,
    }

    /// Every key line of the documented default file, with its table.
    fn key_lines() -> Vec<KeyLine> {
        let lines: Vec<&str> = DEFAULT_TOML.lines().collect();
        let mut table = String::new();
        let mut out = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                table = name.to_owned();
                continue;
            }
            let (body, commented_out) = match line.strip_prefix('#') {
                Some(rest) => (rest, true),
                None => (*line, false),
            };
            let Some((key, _)) = body.split_once(" = ") else {
                continue;
            };
            if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                continue;
            }
            out.push(KeyLine {
                path: format!("{table}.{key}"),
                line: i,
                commented_out,
                documented: i > 0 && lines[i - 1].starts_with("# "),
            });
        }
        out
    }

    /// The dotted paths of every value that is not a table (arrays included).
    fn leaf_paths(prefix: &str, value: &toml::Value, out: &mut Vec<String>) {
        match value {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    leaf_paths(&path, v, out);
                }
            }
            _ => out.push(prefix.to_owned()),
        }
    }

    #[test]
    fn the_documented_default_file_is_exactly_the_default_configuration() {
        let cfg: FileConfig = toml::from_str(DEFAULT_TOML)
            .unwrap_or_else(|e| panic!("assets/attitude.default.toml does not parse: {e}"));
        assert_eq!(cfg, FileConfig::default());
    }

    #[test]
    fn every_key_of_the_default_configuration_is_in_the_documented_file_with_a_comment() {
        let serialised = toml::Value::try_from(FileConfig::default()).unwrap();
        let mut keys = Vec::new();
        leaf_paths("", &serialised, &mut keys);
        let lines = key_lines();
        let mut problems = Vec::new();
        for key in &keys {
            match lines.iter().find(|l| !l.commented_out && &l.path == key) {
                None => problems.push(format!(
                    "{key} is missing: add `{} = …` under its table, with a comment line above \
                     (meaning, unit, range, default)",
                    key.rsplit('.').next().unwrap_or(key)
                )),
                Some(l) if !l.documented => problems.push(format!(
                    "{key} (line {}) has no comment line above it (meaning, unit, range, default)",
                    l.line + 1
                )),
                Some(_) => {}
            }
        }
        for l in lines.iter().filter(|l| !l.documented && l.commented_out) {
            // An example that replaces a set key follows that key's own documented line.
            let replaces = lines
                .iter()
                .any(|k| !k.commented_out && k.path == l.path && k.line + 1 == l.line);
            if !replaces {
                problems.push(format!(
                    "#{} (line {}) has no comment line above it",
                    l.path,
                    l.line + 1
                ));
            }
        }
        assert!(
            problems.is_empty(),
            "assets/attitude.default.toml is out of date:\n{}",
            problems.join("\n")
        );
    }

    #[test]
    fn every_commented_out_example_in_the_documented_file_is_valid_when_uncommented() {
        let lines: Vec<&str> = DEFAULT_TOML.lines().collect();
        let keys = key_lines();
        // A signing key's example names a file this machine does not have (its check reads
        // it); `attitude_mavlink::signing` tests the check on real files.
        let examples: Vec<&KeyLine> = keys
            .iter()
            .filter(|k| k.commented_out && !k.path.ends_with(".signing_key"))
            .collect();
        assert!(!examples.is_empty());
        for example in examples {
            // The example replaces the key's set line, if it has one.
            let replaced = keys
                .iter()
                .find(|k| !k.commented_out && k.path == example.path)
                .map(|k| k.line);
            let text: Vec<&str> = lines
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != replaced)
                .map(|(i, l)| if i == example.line { &l[1..] } else { *l })
                .collect();
            let cfg: FileConfig = toml::from_str(&text.join("\n")).unwrap_or_else(|e| {
                panic!(
                    "#{} (line {}), uncommented, does not parse: {e}",
                    example.path,
                    example.line + 1
                )
            });
            assert_ne!(
                cfg,
                FileConfig::default(),
                "#{} (line {}) changes nothing",
                example.path,
                example.line + 1
            );
            crate::run::check_before_start(&cfg).unwrap_or_else(|e| {
                panic!(
                    "#{} (line {}), uncommented, is refused: {e:#}",
                    example.path,
                    example.line + 1
                )
            });
        }
    }

    #[test]
    fn the_description_names_the_source_the_filter_and_the_output() {
        let line = FileConfig::default().describe();
        for part in [
            "synthetic paper-sim2",
            "100 Hz",
            "fuser keel",
            "session.mcap",
        ] {
            assert!(line.contains(part), "{line}");
        }
    }
}
