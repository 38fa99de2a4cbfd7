//! Sources: where samples come from. A source only produces samples (copper's source role); the
//! service assigns `seq`, stamps `t_host_ns`, paces and publishes, so the fuser cannot tell
//! sources apart.

use crate::replay::ReplayError;
use mavlink_wire::url::{LinkUrl, UrlError};
use shared::{Health, ImuSample};
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use synthetic::{Generator, GeneratorError, SyntheticConfig};

/// How the service should time a source's samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Publish each sample when the host clock has advanced as far as its device time
    /// divided by `speed` (1 = real time).
    DeviceTime {
        /// How many times faster than real time.
        speed: f64,
    },
    /// Publish as fast as the source yields.
    AsFastAsPossible,
    /// The source paces itself (a device): publish each sample the moment it arrives.
    Live,
}

/// What a source yields when asked for its next sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next {
    /// A sample; `lost_before` counts the samples the source knows it missed just before this
    /// one (a device's packet-counter jump, a reconnect, a gap in a recording), so that the
    /// service makes `seq` jump by as much and the gap shows downstream.
    Sample {
        /// The sample (`seq` and `t_host_ns` are the service's to set).
        sample: ImuSample,
        /// Samples missed just before it.
        lost_before: u64,
    },
    /// Nothing yet (a read timed out): the service checks for signals and health, then asks
    /// again. A source must return this at least every 100 ms while it waits.
    Pending,
    /// No more samples.
    End,
}

impl Next {
    /// A sample with nothing lost before it.
    pub fn sample(sample: ImuSample) -> Self {
        Self::Sample {
            sample,
            lost_before: 0,
        }
    }
}

/// Which source to read: `[reader] source = "…"` or `--source …`.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum SourceKind {
    /// `synthetic`: the synthetic IMU (`[reader.synthetic]`).
    #[default]
    Synthetic,
    /// `mti`: an Xsens MTi on a serial port (`[reader.mti]`).
    Mti,
    /// `replay:FILE.mcap` (or `replay` with `[reader.replay] path`): a recording's samples.
    Replay(Option<PathBuf>),
    /// `mavlink:URL` (or `mavlink` with `[reader.mavlink] url`): a flight controller's IMU over
    /// MAVLink, e.g. `mavlink:udpin:0.0.0.0:14550`.
    Mavlink(Option<LinkUrl>),
}

/// The names `--source` accepts, for error messages and `--help`.
pub const SOURCE_NAMES: &str = "synthetic, mti, replay:FILE.mcap, mavlink:URL";

/// A `--source` value that names no source.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UnknownSource {
    /// No source of that name.
    #[error("unknown source {0:?}: expected one of {SOURCE_NAMES}")]
    Name(String),
    /// `mavlink:` with a URL that does not parse.
    #[error(transparent)]
    MavlinkUrl(#[from] UrlError),
}

impl FromStr for SourceKind {
    type Err = UnknownSource;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "synthetic" => Ok(Self::Synthetic),
            "mti" => Ok(Self::Mti),
            "replay" => Ok(Self::Replay(None)),
            "mavlink" => Ok(Self::Mavlink(None)),
            _ => {
                if let Some(url) = s.strip_prefix("mavlink:") {
                    return Ok(Self::Mavlink(Some(url.parse()?)));
                }
                match s.strip_prefix("replay:") {
                    Some(path) if !path.is_empty() => Ok(Self::Replay(Some(PathBuf::from(path)))),
                    _ => Err(UnknownSource::Name(s.to_owned())),
                }
            }
        }
    }
}

impl fmt::Display for SourceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Synthetic => f.write_str("synthetic"),
            Self::Mti => f.write_str("mti"),
            Self::Replay(None) => f.write_str("replay"),
            Self::Replay(Some(path)) => write!(f, "replay:{}", path.display()),
            Self::Mavlink(None) => f.write_str("mavlink"),
            Self::Mavlink(Some(url)) => write!(f, "mavlink:{url}"),
        }
    }
}

