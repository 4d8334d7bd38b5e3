//! The derivative check catches a plant whose code kills a derivative.

use ccrl_core::affine::AffineParts;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::check::{check_affine, check_jacobians};
use ccrl_core::noise::standard_normal;
use ccrl_core::{Real, System};
use rand::Rng;

/// `next[0]` goes through the real part only, as a `.re()` or a
/// clamp-by-value would do: its value is right, its derivative is lost.
struct Leaky {
    bounds: ActionBounds,
    broken: bool,
    declared: AffineParts,
}

impl System for Leaky {
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn noise_dim(&self) -> usize {
        1
    }
    fn action_bounds(&self) -> &ActionBounds {
        &self.bounds
    }
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        let x = if self.broken { D::from(s[0].re()) } else { s[0] };
        next[0] = x * 0.9 + s[1] * 0.1;
        next[1] = s[1] + a[0] * 0.1 + xi[0] * 0.01;
    }
    fn reward<D: Real>(&self, s: &[D], _a: &[D]) -> D {
        -(s[0] * s[0])
    }
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        s[1] - 1.0
    }
    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        xi[0] = standard_normal(rng);
    }
    fn affine(&self) -> AffineParts {
        self.declared
    }
}

#[test]
fn a_killed_derivative_is_reported_and_a_sound_plant_passes() {
    let points: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> =
        (0..20).map(|i| (vec![0.1 * i as f64, -0.3], vec![0.2], vec![0.5])).collect();
    for broken in [false, true] {
        let sys =
            Leaky { bounds: ActionBounds::new(vec![-1.0], vec![1.0]).unwrap(), broken, declared: AffineParts::NONE };
        let items = check_jacobians(&sys, &points);
        let fs = items.iter().find(|i| i.name == "df/ds").unwrap();
        if broken {
            // The slope 0.9 of f_0 in s_0 is missing entirely.
            assert!((fs.max_error - 0.9).abs() < 1e-6, "{fs:?}");
            assert!(fs.worst.contains("d f[0] / d s[0]"), "{fs:?}");
        } else {
            assert!(items.iter().all(|i| i.max_error < 1e-8), "{items:?}");
        }
    }
}

#[test]
fn a_false_affine_promise_is_reported_and_a_true_one_passes() {
    let points: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> =
        (0..20).map(|i| (vec![0.1 * i as f64, -0.3], vec![0.2], vec![0.5])).collect();
    // The dynamics and the constraint are affine; the reward -s_0^2 is not.
    let declared = AffineParts::ALL;
    let sys = Leaky { bounds: ActionBounds::new(vec![-1.0], vec![1.0]).unwrap(), broken: false, declared };
    let items = check_affine(&sys, &points);
    let names: Vec<&str> = items.iter().map(|i| i.name.as_str()).collect();
    assert_eq!(names, ["affine f", "affine r", "affine h"]);
    assert_eq!(items[0].max_error, 0.0, "{:?}", items[0]);
    assert_eq!(items[2].max_error, 0.0, "{:?}", items[2]);
    // dr/ds_0 = -2 s_0 is 0 at the origin and -3.8 at s_0 = 1.9: relative 1.
    assert!((items[1].max_error - 1.0).abs() < 1e-12, "{:?}", items[1]);
    assert!(items[1].worst.contains("affine r"), "{:?}", items[1]);
    let quiet = Leaky { declared: AffineParts::NONE, ..sys };
    assert!(check_affine(&quiet, &points).is_empty());
}
