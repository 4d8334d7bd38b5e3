//! num-dual Jacobians of every shipped plant against central finite
//! differences at random states and actions.

use ccrl_core::jacobian::{row_major, JacobianWorkspace};
use ccrl_core::System;
use ccrl_systems::linear::{HalfPlane, LinearGaussian, LinearGaussianParams, LinearReward};
use ccrl_systems::pendulum::PendulumParams;
use ccrl_systems::{CarFollowing, CarFollowingDrag, Pendulum};
use proptest::prelude::*;

/// Relative tolerance of the comparison: central differences with step
/// 1e-6 are accurate to about 1e-9 on these smooth functions.
const TOL: f64 = 1e-6;

fn close(fd: f64, exact: f64) -> bool {
    (fd - exact).abs() <= TOL * (1.0 + exact.abs())
}

fn check_plant<S: System>(sys: &S, s: &[f64], a: &[f64], xi: &[f64]) {
    let (n, m, q) = (sys.state_dim(), sys.action_dim(), sys.noise_dim());
    let mut ws = JacobianWorkspace::new(sys);
    let mut tr = ws.new_transition();
    ws.transition(sys, s, a, xi, &mut tr);
    let (mut rs, mut ra, mut hs) = (vec![0.0; n], vec![0.0; m], vec![0.0; n]);
    let r = ws.reward(sys, s, a, &mut rs, &mut ra);
    let h = ws.constraint(sys, s, &mut hs);
    assert!((r - sys.reward(s, a)).abs() < 1e-12);
    assert!((h - sys.constraint(s)).abs() < 1e-12);
    let mut next = vec![0.0; n];
    sys.step(s, a, xi, &mut next);
    assert_eq!(next, tr.next);

    let eps = 1e-6;
    let f = |s: &[f64], a: &[f64], xi: &[f64]| {
        let mut out = vec![0.0; n];
        sys.step(s, a, xi, &mut out);
        out
    };
    let bump = |v: &[f64], j: usize, d: f64| {
        let mut w = v.to_vec();
        w[j] += d;
        w
    };
    for j in 0..n {
        let (p, mn) = (bump(s, j, eps), bump(s, j, -eps));
        let (fp, fm) = (f(&p, a, xi), f(&mn, a, xi));
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * eps);
            assert!(close(fd, tr.fs[(i, j)]), "df{i}/ds{j}: fd {fd} vs {}", tr.fs[(i, j)]);
        }
        let fd = (sys.reward(&p, a) - sys.reward(&mn, a)) / (2.0 * eps);
        assert!(close(fd, rs[j]), "dr/ds{j}: fd {fd} vs {}", rs[j]);
        let fd = (sys.constraint(&p) - sys.constraint(&mn)) / (2.0 * eps);
        assert!(close(fd, hs[j]), "dh/ds{j}: fd {fd} vs {}", hs[j]);
    }
    #[allow(clippy::needless_range_loop)]
    for k in 0..m {
        let (p, mn) = (bump(a, k, eps), bump(a, k, -eps));
        let (fp, fm) = (f(s, &p, xi), f(s, &mn, xi));
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * eps);
            assert!(close(fd, tr.fa[(i, k)]), "df{i}/da{k}: fd {fd} vs {}", tr.fa[(i, k)]);
        }
        let fd = (sys.reward(s, &p) - sys.reward(s, &mn)) / (2.0 * eps);
        assert!(close(fd, ra[k]), "dr/da{k}: fd {fd} vs {}", ra[k]);
    }
    for l in 0..q {
        let (p, mn) = (bump(xi, l, eps), bump(xi, l, -eps));
        let (fp, fm) = (f(s, a, &p), f(s, a, &mn));
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * eps);
            assert!(close(fd, tr.fxi[(i, l)]), "df{i}/dxi{l}: fd {fd} vs {}", tr.fxi[(i, l)]);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn car_following_jacobians(ve in 0.0..30.0f64, vf in 0.0..30.0f64, gap in -5.0..50.0f64, a in -4.0..3.0f64, xi in -5.0..5.0f64) {
        check_plant(&CarFollowing::paper(), &[ve, vf, gap], &[a], &[xi]);
    }

    #[test]
    fn car_following_drag_jacobians(ve in 0.0..30.0f64, vf in 0.0..30.0f64, gap in -5.0..50.0f64, a in -4.0..3.0f64, x1 in -5.0..5.0f64, x2 in -5.0..5.0f64) {
        let p = CarFollowingDrag::new(Default::default()).unwrap();
        check_plant(&p, &[ve, vf, gap], &[a], &[x1, x2]);
    }

    /// A random 3-state, 2-action linear plant with quadratic reward terms.
    #[test]
    fn linear_gaussian_jacobians(entries in proptest::collection::vec(-2.0..2.0f64, 40), s in proptest::collection::vec(-5.0..5.0f64, 3), a in proptest::collection::vec(-1.0..1.0f64, 2), xi in proptest::collection::vec(-3.0..3.0f64, 2)) {
        let e = &entries;
        let rows = |k: usize, r: usize, c: usize| (0..r).map(|i| e[k + i * c..k + (i + 1) * c].to_vec()).collect::<Vec<_>>();
        let params = LinearGaussianParams {
            a: rows(0, 3, 3),
            b: rows(9, 3, 2),
            d: rows(15, 3, 2),
            noise_truncation: None,
            reward: LinearReward { state: e[21..24].to_vec(), action: e[24..26].to_vec(), state_quadratic: Some(rows(26, 3, 3)), action_quadratic: Some(rows(35, 2, 2)) },
            constraint: HalfPlane { c: e[37..40].to_vec(), d: 0.5 },
            action_low: vec![-1.0; 2],
            action_high: vec![1.0; 2],
        };
        check_plant(&LinearGaussian::new(&params).unwrap(), &s, &a, &xi);
    }

    #[test]
    fn pendulum_jacobians(th in -3.0..3.0f64, om in -8.0..8.0f64, u in -15.0..15.0f64, xi in -4.0..4.0f64) {
        let p = Pendulum::new(PendulumParams::default()).unwrap();
        check_plant(&p, &[th, om], &[u], &[xi]);
    }
}

#[test]
fn car_following_jacobians_are_the_paper_matrices() {
    let sys = CarFollowing::paper();
    let mut ws = JacobianWorkspace::new(&sys);
    let mut tr = ws.new_transition();
    ws.transition(&sys, &[5.0, 6.0, 6.0], &[0.3], &[0.1], &mut tr);
    let t = 0.1;
    assert_eq!(row_major(tr.fs.as_ref()), vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -t, t, 1.0]);
    assert_eq!(row_major(tr.fa.as_ref()), vec![t, 0.0, 0.0]);
    assert_eq!(row_major(tr.fxi.as_ref()), vec![0.0, 0.0, t]);
}
