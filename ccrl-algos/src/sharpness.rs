//! The sigmoid's sharpness `eta` in the plant's own scale.
//!
//! The smoothed cost sums `sigmoid(eta h)`, so `eta` is in the units of
//! `1 / h`: the paper's `eta = 10` is sharp for a constraint in metres and
//! flat for one in millimetres. An `eta_distance` of `c` sets
//! `eta = c / d`, where `d = |h(s̄_0)|` is the distance of the mean initial
//! state `s̄_0` from the boundary: the sigmoid's width is then the same
//! fraction of the distance the run starts from on every plant and in
//! every unit. When the starts spread over more than that (a mean start
//! near or on the boundary), `d` is the standard deviation of `h` over
//! the initial states instead, so that `eta` stays finite.
//!
//! The distance is read at the mean initial state, not averaged over
//! sampled ones, so on the usual plant (starts well inside the safe set)
//! it is exact and the same for every seed; the spread comes from a fixed
//! random stream, so it too depends on the plant and the initial
//! distribution only. (The spread of `h` a step into the run was tried as
//! the main scale and rejected: for a constraint such as
//! `theta^2 - theta_max^2` with starts near `theta = 0` it is a hundred
//! times smaller than the distance, and gave an `eta` of 6000.)

use crate::{Error, Result};
use ccrl_core::initial::InitialDistribution;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::System;

/// Initial states the spread of `h` is measured on.
const SPREAD_SAMPLES: usize = 4096;

/// The scale `d` of the module documentation, in the units of `h`: the
/// larger of `|h(s̄_0)|` and the standard deviation of `h(s_0)`.
///
/// # Errors
/// If both are zero, or either is not finite: then no scale can be read
/// from the plant and `eta` must be given.
pub fn boundary_distance<S: System>(system: &S, initial: &InitialDistribution) -> Result<f64> {
    let (mean, _) = initial.moments();
    let h = system.constraint(&mean[..]);
    let spread = spread_at_start(system, initial);
    if !(h.is_finite() && spread.is_finite()) {
        return Err(refused(format!("h is not finite at the initial states (at their mean: {h})")));
    }
    let d = h.abs().max(spread);
    if d > 0.0 {
        Ok(d)
    } else {
        Err(refused("h is 0 at every initial state".into()))
    }
}

/// The sharpness `eta_distance = c` stands for: `c / d`, but at most
/// [`NOISE_WIDTHS`] over the one-step spread of `h` under the noise
/// ([`noise_spread`]), within `horizon` steps.
pub fn eta_from_distance<S: System>(c: f64, system: &S, initial: &InitialDistribution, horizon: usize) -> Result<f64> {
    let eta = c / boundary_distance(system, initial)?;
    Ok(match noise_spread(system, initial, horizon) {
        Some(spread) => eta.min(NOISE_WIDTHS / spread),
        None => eta,
    })
}

/// How many sigmoid widths `1 / eta` the noise may move `h` in one step,
/// at most. A sigmoid much narrower than one step's move sees a boundary
/// crossing only when a step happens to land inside it: on the heated
/// room (`h` moves 0.2 °C a step, `c / d` = 69, 14 steps' moves per
/// width) the constraint's gradient could not restore safety once it was
/// lost, and `p_s` settled at 0.83 with the multiplier at 32. At four
/// widths the bound leaves the car-following plants, the pendulum and the
/// wall approach at `c / d`.
pub const NOISE_WIDTHS: f64 = 4.0;

/// Pairs of runs the noise's spread is measured on.
const NOISE_SAMPLES: usize = 2048;

/// The spread the noise alone gives `h` at the first step it reaches it:
/// from starts drawn from the initial distribution, two copies of each
/// run under the centre action with independent noise; the root mean
/// square of their difference in `h` over `sqrt 2`. `None` if the noise
/// does not reach `h` within `horizon` steps (or the runs leave the
/// finite numbers first).
pub fn noise_spread<S: System>(system: &S, initial: &InitialDistribution, horizon: usize) -> Option<f64> {
    let (n, k) = (system.state_dim(), system.noise_dim());
    let centre = system.action_bounds().centre();
    let mut rng = stream(0, Purpose::Init, 3, 0);
    let mut pairs = vec![0.0; NOISE_SAMPLES * 2 * n];
    for pair in pairs.chunks_exact_mut(2 * n) {
        let (a, b) = pair.split_at_mut(n);
        initial.sample(&mut rng, a);
        b.copy_from_slice(a);
    }
    let (mut xi, mut next) = (vec![0.0; k], vec![0.0; n]);
    for _ in 0..horizon {
        let mut sum = 0.0;
        for pair in pairs.chunks_exact_mut(2 * n) {
            let mut h = [0.0; 2];
            for (run, h) in pair.chunks_exact_mut(n).zip(h.iter_mut()) {
                system.sample_noise(&mut rng, &mut xi);
                system.step(&run[..], &centre[..], &xi[..], &mut next[..]);
                run.copy_from_slice(&next);
                *h = system.constraint(&run[..]);
            }
            sum += (h[0] - h[1]) * (h[0] - h[1]);
        }
        let spread = (sum / (2.0 * NOISE_SAMPLES as f64)).sqrt();
        if !spread.is_finite() {
            return None;
        }
        if spread > 0.0 {
            return Some(spread);
        }
    }
    None
}

