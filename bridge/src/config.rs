//! The `[bridge]` section of the pipeline's TOML file (and the `[pipeline]` section it shares
//! with every process). The other sections (`[reader]`, `[fuser]`, `[logger]`) belong to the
//! `attitude` binary and are ignored here, so `run` can hand the bridge the same file.
//!
//! ```
//! use attitude_bridge::config::{BridgeFile, Rate};
//! let file = BridgeFile::parse(r#"
//! [pipeline]
//! prefix = "quad"
//! [reader]
//! source = "synthetic"
//! [bridge]
//! vehicle = "quad1"
//! [bridge.zenoh]
//! mode = "client"
//! connect = ["tcp/192.168.10.1:7447"]
//! [bridge.zenoh.rates]
//! attitude = "full"
//! "#).unwrap();
//! assert_eq!(file.bridge.vehicle_name(&file.pipeline), "quad1");
//! assert_eq!(file.bridge.zenoh.rates.attitude, Rate::Full);
//! assert_eq!(file.bridge.zenoh.rates.imu, Rate::Hz(10.0));
//! ```

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use shared::config::ConfigError;
use shared::CommonConfig;
use std::path::{Path, PathBuf};

/// Longest vehicle name: it is one chunk of every key expression.
pub const MAX_VEHICLE_LEN: usize = 64;

/// What this binary reads of the configuration file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BridgeFile {
    /// `[pipeline]`: prefix and flow, as every process of the pipeline reads them.
    pub pipeline: CommonConfig,
    /// `[bridge]`.
    pub bridge: BridgeConfig,
    /// Whether the file had a `[bridge]` section at all.
    pub has_bridge_section: bool,
}

impl BridgeFile {
    /// Reads `path` (defaults when `None`); `-` reads standard input (how `run` and `launch`
    /// hand over the configuration).
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text = shared::config::read_config_text(path)?;
        Self::parse(&text).map_err(|message| ConfigError::Parse {
            path: path.to_owned(),
            message,
        })
    }

    /// Parses the text of a whole configuration file, keeping `[pipeline]` and `[bridge]`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let pipeline = match table.remove("pipeline") {
            Some(v) => v
                .try_into()
                .map_err(|e: toml::de::Error| format!("[pipeline]: {e}"))?,
            None => CommonConfig::default(),
        };
        let (bridge, has_bridge_section) = match table.remove("bridge") {
            Some(v) => (
                v.try_into()
                    .map_err(|e: toml::de::Error| format!("[bridge]: {e}"))?,
                true,
            ),
            None => (BridgeConfig::default(), false),
        };
        Ok(Self {
            pipeline,
            bridge,
            has_bridge_section,
        })
    }

    /// Every value checked, as the bridge would refuse it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.pipeline.validate()?;
        self.bridge.validate(&self.pipeline)
    }
}

/// `[bridge]`: the fourth service, from the pipeline's iceoryx2 topics to Foxglove and Zenoh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// The vehicle's name: the `<vehicle>` of the key expressions `attitude/<vehicle>/<topic>`.
    /// 1–64 characters of A–Z a–z 0–9 _ -. Default: the pipeline prefix.
    pub vehicle: Option<String>,
    /// Messages the bridge holds between the shared memory and the network; when the network
    /// side falls behind, the oldest are dropped and counted. Default 8192, range 16–1 000 000.
    pub queue_size: usize,
    /// How much less the scheduler favours the bridge than a normal process: its nice value,
    /// 0–19. The bridge is best effort and the fuser is not: on a busy 2-core computer a bridge
    /// at the fuser's priority raised the fuser's latency p99 by half (BENCHMARKS.md, "The
    /// bridge"). Default 10; 0 leaves it as started.
    pub nice: i32,
    /// Foxglove live (WebSocket server).
    pub foxglove: FoxgloveConfig,
    /// Zenoh.
    pub zenoh: ZenohConfig,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            vehicle: None,
            queue_size: 8192,
            nice: 10,
            foxglove: FoxgloveConfig::default(),
            zenoh: ZenohConfig::default(),
        }
    }
}

impl BridgeConfig {
    /// The vehicle name: `vehicle`, else the pipeline prefix.
    pub fn vehicle_name(&self, pipeline: &CommonConfig) -> String {
        self.vehicle
            .clone()
            .unwrap_or_else(|| pipeline.prefix.clone())
    }

    /// Every value checked.
    pub fn validate(&self, pipeline: &CommonConfig) -> Result<(), ConfigError> {
        validate_vehicle(&self.vehicle_name(pipeline))?;
        if !(16..=1_000_000).contains(&self.queue_size) {
            return Err(ConfigError::OutOfRange {
                key: "bridge.queue_size",
                value: self.queue_size.to_string(),
                expected: "16–1000000 messages",
            });
        }
        if !(0..=19).contains(&self.nice) {
            return Err(ConfigError::OutOfRange {
                key: "bridge.nice",
                value: self.nice.to_string(),
                expected: "0–19 (0: as started)",
            });
        }
        self.foxglove.validate()?;
        self.zenoh.validate()
    }
}

