//! `attitude synth`: synthetic data sets written to files, without IPC.
//!
//! `--set hard --out-dir DIR` writes every scenario of the hard set at 100, 400 and 1000 Hz as
//! `DIR/{profile}_{rate}hz.csv` plus `DIR/manifest.json`; `--profile NAME` writes one
//! scenario (at its own rate, or each `--rate`); `-o FILE.csv|FILE.mcap` writes one file.
//!
//! The CSV has the columns the offline tools read (`seq t_ns t_s gyr_* acc_* [mag_*] q_*`,
//! numbers in shortest round-trip form) and the truth they ignore: `true_bias_x/y/z` (the
//! gyro bias in the sample, rad/s) and `true_acc_bias_x/y/z` (m/s²).

use super::fuse::offline_options;
use super::Format;
use anyhow::{bail, Context, Result};
use imu_reader::source::describe_synthetic;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use synthetic::{Generator, Profile, SyntheticConfig, TruthSample};

/// The rates a set is written at, Hz.
pub const SET_RATES_HZ: [f64; 3] = [100.0, 400.0, 1000.0];

/// Named sets of profiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Set {
    /// Flips, yaw spins, tumbling, rotor vibration, dash, banked turns, impacts, bias drift,
    /// two magnetometer scenarios (one with disturbances), vibration from the first sample, a
    /// 10-minute vibrating hover with a drifting bias, and long banked turns.
    Hard,
}

impl Set {
    fn name(self) -> &'static str {
        match self {
            Set::Hard => "hard",
        }
    }

    fn profiles(self) -> &'static [Profile] {
        match self {
            Set::Hard => &Profile::HARD_SET,
        }
    }
}

/// Noise overrides for the scenario profiles (the static recording's densities, say).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct NoiseArgs {
    /// Gyro white noise density (angle random walk), rad/s/√Hz.
    #[arg(long, value_name = "RAD/S/√HZ", help_heading = "Noise")]
    pub gyro_noise_density: Option<f64>,
    /// Gyro bias instability, rad/s (Allan deviation floor 0.664× this).
    #[arg(long, value_name = "RAD/S", help_heading = "Noise")]
    pub gyro_bias_instability: Option<f64>,
    /// Gyro rate random walk, rad/s/√s.
    #[arg(long, value_name = "RAD/S/√S", help_heading = "Noise")]
    pub gyro_random_walk: Option<f64>,
    /// Accelerometer white noise density (velocity random walk), m/s²/√Hz.
    #[arg(long, value_name = "M/S²/√HZ", help_heading = "Noise")]
    pub acc_noise_density: Option<f64>,
    /// Accelerometer bias instability, m/s².
    #[arg(long, value_name = "M/S²", help_heading = "Noise")]
    pub acc_bias_instability: Option<f64>,
    /// Accelerometer bias random walk, m/s²/√s.
    #[arg(long, value_name = "M/S²/√S", help_heading = "Noise")]
    pub acc_random_walk: Option<f64>,
}

impl NoiseArgs {
    fn is_empty(&self) -> bool {
        [
            self.gyro_noise_density,
            self.gyro_bias_instability,
            self.gyro_random_walk,
            self.acc_noise_density,
            self.acc_bias_instability,
            self.acc_random_walk,
        ]
        .iter()
        .all(Option::is_none)
    }
}

/// What `attitude synth` was asked.
#[derive(Debug, Clone)]
pub struct Request {
    /// A whole set, or
    pub set: Option<Set>,
    /// one profile.
    pub profile: Option<Profile>,
    /// Rates, Hz (empty: the set's three, or the profile's own).
    pub rates_hz: Vec<f64>,
    /// Seed.
    pub seed: Option<u64>,
    /// Length, s (default: each scenario's own).
    pub duration_s: Option<f64>,
    /// Directory to write into, or
    pub out_dir: Option<PathBuf>,
    /// one file (.csv or .mcap).
    pub output: Option<PathBuf>,
    /// Noise overrides.
    pub noise: NoiseArgs,
}

/// One file of a written set, as the manifest lists it.
#[derive(Debug, Clone, Serialize)]
pub struct ManifestFile {
    /// File name, relative to the manifest.
    pub file: String,
    /// The profile (scenario) name.
    pub scenario: String,
    /// What it exercises.
    pub description: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Seed.
    pub seed: u64,
    /// Length, s.
    pub duration_s: f64,
    /// Number of samples.
    pub samples: u64,
    /// Whether the samples carry a magnetic field (`mag_*` columns).
    pub mag: bool,
}

/// `manifest.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    /// The set's name, or `null` for a single profile.
    pub set: Option<String>,
    /// Seed of every file.
    pub seed: u64,
    /// The tool and version that wrote it.
    pub generator: String,
    /// The columns of every file, in order (`mag_*` only where `mag` is true).
    pub columns: Vec<String>,
    /// The files.
    pub files: Vec<ManifestFile>,
}