/// The standard deviation of `h(s_0)` over initial states drawn from the
/// fixed stream `(0, Init, 2, 0)`.
fn spread_at_start<S: System>(system: &S, initial: &InitialDistribution) -> f64 {
    let mut rng = stream(0, Purpose::Init, 2, 0);
    let mut s = vec![0.0; system.state_dim()];
    let values: Vec<f64> = (0..SPREAD_SAMPLES)
        .map(|_| {
            initial.sample(&mut rng, &mut s);
            system.constraint(&s[..])
        })
        .collect();
    let k = values.len() as f64;
    let mean = values.iter().sum::<f64>() / k;
    (values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / k).sqrt()
}

fn refused(why: String) -> Error {
    Error::unsupported("algorithm.eta_distance", format!("{why}, so eta cannot be scaled to it; give `eta` instead"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccrl_systems::linear::{LinearGaussian, LinearGaussianParams};

    /// A cart whose position must stay below 1, `h = unit (x - 1)`, with
    /// the noise `noise * xi` on its velocity.
    fn cart_with(unit: f64, noise: f64) -> LinearGaussian {
        let text = format!(
            "(a: [[1.0, 0.1], [0.0, 1.0]], b: [[0.0], [0.1]], d: [[0.0], [{noise}]],
              reward: (state: [1.0, 0.0]), constraint: (c: [{unit}, 0.0], d: {unit}),
              action_low: [-1.0], action_high: [1.0])"
        );
        LinearGaussian::new(&ron::from_str::<LinearGaussianParams>(&text).unwrap()).unwrap()
    }

    fn cart(unit: f64) -> LinearGaussian {
        cart_with(unit, 0.05)
    }

    fn starts(x_low: f64, x_high: f64) -> InitialDistribution {
        InitialDistribution::UniformBox { low: vec![x_low, -0.2], high: vec![x_high, 0.2] }
    }

    /// The mean start `x = -0.5` lies 1.5 from the boundary at 1.
    #[test]
    fn the_distance_is_h_at_the_mean_start() {
        assert_eq!(boundary_distance(&cart(1.0), &starts(-1.0, 0.0)).unwrap(), 1.5);
        assert_eq!(eta_from_distance(120.0, &cart(1.0), &starts(-1.0, 0.0), 80).unwrap(), 80.0);
        // A start past the boundary is as far from it.
        assert_eq!(boundary_distance(&cart(1.0), &starts(2.0, 3.0)).unwrap(), 1.5);
    }

    /// `eta` is in `1 / h`: measuring `h` in units 1000 times smaller makes
    /// it 1000 times smaller.
    #[test]
    fn eta_follows_the_constraints_unit() {
        let metres = eta_from_distance(120.0, &cart(1.0), &starts(-1.0, 0.0), 80).unwrap();
        let millimetres = eta_from_distance(120.0, &cart(1000.0), &starts(-1.0, 0.0), 80).unwrap();
        assert!((metres / millimetres / 1000.0 - 1.0).abs() < 1e-12, "{metres} against {millimetres}");
    }

    /// A mean start on the boundary gives the starts' spread instead: a
    /// box of width 1 has a standard deviation of `1 / sqrt(12)` (to 3%,
    /// 4096 draws).
    #[test]
    fn a_start_on_the_boundary_takes_the_spread_of_h() {
        let d = boundary_distance(&cart(1.0), &starts(0.5, 1.5)).unwrap();
        let expected = 1.0 / 12f64.sqrt();
        assert!((d / expected - 1.0).abs() < 0.03, "{d} against {expected}");
    }

    /// With every start on the boundary there is no scale: an error that
    /// names the setting, not a division by zero.
    #[test]
    fn a_boundary_without_spread_is_refused() {
        let err = boundary_distance(&cart(1.0), &starts(1.0, 1.0)).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("eta_distance") && text.contains("give `eta`"), "{text}");
    }

    /// The noise reaches the position a step late, through the velocity:
    /// `x_2` moves by `0.1 noise xi_1`. With `noise` 1 that is 0.1, and
    /// [`NOISE_WIDTHS`] / 0.1 = 40 caps the distance's 80 (to 3%: 2048
    /// pairs); with 0.05 the cap, 800, does not bind.
    #[test]
    fn the_noise_caps_the_sharpness() {
        let loud = cart_with(1.0, 1.0);
        let spread = noise_spread(&loud, &starts(-1.0, 0.0), 80).unwrap();
        assert!((spread / 0.1 - 1.0).abs() < 0.03, "spread {spread}");
        let eta = eta_from_distance(120.0, &loud, &starts(-1.0, 0.0), 80).unwrap();
        assert!((eta / 40.0 - 1.0).abs() < 0.03, "eta {eta}");
        let quiet = noise_spread(&cart(1.0), &starts(-1.0, 0.0), 80).unwrap();
        assert!((quiet / 0.005 - 1.0).abs() < 0.03, "spread {quiet}");
        assert!(noise_spread(&cart_with(1.0, 0.0), &starts(-1.0, 0.0), 80).is_none());
    }
}