/// A vehicle name must be one plain chunk of a key expression.
pub fn validate_vehicle(name: &str) -> Result<(), ConfigError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_VEHICLE_LEN
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key: "bridge.vehicle",
            value: format!("{name:?}"),
            expected: "1–64 characters of A–Z a–z 0–9 _ -",
        })
    }
}

/// `[bridge.foxglove]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FoxgloveConfig {
    /// Serve Foxglove's WebSocket protocol. Default true.
    pub enabled: bool,
    /// Address and port to listen on. Default `127.0.0.1:8765` (this machine only); use
    /// `0.0.0.0:8765` to let a laptop on the network connect.
    pub listen: String,
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            listen: "127.0.0.1:8765".to_owned(),
        }
    }
}

impl FoxgloveConfig {
    /// Host and port of `listen`.
    pub fn host_port(&self) -> Result<(String, u16), ConfigError> {
        let bad = || ConfigError::OutOfRange {
            key: "bridge.foxglove.listen",
            value: format!("{:?}", self.listen),
            expected: "HOST:PORT, e.g. 127.0.0.1:8765 or 0.0.0.0:8765",
        };
        let (host, port) = self.listen.rsplit_once(':').ok_or_else(bad)?;
        let port: u16 = port.parse().map_err(|_| bad())?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(bad());
        }
        Ok((host.to_owned(), port))
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if self.enabled {
            self.host_port()?;
        }
        Ok(())
    }
}

/// Zenoh's two modes for an end point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ZenohMode {
    /// Talks to other peers directly (and to a router when given one).
    Peer,
    /// Talks only through the one router (or peer) it connects to.
    Client,
}

impl ZenohMode {
    /// The name Zenoh's configuration uses.
    pub fn name(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

/// `[bridge.zenoh]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// Publish over Zenoh. Default true.
    pub enabled: bool,
    /// `peer` (default) or `client`.
    pub mode: Option<ZenohMode>,
    /// Endpoints to connect to, e.g. `["tcp/192.168.10.1:7447"]` (a router on the ground
    /// station) or `["tls/ground:7447"]`. Reconnected by themselves when the link fails.
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `["tcp/0.0.0.0:7447"]` so the ground station connects to
    /// the vehicle. Default: Zenoh's (a peer listens on a random TCP port).
    pub listen: Vec<String>,
    /// Find peers and routers by UDP multicast. Default false (endpoints are explicit), or,
    /// with a `config_file`, what the file says (Zenoh's default: on).
    pub multicast_scouting: Option<bool>,
    /// A full Zenoh configuration file (JSON5), for what the keys here do not cover: TLS
    /// certificates, access control, interfaces. The keys here override it where set.
    pub config_file: Option<PathBuf>,
    /// Per-topic rate limits for a radio link.
    pub rates: Rates,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            mode: None,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: None,
            config_file: None,
            rates: Rates::default(),
        }
    }
}

impl ZenohConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        for (key, endpoints) in [
            ("bridge.zenoh.connect", &self.connect),
            ("bridge.zenoh.listen", &self.listen),
        ] {
            for e in endpoints {
                if !e.contains('/') {
                    return Err(ConfigError::OutOfRange {
                        key,
                        value: format!("{e:?}"),
                        expected: "a Zenoh endpoint PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447",
                    });
                }
            }
        }
        self.rates.validate()
    }
}

/// `[bridge.zenoh.rates]`: how often each topic group goes out over Zenoh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    /// `/attitude`, `/attitude/pose`, `/attitude/detail` (one attitude on all three). Default 50 Hz.
    pub attitude: Rate,
    /// `/imu/data`, `/imu/sample`, `/imu/reference`, `/imu/mag` (one sample on all). Default 10 Hz.
    pub imu: Rate,
    /// `/diagnostics`, per process. Default 1 Hz.
    pub diagnostics: Rate,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            attitude: Rate::Hz(50.0),
            imu: Rate::Hz(10.0),
            diagnostics: Rate::Hz(1.0),
        }
    }
}

impl Rates {
    /// Every topic at `rate`.
    pub fn all(rate: Rate) -> Self {
        Self {
            attitude: rate,
            imu: rate,
            diagnostics: rate,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        for (key, rate) in [
            ("bridge.zenoh.rates.attitude", self.attitude),
            ("bridge.zenoh.rates.imu", self.imu),
            ("bridge.zenoh.rates.diagnostics", self.diagnostics),
        ] {
            if let Rate::Hz(hz) = rate {
                if !(hz.is_finite() && (0.01..=10_000.0).contains(&hz)) {
                    return Err(ConfigError::OutOfRange {
                        key,
                        value: hz.to_string(),
                        expected: "0.01–10000 Hz, or \"full\" (every sample)",
                    });
                }
            }
        }
        Ok(())
    }
}

/// A rate limit: every sample, or at most so many per second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Every sample (`"full"`).
    Full,
    /// At most this many per second (by the samples' own time, so exactly this many at a
    /// steady input rate above it).
    Hz(f64),
}

