//! The paper's simulations 1 and 2 (section 1.3), 60 s, three seeds: the filter reproduces the
//! paper's results (pitch and roll RMSE well under 0.5°, no drift, better than the accelerometer
//! alone under vibration, while the gyro alone drifts).

use fuser::baselines::{accelerometer_rpy, GyroIntegrator};
use fuser::eval::{AttitudeErrors, ErrorSeries};
use fuser::filter::{FilterConfig, FilterKind};
use fuser::paper::Params;
use synthetic::{Profile, Synthetic, SyntheticConfig};

struct Outcome {
    filter: AttitudeErrors,
    accelerometer: AttitudeErrors,
    gyro: AttitudeErrors,
}

fn simulate(profile: Profile, seed: u64, acc_noise_var: f64) -> Outcome {
    let cfg = SyntheticConfig {
        profile,
        seed,
        duration_s: 60.0,
        realtime: false,
        ..Default::default()
    };
    let params = Params {
        acc_noise_var,
        ..Params::default()
    };
    let mut filter = FilterConfig {
        filter: FilterKind::Paper,
        paper: params,
        ..Default::default()
    }
    .build()
    .unwrap();
    let (mut f, mut a, mut g) = (
        ErrorSeries::default(),
        ErrorSeries::default(),
        ErrorSeries::default(),
    );
    let mut gyro = GyroIntegrator::default();
    for s in Synthetic::new(&cfg).unwrap() {
        let est = filter.step(&s);
        f.push_rpy(s.t_device_ns, est.rpy_rad, s.reference_q);
        if let Some(rpy) = accelerometer_rpy(&s) {
            a.push_rpy(s.t_device_ns, rpy, s.reference_q);
        }
        g.push_rpy(s.t_device_ns, gyro.step(&s), s.reference_q);
    }
    Outcome {
        filter: f.stats(),
        accelerometer: a.stats(),
        gyro: g.stats(),
    }
}

fn check(profile: Profile, acc_noise_var: f64) -> Vec<Outcome> {
    (1..=3)
        .map(|seed| {
            let o = simulate(profile, seed, acc_noise_var);
            eprintln!(
                "{profile:?} seed {seed}: filter pitch {:.3}° roll {:.3}° (halves {:.3}/{:.3}°, {:.3}/{:.3}°); acc-only pitch {:.3}° roll {:.3}°; gyro-only pitch {:.3}° roll {:.3}° (2nd half {:.3}°)",
                o.filter.pitch.rmse_deg, o.filter.roll.rmse_deg,
                o.filter.pitch.first_half_rmse_deg, o.filter.pitch.second_half_rmse_deg,
                o.filter.roll.first_half_rmse_deg, o.filter.roll.second_half_rmse_deg,
                o.accelerometer.pitch.rmse_deg, o.accelerometer.roll.rmse_deg,
                o.gyro.pitch.rmse_deg, o.gyro.roll.rmse_deg, o.gyro.pitch.second_half_rmse_deg,
            );
            for e in [o.filter.pitch, o.filter.roll] {
                assert!(e.rmse_deg < 0.5, "{profile:?} seed {seed}: RMSE {e:?}");
                assert!(
                    e.second_half_rmse_deg <= 1.2 * e.first_half_rmse_deg,
                    "{profile:?} seed {seed}: drift {e:?}"
                );
            }
            // The gyro alone drifts: its second half is clearly worse than its first.
            assert!(o.gyro.pitch.second_half_rmse_deg > 1.5 * o.gyro.pitch.first_half_rmse_deg);
            assert!(o.gyro.roll.rmse_deg > 2.0 * o.filter.roll.rmse_deg);
            o
        })
        .collect()
}

#[test]
fn simulation_1_no_vibration_matches_the_paper() {
    check(Profile::PaperSim1, 0.0005);
}

#[test]
fn simulation_2_vibration_filter_beats_the_accelerometer_alone() {
    for o in check(Profile::PaperSim2, 0.01) {
        assert!(o.filter.pitch.rmse_deg < 0.7 * o.accelerometer.pitch.rmse_deg);
        assert!(o.filter.roll.rmse_deg < 0.7 * o.accelerometer.roll.rmse_deg);
    }
}
