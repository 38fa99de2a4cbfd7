//! On the paper's own simulations, with each profile's noise given to both filters as `attitude
//! run` gives it, the default filter is at least as good as the paper's.

use fuser::filter::{FilterConfig, FilterKind};
use shared::frames::inclination_between;
use synthetic::{Generator, Profile, SyntheticConfig};

/// Inclination RMSE (degrees) of `filter` over the profile's 10 s, the filter given the
/// profile's noise (the figures per sample for `paper`, per √Hz for `keel`).
fn rmse(profile: Profile, filter: FilterKind) -> f64 {
    let cfg = SyntheticConfig {
        profile,
        realtime: false,
        ..Default::default()
    };
    let spec = cfg.spec();
    let mut config = FilterConfig {
        filter,
        ..Default::default()
    };
    config.paper.acc_noise_var = spec.acc_noise_std_mps2.powi(2);
    let per_root_hz = 1.0 / spec.rate_hz.sqrt();
    config.keel.acc_noise_density = spec.acc_noise_std_mps2 * per_root_hz;
    config.keel.gyro_noise_density = spec.gyro_noise_std_radps * per_root_hz;
    let mut f = config.build().unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for s in Generator::new(&cfg).unwrap() {
        let a = f.step(&s);
        sum += inclination_between(a.q, s.reference_q).to_degrees().powi(2);
        n += 1;
    }
    (sum / n as f64).sqrt()
}

#[test]
fn keel_is_at_least_as_good_as_paper_on_both_paper_simulations() {
    for profile in [Profile::PaperSim1, Profile::PaperSim2] {
        let (keel, paper) = (
            rmse(profile, FilterKind::Keel),
            rmse(profile, FilterKind::Paper),
        );
        eprintln!("{profile:?}: keel {keel:.3}°, paper {paper:.3}°");
        assert!(
            keel <= paper,
            "{profile:?}: keel {keel:.3}° against paper {paper:.3}°"
        );
    }
}
