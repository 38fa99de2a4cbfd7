//! The logger's settings: `[logger]` in the configuration file, and the command line's
//! overrides of it.

use recording::split;
use recording::writer::{ChannelPlan, Profile, RecorderOptions};
use serde::{Deserialize, Serialize};
use shared::config::ConfigError;
use shared::units::{parse_duration, parse_size};
use std::path::PathBuf;
use std::time::Duration;

/// Logger settings (`[logger]` in the TOML file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The MCAP file to write. Default `session.mcap`.
    pub output: PathBuf,
    /// Close a chunk (and push it to the OS) once it spans this much log time, seconds; bounds
    /// what a crash can lose. Default 1.0 s, range 0.01–3600 s.
    pub chunk_duration_s: f64,
    /// Close a chunk once its messages hold this many uncompressed bytes. Default 1 MiB
    /// (1 048 576), range 4 KiB–64 MiB.
    pub chunk_size_bytes: u64,
    /// zstd compression level: 0 = zstd's default (3), 1 (fastest) to 22 (smallest). Default 6:
    /// 3 % smaller than 3 for about a fifth more of the logger's CPU, 2 % of a core at 2 kHz
    /// (BENCHMARKS.md, "Recording size"). (Negative zstd levels are not accepted by the MCAP
    /// writer.)
    pub compression_level: i32,
    /// The zstd level instead of `compression_level` when the pipeline runs as fast as possible
    /// (`flow = "as-fast-as-possible"`: a replay at `--speed max`, an unpaced synthetic
    /// source): there the logger's compression is what bounds the whole run's speed (level 6
    /// took 45 % of the three processes' CPU), and a few percent of file size matter less.
    /// Same range. Default 1. (`--compression-level` sets both.)
    pub unpaced_compression_level: i32,
    /// Replace an existing file at `output`. When false, an existing file is an error. Default
    /// true. (Under a supervisor that restarts the logger, false keeps a crashed recording.)
    pub overwrite: bool,
    /// `fsync` after every chunk, so a power loss also loses at most the open chunk. Default
    /// true.
    pub sync_each_chunk: bool,
    /// Start a new file once the current one holds this many bytes (parts `NAME_000.mcap`,
    /// `NAME_001.mcap`, … beside `output`). A part ends at the first chunk boundary past the
    /// limit, so it may exceed it by up to one compressed chunk. Default: no size limit.
    pub split_size_bytes: Option<u64>,
    /// Start a new file once the current one spans this much log time, s. Default: none.
    pub split_duration_s: Option<f64>,
    /// Which channels: `"compact"` (default: `/imu/sample` and `/attitude/detail`, every field
    /// bit exact at full rate, `/attitude/pose` at 50 Hz, `/diagnostics`) or `"ros"` (every
    /// channel at full rate, the standard ROS messages too). Recorded in the `session` metadata.
    pub profile: Profile,
    /// Exactly these topics instead of the profile's, at full rate (e.g. `["/imu/sample",
    /// "/attitude/detail", "/imu/data"]`). Default: none (the profile decides).
    pub topics: Option<Vec<String>>,
    /// Rate of `/attitude/pose` (when recorded), Hz; 0 = every attitude. Default: 50 for
    /// `compact`, every attitude for `ros` and for explicit `topics`. Range 0–100000.
    pub pose_rate_hz: Option<f64>,
    /// Rate of `/attitude/detail` (when recorded), Hz; 0 = every attitude. An attitude where
    /// the filter initialises, resets or starts a new session always has its detail. Default: 10
    /// for `compact` (every estimate is in `/attitude/estimate`), every attitude for `ros` and
    /// for explicit `topics`. Range 0–100000.
    pub detail_rate_hz: Option<f64>,
}

/// The logger's default zstd level (see [`Config::compression_level`]).
pub const DEFAULT_COMPRESSION_LEVEL: i32 = 6;
/// The logger's default zstd level as fast as possible (see
/// [`Config::unpaced_compression_level`]): zstd's fastest.
pub const DEFAULT_UNPACED_COMPRESSION_LEVEL: i32 = 1;

