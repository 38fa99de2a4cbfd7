//! Warm start of the live fuser (`[fuser] state_file`): a restarted pipeline starts from the
//! state the last one saved, when it is of the same device; anything else is refused with a
//! warning and a cold start; `verify` reproduces a warm-started recording.

use crate::util::{assert_success, AttitudeSandbox, Sandbox};
use shared::frames::inclination_between;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(120);

/// A synthetic IMU with a turn-on gyro bias of 4 °/s on x (and some on y and z): still for
/// `still_s`, then swinging in roll and pitch; the fuser's state in `state_file`.
fn config(still_s: f64, state_file: &str) -> String {
    format!(
        r#"[reader]
source = "synthetic"
[reader.synthetic]
profile = "scenario"
[reader.synthetic.scenario]
rate_hz = 200.0
duration_s = 20.0
[reader.synthetic.scenario.gyro]
noise_density = 1e-4
bias = [0.0698, -0.03, 0.02]
[reader.synthetic.scenario.acc]
noise_density = 2e-3
[[reader.synthetic.scenario.rotation]]
duration_s = {still_s}
[[reader.synthetic.scenario.rotation]]
duration_s = 18.0
[[reader.synthetic.scenario.rotation.rotations]]
axis = [1.0, 0.0, 0.0]
profile = {{ kind = "oscillation", amplitude_deg = 30.0, frequency_hz = 0.5, phase_deg = -90.0 }}
[[reader.synthetic.scenario.rotation.rotations]]
axis = [0.0, 1.0, 0.0]
profile = {{ kind = "oscillation", amplitude_deg = 20.0, frequency_hz = 0.3, phase_deg = -90.0 }}
[fuser]
state_file = "{state_file}"
"#
    )
}

/// Runs the pipeline with `toml` for `seconds`, unpaced, recording `output`; gives stderr.
fn run(sb: &Sandbox, toml: &str, seconds: &str, output: &str) -> String {
    let cfg = format!("{output}.toml");
    std::fs::write(sb.path(&cfg), toml).unwrap();
    let out = sb.run(
        &[
            "--config",
            &cfg,
            "run",
            "--duration",
            seconds,
            "--as-fast-as-possible",
            "--flow",
            "as-fast-as-possible",
            "-o",
            output,
        ],
        WATCHDOG,
    );
    assert_success(&out);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Inclination error of every attitude against the truth: (t s, error °).
fn inclination_errors(sb: &Sandbox, name: &str) -> Vec<(f64, f64)> {
    let rec = sb.read_recording(name);
    let truth: std::collections::HashMap<u64, &shared::ImuSample> =
        rec.samples.iter().map(|s| (s.seq, s)).collect();
    rec.attitudes
        .iter()
        .filter_map(|a| {
            let s = truth.get(&a.seq)?;
            Some((
                a.t_device_ns as f64 * 1e-9,
                inclination_between(a.q, s.reference_q).to_degrees(),
            ))
        })
        .collect()
}

#[test]
fn a_restarted_fuser_with_a_turn_on_bias_of_4_dps_is_within_half_a_degree_from_its_first_attitude()
{
    let sb = Sandbox::new("warmstart");
    let state = sb.path("fuser.state");
    let state = state.to_str().unwrap();
    // GIVEN a first run that learnt the bias (15 s still, then motion) and saved its state.
    run(&sb, &config(15.0, state), "20", "first.mcap");
    assert!(
        sb.path("fuser.state").exists(),
        "the state is saved at stop"
    );
    // WHEN the pipeline starts again in motion, warm, and once cold for comparison.
    run(&sb, &config(0.01, state), "40", "warm.mcap");
    run(&sb, &config(0.01, ""), "40", "cold.mcap");
    let warm = inclination_errors(&sb, "warm.mcap");
    let cold = inclination_errors(&sb, "cold.mcap");
    let worst = |e: &[(f64, f64)]| e.iter().map(|x| x.1).fold(0.0, f64::max);
    let t0 = cold.first().map_or(0.0, |x| x.0);
    // The cold start's time to get under 0.5° for good.
    let settle = cold
        .iter()
        .rev()
        .find(|x| x.1 >= 0.5)
        .map_or(0.0, |x| x.0 - t0);
    // And the time the cold start's bias estimate takes to come within 0.25 °/s of the truth
    // for good.
    let truth = [0.0698, -0.03, 0.02];
    let cold_rec = sb.read_recording("cold.mcap");
    let bias_settle = cold_rec
        .attitudes
        .iter()
        .rev()
        .find(|a| {
            let e: f64 = (0..3)
                .map(|i| (a.gyro_bias_radps[i] - truth[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            e >= 0.25f64.to_radians()
        })
        .map_or(0.0, |a| a.t_device_ns as f64 * 1e-9 - t0);
    println!(
        "warm-start-figures: bias 4 °/s, in motion from the first sample: warm worst {:.3}° \
         (from its first attitude), cold worst {:.2}°, cold under 0.5° for good after {settle:.1} s, \
         its bias within 0.25 °/s for good after {bias_settle:.1} s",
        worst(&warm),
        worst(&cold)
    );
    // THEN the warm one is under half a degree from its first attitude on; the cold one is not.
    assert!(worst(&warm) < 0.5, "warm {}", worst(&warm));
    assert!(
        worst(&cold) > 0.5 && settle > 0.0,
        "cold {} settle {settle}",
        worst(&cold)
    );
    // AND the recording says where it started from, and verify reproduces it bit for bit.
    let rec = sb.read_recording("warm.mcap");
    assert!(rec.metadata["fuser"].contains_key("warm.gyro_bias_radps"));
    let v = sb.run(&["verify", "warm.mcap"], WATCHDOG);
    assert_success(&v);
    assert!(String::from_utf8_lossy(&v.stdout).contains("warm start"));
}

#[test]
fn a_state_of_another_device_or_a_damaged_one_is_refused_with_a_warning_and_a_cold_start() {
    let sb = Sandbox::new("warmrefuse");
    let state_path = sb.path("fuser.state");
    let state = state_path.to_str().unwrap();
    // A whole, valid state of another device (an MTi with another serial number).
    let other = fuser::warm::StateFile {
        device: "mti:0380DEAD".into(),
        filter: "keel".into(),
        saved_unix_ns: shared::time::realtime_ns(),
        state: fuser::warm::WarmState {
            gyro_bias_radps: [0.1, 0.1, 0.1],
            ..Default::default()
        },
    };
    other.save(&state_path).unwrap();
    let log = run(&sb, &config(0.01, state), "3", "other.mcap");
    assert!(
        log.contains("refused") && log.contains("mti:0380DEAD"),
        "{log}"
    );
    let rec = sb.read_recording("other.mcap");
    assert!(!rec.metadata["fuser"].contains_key("warm.gyro_bias_radps"));
    // A truncated file (a copy cut short) and a garbled one: refused as damaged.
    let whole = std::fs::read(&state_path).unwrap();
    for (name, bytes) in [
        ("cut", whole[..whole.len() / 2].to_vec()),
        ("garbled", {
            let mut b = whole.clone();
            b[20] ^= 0x10;
            b
        }),
        ("empty", Vec::new()),
    ] {
        std::fs::write(&state_path, &bytes).unwrap();
        let log = run(&sb, &config(0.01, state), "2", &format!("{name}.mcap"));
        assert!(
            log.contains("refused") && log.contains("damaged"),
            "{name}: {log}"
        );
        let rec = sb.read_recording(&format!("{name}.mcap"));
        assert!(!rec.metadata["fuser"].contains_key("warm.gyro_bias_radps"));
    }
}
