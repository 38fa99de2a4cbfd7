//! `mti-emulator`: an emulated Xsens MTi on a pseudo-terminal, for trying the reader by hand.
//!
//! ```text
//! $ mti-emulator --format fp1632
//! /tmp/mti-emulator-4242-0/ttyMTi0
//! $ attitude imu-reader --source mti --port /tmp/mti-emulator-4242-0/ttyMTi0
//! ```
//!
//! It prints the port path (a symlink that survives hang-ups) and then reads fault commands
//! from standard input, one per line: `garbage N`, `bad N` (bad checksums), `truncate`,
//! `hangup MS`, `status`, `quit`. It stops at `quit`, end of input or Ctrl-C.

use clap::{Parser, ValueEnum};
use imu_reader::mti::emulator::{Delivery, Emulator, EmulatorConfig, Fault, StartState};
use std::io::BufRead;
use std::time::Duration;
use xbus::Precision;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Format {
    Float32,
    Fp1220,
    Fp1632,
    Float64,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Start {
    /// Config mode, waiting for a host.
    Config,
    /// Already measuring with the stored outputs (for --no-configure).
    Measurement,
    /// WakeUp, then measuring unless acked within 500 ms.
    WakeUp,
}

/// An emulated Xsens MTi on a pseudo-terminal.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Args {
    /// Product code it reports (e.g. MTi-100-2A8G4 for an IMU-only model).
    #[arg(long, default_value = "MTi-30-2A8G4")]
    product_code: String,
    /// Send reals in this format whatever the host asks (default: as configured, float32).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// The state it starts in.
    #[arg(long, value_enum, default_value = "config")]
    start: Start,
    /// Play a first-generation MTi (legacy MTData, legacy configuration messages).
    #[arg(long)]
    legacy: bool,
    /// The model has no orientation output (answers Error 0x21 when asked for one).
    #[arg(long)]
    no_orientation: bool,
    /// Stop sending after this many data messages.
    #[arg(long, value_name = "N")]
    max_messages: Option<u64>,
    /// How fast the device clock runs against the host's, ppm (e.g. 100 or -150).
    #[arg(long, value_name = "PPM", default_value_t = 0.0, allow_negative_numbers = true,
          value_parser = parse_skew)]
    clock_skew_ppm: f64,
    /// Deliver in bursts, as a USB adapter's latency timer of this period does (16 for an
    /// FTDI adapter not at low latency), ms: 1–1000.
    #[arg(long, value_name = "MS", value_parser = clap::value_parser!(u64).range(1..=1000))]
    latency_timer_ms: Option<u64>,
}

fn parse_skew(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(ppm) if ppm.is_finite() && ppm.abs() <= 10_000.0 => Ok(ppm),
        _ => Err(format!("{text:?} is not a skew of -10000 to 10000 ppm")),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let emu = Emulator::start(EmulatorConfig {
        product_code: args.product_code,
        force_precision: args.format.map(|f| match f {
            Format::Float32 => Precision::Float32,
            Format::Fp1220 => Precision::Fp1220,
            Format::Fp1632 => Precision::Fp1632,
            Format::Float64 => Precision::Float64,
        }),
        start: match args.start {
            Start::Config => StartState::Config,
            Start::Measurement => StartState::Measurement,
            Start::WakeUp => StartState::WakeUp,
        },
        legacy: args.legacy,
        has_orientation: !args.no_orientation,
        max_messages: args.max_messages,
        clock_skew_ppm: args.clock_skew_ppm,
        delivery: args.latency_timer_ms.map_or(Delivery::Immediate, |ms| {
            Delivery::LatencyTimer(Duration::from_millis(ms))
        }),
        ..EmulatorConfig::default()
    })?;
    println!("{}", emu.port().display());
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let words: Vec<&str> = line.split_whitespace().collect();
        let n = |i: usize| words.get(i).and_then(|w| w.parse::<u64>().ok());
        match words.first().copied() {
            Some("garbage") => emu.inject(Fault::Garbage(n(1).unwrap_or(100) as usize)),
            Some("bad") => emu.inject(Fault::BadChecksums(n(1).unwrap_or(1) as u32)),
            Some("truncate") => emu.inject(Fault::Truncate),
            Some("hangup") => emu.inject(Fault::HangUp {
                down_for: Duration::from_millis(n(1).unwrap_or(1000)),
            }),
            Some("status") => {
                let sent = emu.sent();
                let delivered = sent.iter().filter(|m| m.delivered).count();
                println!(
                    "{:?}: {} messages generated, {delivered} delivered, {} bytes from the host",
                    emu.state(),
                    sent.len(),
                    emu.host_bytes()
                );
            }
            Some("quit") => break,
            Some(other) => eprintln!(
                "unknown command {other:?}: garbage N, bad N, truncate, hangup MS, status, quit"
            ),
            None => {}
        }
    }
    Ok(())
}
