//! Each shipped plant's declared noise density is the law its
//! `sample_noise` draws from: importance sampling weights by the declared
//! one, so a mismatch would bias certificates silently.

use ccrl_core::noise::normal_cdf;
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;
use ccrl_systems::car_following::CarFollowingParams;
use ccrl_systems::car_following_drag::CarFollowingDragParams;
use ccrl_systems::pendulum::PendulumParams;
use ccrl_systems::two_tanks::TwoTanksParams;
use ccrl_systems::{CarFollowing, CarFollowingDrag, Pendulum, TwoTanks};

/// Compares the share of draws above 1 and 2 with the declared law's,
/// and checks every draw lies inside the truncation. With 200 000
/// components the shares' standard errors are below 0.0011: 5 of them.
fn check<S: System>(name: &str, plant: &S) {
    let density = plant.noise_density().unwrap_or_else(|| panic!("{name} declares no density"));
    let (low, high) = match density {
        NoiseDensity::StandardNormal => (f64::NEG_INFINITY, f64::INFINITY),
        NoiseDensity::Truncated(t) => (t.low(), t.high()),
    };
    let mass = normal_cdf(high) - normal_cdf(low);
    let mut rng = stream(5, Purpose::Other, 0, 0);
    let mut xi = vec![0.0; plant.noise_dim()];
    let mut draws = Vec::new();
    while draws.len() < 200_000 {
        plant.sample_noise(&mut rng, &mut xi);
        draws.extend_from_slice(&xi);
    }
    assert!(draws.iter().all(|x| *x > low && *x < high), "{name}: a draw outside ({low}, {high})");
    for c in [1.0, 2.0] {
        let share = draws.iter().filter(|x| **x > c).count() as f64 / draws.len() as f64;
        let declared = (normal_cdf(high) - normal_cdf(c)) / mass;
        assert!((share - declared).abs() < 0.0055, "{name}: Pr(xi > {c}) {share} vs declared {declared}");
    }
}

#[test]
fn declared_densities_match_the_samplers() {
    check("car following", &CarFollowing::new(CarFollowingParams::default()).unwrap());
    check("car following with drag", &CarFollowingDrag::new(CarFollowingDragParams::default()).unwrap());
    check("pendulum", &Pendulum::new(PendulumParams::default()).unwrap());
    check("two tanks", &TwoTanks::new(TwoTanksParams::default()).unwrap());
}