impl Default for Config {
    fn default() -> Self {
        Self {
            output: PathBuf::from("session.mcap"),
            chunk_duration_s: 1.0,
            chunk_size_bytes: 1 << 20,
            compression_level: DEFAULT_COMPRESSION_LEVEL,
            unpaced_compression_level: DEFAULT_UNPACED_COMPRESSION_LEVEL,
            overwrite: true,
            sync_each_chunk: true,
            split_size_bytes: None,
            split_duration_s: None,
            profile: Profile::default(),
            topics: None,
            pose_rate_hz: None,
            detail_rate_hz: None,
        }
    }
}

impl Config {
    /// Checks the ranges serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let d = self.chunk_duration_s;
        if !(d.is_finite() && (0.01..=3600.0).contains(&d)) {
            return Err(ConfigError::OutOfRange {
                key: "logger.chunk_duration_s",
                value: d.to_string(),
                expected: "0.01 to 3600 seconds",
            });
        }
        if !(4096..=(64 << 20)).contains(&self.chunk_size_bytes) {
            return Err(ConfigError::OutOfRange {
                key: "logger.chunk_size_bytes",
                value: self.chunk_size_bytes.to_string(),
                expected: "4096 to 67108864 bytes",
            });
        }
        for (key, level) in [
            ("logger.compression_level", self.compression_level),
            (
                "logger.unpaced_compression_level",
                self.unpaced_compression_level,
            ),
        ] {
            if !(0..=22).contains(&level) {
                return Err(ConfigError::OutOfRange {
                    key,
                    value: level.to_string(),
                    expected: "0 (zstd default) to 22",
                });
            }
        }
        if let Some(size) = self.split_size_bytes {
            if size < self.chunk_size_bytes.max(64 << 10) {
                return Err(ConfigError::OutOfRange {
                    key: "logger.split_size_bytes",
                    value: size.to_string(),
                    expected: "at least 64 KiB and at least chunk_size_bytes",
                });
            }
        }
        if let Some(d) = self.split_duration_s {
            if !(d.is_finite() && d >= self.chunk_duration_s.max(0.1)) {
                return Err(ConfigError::OutOfRange {
                    key: "logger.split_duration_s",
                    value: d.to_string(),
                    expected: "at least 0.1 s and at least chunk_duration_s",
                });
            }
        }
        if let Some(topics) = &self.topics {
            ChannelPlan::of_topics(topics).map_err(|topic| ConfigError::OutOfRange {
                key: "logger.topics",
                value: topic,
                expected: "topics of /imu/data, /imu/sample, /imu/reference, /imu/mag, /attitude, \
                           /attitude/pose, /attitude/estimate, /attitude/detail, /diagnostics",
            })?;
        }
        for (key, rate) in [
            ("logger.pose_rate_hz", self.pose_rate_hz),
            ("logger.detail_rate_hz", self.detail_rate_hz),
        ] {
            if let Some(r) = rate {
                if !(r.is_finite() && (0.0..=100_000.0).contains(&r)) {
                    return Err(ConfigError::OutOfRange {
                        key,
                        value: r.to_string(),
                        expected: "0 (every attitude) to 100000 Hz",
                    });
                }
            }
        }
        if self.output.as_os_str().is_empty() {
            return Err(ConfigError::OutOfRange {
                key: "logger.output",
                value: "\"\"".to_owned(),
                expected: "a file path",
            });
        }
        Ok(())
    }

    /// Whether the recording is split into parts.
    pub fn splits(&self) -> bool {
        self.split_size_bytes.is_some() || self.split_duration_s.is_some()
    }

    /// The file part `index` goes to: `output` itself when not splitting.
    pub fn part_path(&self, index: u32) -> PathBuf {
        if self.splits() {
            split::part_path(&self.output, index)
        } else {
            self.output.clone()
        }
    }

    /// These settings as a pipeline of `flow` uses them: as fast as possible, the
    /// `unpaced_compression_level` is the `compression_level`.
    pub fn for_flow(&self, flow: shared::FlowMode) -> Config {
        let mut cfg = self.clone();
        if flow == shared::FlowMode::AsFastAsPossible {
            cfg.compression_level = self.unpaced_compression_level;
        }
        cfg
    }

    /// The recorder options these settings stand for (call [`Config::validate`] first).
    pub fn recorder_options(&self, hardware_id: &str) -> RecorderOptions {
        RecorderOptions {
            chunk_duration_ns: (self.chunk_duration_s * 1e9) as u64,
            chunk_size_bytes: self.chunk_size_bytes,
            compression_level: u32::try_from(self.compression_level).unwrap_or(0),
            overwrite: self.overwrite,
            sync_each_chunk: self.sync_each_chunk,
            hardware_id: hardware_id.to_owned(),
            plan: self.plan(),
        }
    }

    /// The channels these settings record (call [`Config::validate`] first: an unknown topic
    /// is left out here).
    pub fn plan(&self) -> ChannelPlan {
        let mut plan = match &self.topics {
            Some(topics) => ChannelPlan::of_topics(topics).unwrap_or_else(|_| self.profile.plan()),
            None => self.profile.plan(),
        };
        let interval_ns = |hz: f64| if hz > 0.0 { (1e9 / hz) as u64 } else { 0 };
        if let Some(r) = self.pose_rate_hz {
            plan.pose_interval_ns = interval_ns(r);
        }
        if let Some(r) = self.detail_rate_hz {
            plan.detail_interval_ns = interval_ns(r);
        }
        plan
    }
}