/// Runs `attitude synth`; `base` is `[reader.synthetic]` of the configuration file.
pub fn run(req: &Request, base: &SyntheticConfig) -> Result<()> {
    let profiles: Vec<Profile> = match (req.set, req.profile) {
        (Some(set), None) => set.profiles().to_vec(),
        (None, Some(p)) => vec![p],
        (None, None) => bail!("say what to write: --set hard, or --profile NAME"),
        (Some(_), Some(_)) => bail!("give --set or --profile, not both"),
    };
    for r in &req.rates_hz {
        if !(r.is_finite() && *r > 0.0 && *r <= synthetic::MAX_RATE_HZ) {
            bail!("--rate {r} is out of range: 0 < rate ≤ 2000 Hz");
        }
    }
    let rates: Vec<Option<f64>> = match (req.rates_hz.is_empty(), req.set.is_some()) {
        (false, _) => req.rates_hz.iter().copied().map(Some).collect(),
        (true, true) => SET_RATES_HZ.iter().copied().map(Some).collect(),
        (true, false) => vec![None],
    };
    let jobs: Vec<Job> = profiles
        .iter()
        .flat_map(|&p| rates.iter().map(move |&r| (p, r)))
        .map(|(p, r)| {
            Ok(Job {
                name: p.name(),
                cfg: config_for(base, req, p, r)?,
            })
        })
        .collect::<Result<_>>()?;
    match (&req.out_dir, &req.output) {
        (Some(dir), None) => write_dir(dir, &jobs, req),
        (None, Some(file)) => {
            let [Job { cfg, .. }] = jobs.as_slice() else {
                bail!(
                    "-o writes one file: give one --profile and at most one --rate \
                     (or --out-dir for several)"
                );
            };
            let (n, _) = write_file(file, cfg)?;
            println!(
                "wrote {} ({} samples, {} at {} Hz, seed {})",
                file.display(),
                n,
                jobs[0].name,
                Generator::new(cfg)?.rate_hz(),
                cfg.seed
            );
            Ok(())
        }
        (None, None) => bail!("say where to write: --out-dir DIR, or -o FILE.csv|FILE.mcap"),
        (Some(_), Some(_)) => bail!("give --out-dir or -o, not both"),
    }
}

/// The configuration of one file: the base, the profile, the rate, the seed, the length (the
/// scenario's own unless given) and the noise overrides.
fn config_for(
    base: &SyntheticConfig,
    req: &Request,
    profile: Profile,
    rate: Option<f64>,
) -> Result<SyntheticConfig> {
    let mut cfg = SyntheticConfig {
        profile,
        realtime: false,
        ..base.clone()
    };
    if let Some(seed) = req.seed {
        cfg.seed = seed;
    }
    if rate.is_some() {
        cfg.rate_hz = rate;
    }
    if !req.noise.is_empty() {
        if !profile.is_scenario() {
            bail!(
                "the noise options apply to the scenario profiles, not to {} (set its noise \
                 in [reader.synthetic.custom])",
                profile.name()
            );
        }
        // The overrides go into a `scenario` profile built from the named one.
        let mut spec = profile
            .scenario(&base.scenario)
            .context("a scenario profile has a scenario")?;
        let n = &req.noise;
        let set = |target: &mut f64, v: Option<f64>| {
            if let Some(v) = v {
                *target = v;
            }
        };
        set(&mut spec.gyro.noise_density, n.gyro_noise_density);
        set(&mut spec.gyro.bias_instability, n.gyro_bias_instability);
        set(&mut spec.gyro.random_walk, n.gyro_random_walk);
        set(&mut spec.acc.noise_density, n.acc_noise_density);
        set(&mut spec.acc.bias_instability, n.acc_bias_instability);
        set(&mut spec.acc.random_walk, n.acc_random_walk);
        cfg.scenario = spec;
        cfg.profile = Profile::Scenario;
    }
    // A named scenario runs for its own length; the configured `scenario` for the
    // configuration's `duration_s`, as it does live.
    let natural = cfg
        .scenario_spec()
        .filter(|_| profile != Profile::Scenario)
        .map(|s| s.duration_s);
    cfg.duration_s = req.duration_s.or(natural).unwrap_or(base.duration_s);
    // Check it now, so a bad value fails before any file is written.
    Generator::new(&cfg)?;
    if !req.noise.is_empty() {
        cfg.scenario.description = format!(
            "{} (noise overridden on the command line)",
            cfg.scenario.description
        );
    }
    Ok(cfg)
}

/// One file to write: the profile's name (kept when noise overrides made it a `scenario`
/// profile) and its configuration.
struct Job {
    name: &'static str,
    cfg: SyntheticConfig,
}