impl TryFrom<String> for SourceKind {
    type Error = UnknownSource;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<SourceKind> for String {
    fn from(kind: SourceKind) -> Self {
        kind.to_string()
    }
}

/// Errors of sources.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The synthetic source's configuration is out of range.
    #[error(transparent)]
    Synthetic(#[from] GeneratorError),
    /// The MTi could not be opened or configured.
    #[error(transparent)]
    Mti(#[from] crate::mti::MtiError),
    /// The recording to replay cannot be used.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The MAVLink link cannot be used.
    #[error(transparent)]
    Mavlink(#[from] crate::mavlink::MavlinkError),
}

/// One source of samples.
pub trait Source {
    /// The next sample, [`Next::Pending`] while none has arrived, or [`Next::End`].
    fn next_sample(&mut self) -> Result<Next, SourceError>;
    /// How to time the samples.
    fn pacing(&self) -> Pacing;
    /// What the session metadata should say about this source, as (key, value) pairs.
    fn describe(&self) -> Vec<(String, String)>;
    /// Whether the sample returned last starts a new session of the device (an autopilot that
    /// rebooted): the service then numbers samples from 0 again and publishes a new session
    /// record, as a restarted reader does, so that the fuser starts over. Asked once per sample.
    fn take_new_session(&mut self) -> bool {
        false
    }
    /// Adds the source's own counters (frames, checksum errors, resyncs, reconnects) to the
    /// reader's health report. Sources without any keep the default.
    fn report_health(&self, _health: &mut Health) {}
    /// Which session of the device the samples come from: it changes when the device may have
    /// started its clock anew (a reconnect), so the clock sync starts over. Default: one session.
    fn session(&self) -> u64 {
        0
    }
}

/// The synthetic IMU as a [`Source`].
pub struct SyntheticSource {
    generator: Generator,
    cfg: SyntheticConfig,
}

impl SyntheticSource {
    /// Builds the generator from its configuration.
    pub fn new(cfg: &SyntheticConfig) -> Result<Self, SourceError> {
        Ok(Self {
            generator: Generator::new(cfg)?,
            cfg: cfg.clone(),
        })
    }
}

impl Source for SyntheticSource {
    fn next_sample(&mut self) -> Result<Next, SourceError> {
        Ok(self.generator.next().map_or(Next::End, Next::sample))
    }

    fn pacing(&self) -> Pacing {
        if self.cfg.realtime {
            Pacing::DeviceTime { speed: 1.0 }
        } else {
            Pacing::AsFastAsPossible
        }
    }

    fn describe(&self) -> Vec<(String, String)> {
        describe_synthetic(&self.generator, &self.cfg)
    }
}

/// What the session metadata says about a synthetic run: the profile, seed, rate, duration
/// and every motion and noise value.
pub fn describe_synthetic(generator: &Generator, cfg: &SyntheticConfig) -> Vec<(String, String)> {
    let mut out = vec![
        ("source".to_owned(), "synthetic".to_owned()),
        ("profile".to_owned(), cfg.profile.name().to_owned()),
        ("seed".to_owned(), cfg.seed.to_string()),
        ("rate_hz".to_owned(), generator.rate_hz().to_string()),
        ("duration_s".to_owned(), cfg.duration_s.to_string()),
        ("realtime".to_owned(), cfg.realtime.to_string()),
    ];
    let spec = match generator {
        Generator::Scenario(g) => {
            let spec = g.spec();
            out.push(("description".to_owned(), spec.description.clone()));
            out.push(("mag".to_owned(), spec.mag.is_some().to_string()));
            // The whole scenario, so the recording says exactly how it was made.
            let json =
                serde_json::to_string(spec).unwrap_or_else(|e| format!("(not serialisable: {e})"));
            out.push(("scenario".to_owned(), json));
            return out;
        }
        Generator::Euler(g) => g.spec(),
    };
    out.extend([
        (
            "acc_noise_std_mps2".to_owned(),
            format!("{:e}", spec.acc_noise_std_mps2),
        ),
        (
            "gyro_noise_std_radps".to_owned(),
            format!("{:e}", spec.gyro_noise_std_radps),
        ),
        (
            "gyro_bias_radps".to_owned(),
            format!("{:?}", spec.gyro_bias_radps),
        ),
        (
            "vibration_amplitude_mps2".to_owned(),
            spec.vibration_amplitude_mps2.to_string(),
        ),
        (
            "vibration_frequency_hz".to_owned(),
            spec.vibration_frequency_hz.to_string(),
        ),
        ("gravity_mps2".to_owned(), spec.gravity_mps2.to_string()),
    ]);
    for (i, s) in spec.motion.iter().enumerate() {
        out.push((
            format!("motion.{i}"),
            format!(
                "{:?} {} deg {} Hz phase {} deg",
                s.axis, s.amplitude_deg, s.frequency_hz, s.phase_deg
            ),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_names_round_trip_through_text() {
        for kind in [
            SourceKind::Synthetic,
            SourceKind::Mti,
            SourceKind::Replay(None),
            SourceKind::Replay(Some("a b/c:d.mcap".into())),
            SourceKind::Mavlink(None),
            SourceKind::Mavlink(Some("udpin:0.0.0.0:14550".parse().unwrap())),
            SourceKind::Mavlink(Some("serial:/dev/ttyAMA0:921600".parse().unwrap())),
        ] {
            assert_eq!(kind.to_string().parse::<SourceKind>(), Ok(kind));
        }
    }

    #[test]
    fn an_unknown_source_lists_the_known_ones() {
        for bad in ["serial", "replay:", "Synthetic"] {
            let err = bad.parse::<SourceKind>().unwrap_err();
            assert!(err.to_string().contains(SOURCE_NAMES), "{err}");
        }
    }

    #[test]
    fn a_mavlink_source_with_a_bad_url_says_what_a_url_looks_like() {
        let err = "mavlink:udpin:0.0.0.0".parse::<SourceKind>().unwrap_err();
        assert!(err.to_string().contains("udpin:HOST:PORT"), "{err}");
    }
}