/// Command-line overrides of [`Config`].
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
#[group(skip)]
pub struct Args {
    /// MCAP file to write [config: logger.output; default session.mcap].
    #[arg(long, short = 'o', value_name = "PATH", help_heading = "Recording")]
    pub output: Option<PathBuf>,
    /// Close a chunk after this much log time, seconds [default 1.0].
    #[arg(long, value_name = "SECONDS", help_heading = "Recording")]
    pub chunk_duration: Option<f64>,
    /// Close a chunk after this many uncompressed bytes [default 1048576].
    #[arg(long, value_name = "BYTES", help_heading = "Recording")]
    pub chunk_size: Option<u64>,
    /// zstd level, 0 = zstd's default (3), 1–22, whatever the flow [config:
    /// logger.compression_level, default 6; logger.unpaced_compression_level, default 1, when
    /// the pipeline runs as fast as possible].
    #[arg(
        long,
        value_name = "LEVEL",
        allow_negative_numbers = true,
        help_heading = "Recording"
    )]
    pub compression_level: Option<i32>,
    /// Replace an existing output file [the default].
    #[arg(long, conflicts_with = "no_overwrite", help_heading = "Recording")]
    pub overwrite: bool,
    /// Refuse to replace an existing output file.
    #[arg(long, help_heading = "Recording")]
    pub no_overwrite: bool,
    /// Do not fsync after each chunk (a crash still loses at most the open chunk; a power loss
    /// may lose more).
    #[arg(long, help_heading = "Recording")]
    pub no_sync: bool,
    /// Start a new file (NAME_000.mcap, NAME_001.mcap, …) once one holds this much, e.g. 512MiB.
    #[arg(long, value_name = "SIZE", value_parser = parse_size, help_heading = "Recording")]
    pub split_size: Option<u64>,
    /// Start a new file once one spans this long, e.g. 10min.
    #[arg(long, value_name = "TIME", value_parser = parse_duration, help_heading = "Recording")]
    pub split_duration: Option<Duration>,
    /// Record every channel at full rate, the standard ROS messages too (`/imu/data` as
    /// sensor_msgs/Imu, `/attitude`, …): the `ros` profile [config: logger.profile; default
    /// compact: /imu/sample, /attitude/detail, /attitude/pose at 50 Hz, /diagnostics].
    #[arg(long, help_heading = "Recording")]
    pub ros: bool,
    /// Record exactly these topics, comma-separated, e.g. /imu/sample,/attitude/detail,/imu/data
    /// [config: logger.topics].
    #[arg(
        long,
        value_name = "TOPICS",
        value_delimiter = ',',
        help_heading = "Recording"
    )]
    pub topics: Option<Vec<String>>,
    /// Rate of /attitude/pose, Hz, 0 = every attitude [config: logger.pose_rate_hz; default 50
    /// with the compact profile].
    #[arg(long, value_name = "HZ", help_heading = "Recording")]
    pub pose_rate: Option<f64>,
    /// Rate of /attitude/detail (the filter's internal state), Hz, 0 = every attitude [config:
    /// logger.detail_rate_hz; default 10 with the compact profile].
    #[arg(long, value_name = "HZ", help_heading = "Recording")]
    pub detail_rate: Option<f64>,
}