fn file_name(profile: &str, rate_hz: f64) -> String {
    format!("{profile}_{rate_hz}hz.csv")
}

fn write_dir(dir: &Path, jobs: &[Job], req: &Request) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = Vec::with_capacity(jobs.len());
    for Job { name, cfg } in jobs {
        let generator = Generator::new(cfg)?;
        let rate_hz = generator.rate_hz();
        let file = file_name(name, rate_hz);
        let (samples, mag) = write_file(&dir.join(&file), cfg)?;
        let description = match &generator {
            Generator::Scenario(g) => g.spec().description.clone(),
            Generator::Euler(_) => format!("the Euler-angle generator's {name} profile"),
        };
        println!("wrote {} ({samples} samples)", dir.join(&file).display());
        files.push(ManifestFile {
            file,
            scenario: (*name).to_owned(),
            description,
            rate_hz,
            seed: cfg.seed,
            duration_s: cfg.duration_s,
            samples,
            mag,
        });
    }
    let manifest = Manifest {
        set: req.set.map(|s| s.name().to_owned()),
        seed: jobs.first().map_or(0, |j| j.cfg.seed),
        generator: format!("attitude synth {}", env!("CARGO_PKG_VERSION")),
        columns: header(true).into_iter().map(str::to_owned).collect(),
        files,
    };
    let path = dir.join("manifest.json");
    let json = serde_json::to_string_pretty(&manifest)?;
    std::fs::write(&path, json + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The CSV header, with or without the magnetometer columns.
fn header(mag: bool) -> Vec<&'static str> {
    let mut h = vec![
        "seq", "t_ns", "t_s", "gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z",
    ];
    if mag {
        h.extend(["mag_x", "mag_y", "mag_z"]);
    }
    h.extend([
        "q_w",
        "q_x",
        "q_y",
        "q_z",
        "true_bias_x",
        "true_bias_y",
        "true_bias_z",
        "true_acc_bias_x",
        "true_acc_bias_y",
        "true_acc_bias_z",
    ]);
    h
}

/// Writes one file (CSV or MCAP by extension); returns the sample count and whether the
/// samples carry a field.
fn write_file(path: &Path, cfg: &SyntheticConfig) -> Result<(u64, bool)> {
    let mut generator = Generator::new(cfg)?;
    let mag = generator.has_mag();
    match Format::of(path)? {
        Format::Csv => {
            let n = write_csv(path, &mut generator, mag)
                .with_context(|| format!("cannot write {}", path.display()))?;
            Ok((n, mag))
        }
        Format::Mcap => {
            let reader_meta: BTreeMap<String, String> =
                describe_synthetic(&generator, cfg).into_iter().collect();
            let session: BTreeMap<String, String> = [
                ("tool", "attitude synth".to_owned()),
                ("version", env!("CARGO_PKG_VERSION").to_owned()),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .collect();
            // Streamed: one sample at a time into the writer, so any length fits in memory.
            let mut write = || -> Result<u64, recording::WriteError> {
                let mut w =
                    recording::offline_writer::OfflineWriter::create(path, &offline_options())?;
                w.write_metadata("session", &session)?;
                w.write_metadata("imu-reader", &reader_meta)?;
                let mut n = 0;
                for s in generator.by_ref() {
                    w.write_imu(&s, s.t_device_ns)?;
                    n += 1;
                }
                w.finish()?;
                Ok(n)
            };
            let n = write().with_context(|| format!("cannot write {}", path.display()))?;
            Ok((n, mag))
        }
    }
}

fn write_csv(path: &Path, generator: &mut Generator, mag: bool) -> Result<u64> {
    let file = std::fs::File::create(path)?;
    let mut w =
        csv::WriterBuilder::new().from_writer(std::io::BufWriter::with_capacity(1 << 20, file));
    w.write_record(header(mag))?;
    let mut float = ryu::Buffer::new();
    let mut int = itoa::Buffer::new();
    let mut n = 0;
    while let Some(TruthSample {
        sample: s,
        gyro_bias_radps,
        acc_bias_mps2,
    }) = generator.next_truth()
    {
        w.write_field(int.format(s.seq))?;
        w.write_field(int.format(s.t_device_ns))?;
        let mut floats = vec![s.t_device_ns as f64 * 1e-9];
        floats.extend(s.gyro_radps);
        floats.extend(s.acc_mps2);
        if mag {
            floats.extend(s.mag_au);
        }
        floats.extend(s.reference_q);
        floats.extend(gyro_bias_radps);
        floats.extend(acc_bias_mps2);
        for v in floats {
            w.write_field(float.format(v))?;
        }
        w.write_record(None::<&[u8]>)?;
        n += 1;
    }
    let mut inner = w.into_inner().map_err(|e| e.into_error())?;
    inner.flush()?;
    Ok(n)
}