impl Rate {
    /// The minimum spacing of two sent messages, ns (`None` = every sample).
    pub fn period_ns(self) -> Option<u64> {
        match self {
            Rate::Full => None,
            Rate::Hz(hz) => Some((1e9 / hz).round() as u64),
        }
    }
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rate::Full => f.write_str("full"),
            Rate::Hz(hz) => write!(f, "{hz} Hz"),
        }
    }
}

impl std::str::FromStr for Rate {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("full") {
            return Ok(Rate::Full);
        }
        let number = s
            .trim()
            .trim_end_matches("Hz")
            .trim_end_matches("hz")
            .trim();
        number
            .parse::<f64>()
            .map(Rate::Hz)
            .map_err(|_| format!("{s:?} is not a rate: give Hz (e.g. 50) or \"full\""))
    }
}

impl Serialize for Rate {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Rate::Full => s.serialize_str("full"),
            Rate::Hz(hz) => s.serialize_f64(*hz),
        }
    }
}

impl<'de> Deserialize<'de> for Rate {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Repr {
            Hz(f64),
            Word(String),
        }
        match Repr::deserialize(d)? {
            Repr::Hz(hz) => Ok(Rate::Hz(hz)),
            Repr::Word(w) if w == "full" => Ok(Rate::Full),
            Repr::Word(w) => Err(serde::de::Error::custom(format!(
                "{w:?} is not a rate: give a number of Hz or \"full\""
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_without_a_bridge_section_gives_the_defaults_and_says_so() {
        let f =
            BridgeFile::parse("[pipeline]\nprefix = \"q\"\n[logger]\noutput = \"x.mcap\"").unwrap();
        assert!(!f.has_bridge_section);
        assert_eq!(f.bridge, BridgeConfig::default());
        assert_eq!(f.bridge.vehicle_name(&f.pipeline), "q");
    }

    #[test]
    fn a_misspelt_bridge_key_is_named_in_the_error() {
        let err = BridgeFile::parse("[bridge.zenoh]\nconect = []").unwrap_err();
        assert!(err.contains("conect"), "{err}");
    }

    #[test]
    fn rates_read_as_numbers_or_full_and_nothing_else() {
        let f = BridgeFile::parse(
            "[bridge.zenoh.rates]\nattitude = 100\nimu = \"full\"\ndiagnostics = 0.5",
        )
        .unwrap();
        let r = f.bridge.zenoh.rates;
        assert_eq!(
            (r.attitude, r.imu, r.diagnostics),
            (Rate::Hz(100.0), Rate::Full, Rate::Hz(0.5))
        );
        assert!(BridgeFile::parse("[bridge.zenoh.rates]\nimu = \"fast\"").is_err());
        assert_eq!("full".parse::<Rate>(), Ok(Rate::Full));
        assert_eq!("50 Hz".parse::<Rate>(), Ok(Rate::Hz(50.0)));
    }

    #[test]
    fn out_of_range_values_are_refused_naming_the_key() {
        let bad = [
            ("[bridge]\nvehicle = \"a/b\"", "bridge.vehicle"),
            ("[bridge]\nqueue_size = 1", "bridge.queue_size"),
            (
                "[bridge.foxglove]\nlisten = \"8765\"",
                "bridge.foxglove.listen",
            ),
            (
                "[bridge.zenoh]\nconnect = [\"127.0.0.1:7447\"]",
                "bridge.zenoh.connect",
            ),
            (
                "[bridge.zenoh.rates]\nattitude = 0",
                "bridge.zenoh.rates.attitude",
            ),
        ];
        for (text, key) in bad {
            let err = BridgeFile::parse(text).unwrap().validate().unwrap_err();
            assert!(err.to_string().contains(key), "{text}: {err}");
        }
        BridgeFile::default().validate().unwrap();
    }

    #[test]
    fn a_serialised_bridge_section_reads_back_equal() {
        let mut cfg = BridgeConfig::default();
        cfg.zenoh.rates.imu = Rate::Full;
        cfg.vehicle = Some("v1".into());
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(toml::from_str::<BridgeConfig>(&text).unwrap(), cfg);
    }

    #[test]
    fn foxglove_listen_splits_into_host_and_port() {
        let f = FoxgloveConfig {
            enabled: true,
            listen: "0.0.0.0:9000".into(),
        };
        assert_eq!(f.host_port().unwrap(), ("0.0.0.0".to_owned(), 9000));
        let f = FoxgloveConfig {
            enabled: true,
            listen: "[::1]:9000".into(),
        };
        assert_eq!(f.host_port().unwrap(), ("::1".to_owned(), 9000));
    }
}