impl Args {
    /// Applies the overrides that were given.
    pub fn apply(&self, cfg: &mut Config) {
        if let Some(o) = &self.output {
            cfg.output = o.clone();
        }
        if let Some(d) = self.chunk_duration {
            cfg.chunk_duration_s = d;
        }
        if let Some(s) = self.chunk_size {
            cfg.chunk_size_bytes = s;
        }
        if let Some(l) = self.compression_level {
            // The level asked for on the command line is this run's, paced or not.
            cfg.compression_level = l;
            cfg.unpaced_compression_level = l;
        }
        if self.overwrite {
            cfg.overwrite = true;
        }
        if self.no_overwrite {
            cfg.overwrite = false;
        }
        if self.no_sync {
            cfg.sync_each_chunk = false;
        }
        if let Some(size) = self.split_size {
            cfg.split_size_bytes = Some(size);
        }
        if let Some(d) = self.split_duration {
            cfg.split_duration_s = Some(d.as_secs_f64());
        }
        if self.ros {
            cfg.profile = Profile::Ros;
        }
        if let Some(t) = &self.topics {
            cfg.topics = Some(t.clone());
        }
        if let Some(r) = self.pose_rate {
            cfg.pose_rate_hz = Some(r);
        }
        if let Some(r) = self.detail_rate {
            cfg.detail_rate_hz = Some(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn defaults_are_valid_and_documented_values() {
        let c = Config::default();
        c.validate().unwrap();
        assert_eq!(c.output, PathBuf::from("session.mcap"));
        assert_eq!(c.chunk_size_bytes, 1_048_576);
        let o = c.recorder_options("h");
        assert_eq!(o.chunk_duration_ns, 1_000_000_000);
    }

    #[test]
    fn unknown_keys_are_rejected_by_name() {
        let err = toml::from_str::<Config>("outptu = \"x\"").unwrap_err();
        assert!(err.to_string().contains("outptu"), "{err}");
    }

    #[test]
    fn out_of_range_values_are_rejected_naming_the_key() {
        for (cfg, key) in [
            (
                Config {
                    chunk_duration_s: 0.0,
                    ..Config::default()
                },
                "chunk_duration_s",
            ),
            (
                Config {
                    chunk_duration_s: f64::NAN,
                    ..Config::default()
                },
                "chunk_duration_s",
            ),
            (
                Config {
                    chunk_size_bytes: 10,
                    ..Config::default()
                },
                "chunk_size_bytes",
            ),
            (
                Config {
                    compression_level: -1,
                    ..Config::default()
                },
                "compression_level",
            ),
        ] {
            let err = cfg.validate().unwrap_err();
            assert!(err.to_string().contains(key), "{err}");
        }
    }

    #[test]
    fn command_line_overrides_only_what_was_given() {
        let cli = Cli::parse_from([
            "x",
            "-o",
            "a.mcap",
            "--chunk-duration",
            "0.5",
            "--no-overwrite",
        ]);
        let mut c = Config::default();
        cli.args.apply(&mut c);
        assert_eq!(c.output, PathBuf::from("a.mcap"));
        assert_eq!(c.chunk_duration_s, 0.5);
        assert!(!c.overwrite);
        assert_eq!(c.chunk_size_bytes, Config::default().chunk_size_bytes);
    }
}
