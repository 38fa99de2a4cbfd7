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
    /// The MAVLink output (`attitude mavlink`; `attitude run` starts it when `url` is set).
    pub mavlink: attitude_mavlink::service::Config,
}

impl FileConfig {
    /// Reads `path` (defaults when `None`).
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        load_toml(path)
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
        assert_eq!(cfg.fuser.paper.acc_noise_var, 0.01);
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
}
