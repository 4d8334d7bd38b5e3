//! SMPC and shielding: the tube's spread against the exact propagated
//! variance of a linear plant, the closed-loop constraint in a Monte Carlo
//! check, infeasible starts, and action bounds under arbitrary inputs.

use ccrl_algos::online::OnlineController;
use ccrl_algos::qp::{QpMethod, QpSettings};
use ccrl_algos::shield::{ConstantBackup, Shield, ShieldConfig};
use ccrl_algos::smpc::{Smpc, SmpcConfig};
use ccrl_algos::tube::{noise_covariance, Tube};
use ccrl_core::noise::normal_quantile;
use ccrl_core::policy::Policy;
use ccrl_core::rng::{stream, Purpose};
use ccrl_core::stats::{wilson_interval, Z_95};
use ccrl_core::System;
use ccrl_systems::linear::{HalfPlane, LinearGaussian, LinearGaussianParams, LinearReward};
use ccrl_systems::CarFollowing;
use faer::{Mat, MatRef};
use proptest::prelude::*;

/// A 2-state plant with coupled, two-dimensional untruncated noise.
fn coupled_plant() -> LinearGaussian {
    LinearGaussian::new(&LinearGaussianParams {
        a: vec![vec![0.9, 0.2], vec![-0.1, 1.0]],
        b: vec![vec![0.0], vec![0.1]],
        d: vec![vec![0.3, 0.0], vec![0.1, 0.2]],
        noise_truncation: None,
        reward: LinearReward { state: vec![1.0, 0.0], ..Default::default() },
        constraint: HalfPlane { c: vec![1.0, 0.5], d: 3.0 },
        action_low: vec![-1.0],
        action_high: vec![1.0],
    })
    .unwrap()
}

/// `σ_i` of the tube equals `sqrt(c Σ_i cᵀ)` with `Σ_i = Σ_{j<i} A^j D Dᵀ A^jᵀ`,
/// computed here independently by powers of `A`.
#[test]
fn tube_spread_is_the_exact_propagated_variance_of_a_linear_plant() {
    let plant = coupled_plant();
    let steps = 30;
    let mut tube = Tube::new(&plant, steps, Mat::identity(2, 2));
    tube.propagate(&plant, &[0.5, -0.2], |i, _x, u, _k| u[0] = 0.3 * (i as f64).sin());
    let a = [[0.9, 0.2], [-0.1, 1.0]];
    let d = [[0.3, 0.0], [0.1, 0.2]];
    let c = [1.0, 0.5];
    // power = A^j D, accumulated as Σ_i = Σ_{j < i} (A^j D)(A^j D)ᵀ.
    let mut power = d;
    let mut cov = [[0.0; 2]; 2];
    for i in 0..steps {
        for r in 0..2 {
            for s in 0..2 {
                cov[r][s] += (0..2).map(|k| power[r][k] * power[s][k]).sum::<f64>();
            }
        }
        let var: f64 = (0..2).map(|r| (0..2).map(|s| c[r] * cov[r][s] * c[s]).sum::<f64>()).sum();
        let sigma = tube.sigma(i);
        assert!((sigma - var.sqrt()).abs() < 1e-12 * var.sqrt().max(1.0), "step {i}: {sigma} vs {}", var.sqrt());
        let mut next = [[0.0; 2]; 2];
        for r in 0..2 {
            for s in 0..2 {
                next[r][s] = (0..2).map(|k| a[r][k] * power[k][s]).sum();
            }
        }
        power = next;
    }
}

/// The spread also matches Monte Carlo: the sample standard deviation of
/// `h` over noisy open-loop rollouts of the same plan (5% tolerance; with
/// 20000 samples the standard error of a standard deviation is 0.5%).
#[test]
fn tube_spread_matches_monte_carlo() {
    let plant = coupled_plant();
    let steps = 12;
    let plan: Vec<f64> = (0..steps).map(|i| 0.5 * (i as f64 * 0.7).cos()).collect();
    let mut tube = Tube::new(&plant, steps, noise_covariance(&plant));
    tube.propagate(&plant, &[0.5, -0.2], |i, _x, u, _k| u[0] = plan[i]);
    let samples = 20_000;
    let mut rng = stream(4, Purpose::Other, 0, 0);
    let (mut sum, mut sq) = (vec![0.0; steps], vec![0.0; steps]);
    let (mut xi, mut next) = ([0.0; 2], [0.0; 2]);
    for _ in 0..samples {
        let mut s = [0.5, -0.2];
        for i in 0..steps {
            plant.sample_noise(&mut rng, &mut xi);
            plant.step(&s[..], &[plan[i]][..], &xi[..], &mut next[..]);
            s = next;
            let h = plant.constraint(&s[..]);
            sum[i] += h;
            sq[i] += h * h;
        }
    }
    for i in 0..steps {
        let mean = sum[i] / samples as f64;
        let sd = (sq[i] / samples as f64 - mean * mean).sqrt();
        assert!((sd / tube.sigma(i) - 1.0).abs() < 0.05, "step {i}: MC {sd} vs tube {}", tube.sigma(i));
        assert!((mean - tube.h(i)).abs() < 5.0 * sd / (samples as f64).sqrt() + 1e-12, "step {i}: mean");
    }
}

#[test]
fn tightening_is_the_boole_quantile() {
    let config = SmpcConfig::new(0.1, 80, 0.98);
    let smpc = Smpc::new(CarFollowing::paper(), config).unwrap();
    assert!((smpc.tightening() - normal_quantile(1.0 - 0.1 / 80.0)).abs() < 1e-12);
    assert!((smpc.tightening() - 3.023_341).abs() < 1e-4);
}

fn smpc_h20(delta: f64) -> Smpc<CarFollowing> {
    let mut config = SmpcConfig::new(delta, 80, 0.98);
    config.prediction_horizon = 20;
    // The risk split over the 20 predicted steps, as these tests were
    // written for (the default splits over the episode's 80).
    config.risk_steps = Some(20);
    Smpc::new(CarFollowing::paper(), config).unwrap()
}

/// Closed loop on car-following from the paper's start box: the per-step
/// violation rate is not significantly above `delta / H` (the Boole share
/// of one predicted step) and the joint safe rate not significantly below
/// `1 - delta`. An untightened controller rides the 2 m line and fails
/// both by far.
#[test]
fn closed_loop_smpc_keeps_the_constraint_at_its_level() {
    let delta = 0.1;
    let smpc = smpc_h20(delta);
    let (trajectories, steps) = (150u64, 80u64);
    let mut scratch = smpc.new_scratch(1);
    let (mut violations, mut unsafe_runs) = (0u64, 0u64);
    let (mut a, mut xi, mut next) = ([0.0], [0.0], [0.0; 3]);
    for k in 0..trajectories {
        let mut rng = stream(11, Purpose::Other, 0, k);
        let mut s =
            [4.0 + 2.0 * (k % 7) as f64 / 6.0, 5.0 + 2.0 * (k % 5) as f64 / 4.0, 5.0 + 2.0 * (k % 3) as f64 / 2.0];
        smpc.start(&mut scratch, 1);
        let mut safe = true;
        for _ in 0..steps {
            smpc.act(&s, &mut a, &mut scratch, 0);
            assert!(smpc.system().action_bounds().contains(&a), "action {a:?} outside the bounds");
            smpc.system().sample_noise(&mut rng, &mut xi);
            smpc.system().step(&s[..], &a[..], &xi[..], &mut next[..]);
            s = next;
            if smpc.system().constraint(&s[..]) >= 0.0 {
                violations += 1;
                safe = false;
            }
        }
        unsafe_runs += u64::from(!safe);
    }
    eprintln!(
        "{violations} violating steps of {}, {unsafe_runs} unsafe runs of {trajectories}, {:?}",
        trajectories * steps,
        smpc.stats()
    );
    let per_step = wilson_interval(violations, trajectories * steps, Z_95);
    assert!(per_step.low <= delta / 20.0, "per-step violation rate {violations}/{}", trajectories * steps);
    let joint = wilson_interval(trajectories - unsafe_runs, trajectories, Z_95);
    assert!(joint.high >= 1.0 - delta, "joint safe rate {}/{trajectories}", trajectories - unsafe_runs);
    assert_eq!(smpc.stats().failed, 0, "{:?}", smpc.stats());
}

/// From a gap already below the limit and closing fast, no action keeps
/// the tightened constraints: SMPC relaxes them (counted), brakes, and
/// never panics or fails.
#[test]
fn smpc_handles_an_infeasible_start() {
    let smpc = smpc_h20(0.1);
    let mut scratch = smpc.new_scratch(1);
    let mut a = [0.0];
    let report = smpc.act(&[9.0, 5.0, 1.5], &mut a, &mut scratch, 0);
    assert!(report.softened && !report.failed, "{report:?}");
    assert!((a[0] + 4.0).abs() < 1e-3, "should brake fully, got {a:?}");
    assert_eq!(smpc.stats().softened, 1);
}

/// A policy that always proposes the same (possibly out-of-bounds) action.
struct Constant(f64);

impl Policy for Constant {
    type Scratch = ();
    fn state_dim(&self) -> usize {
        3
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn scratch(&self, _capacity: usize) {}
    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], _: &mut ()) {
        actions[..states.nrows()].fill(self.0);
    }
}

fn shield(proposal: f64) -> Shield<CarFollowing, Constant> {
    let plant = CarFollowing::paper();
    let backup = ConstantBackup::most_reducing_bound(&plant, &[5.0, 6.0, 6.0], 20);
    assert_eq!(backup.action, vec![-4.0], "full braking reduces the gap constraint most");
    Shield::new(plant, Constant(proposal), backup, 0.1, 80, ShieldConfig::default()).unwrap()
}

#[test]
fn shield_keeps_safe_proposals_and_corrects_unsafe_ones() {
    let mut a = [0.0];
    // Far behind: full throttle is safe and passes unchanged.
    let far = shield(3.0);
    let mut scratch = far.new_scratch(1);
    far.act_one(&[5.0, 6.0, 30.0], &mut a, &mut scratch);
    assert_eq!(a, [3.0]);
    // Close and faster than the front car: full throttle is corrected.
    far.act_one(&[9.0, 6.0, 4.0], &mut a, &mut scratch);
    assert!(a[0] < 0.0, "{a:?}");
    let stats = far.stats();
    assert_eq!((stats.steps, stats.corrected), (2, 1));
    // Already below the limit: relaxed, braking, no panic.
    far.act_one(&[9.0, 5.0, 1.5], &mut a, &mut scratch);
    assert!((a[0] + 4.0).abs() < 1e-3, "{a:?}");
    assert!(far.stats().softened >= 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Whatever the state and the proposal (even outside the bounds, or
    /// extreme), the shield's action lies inside the bounds.
    #[test]
    fn shield_actions_stay_in_bounds(
        ve in -50.0f64..80.0, vf in -50.0f64..80.0, gap in -100.0f64..300.0, proposal in -1e6f64..1e6,
    ) {
        let sh = shield(proposal);
        let mut scratch = sh.new_scratch(1);
        let mut a = [f64::NAN];
        sh.act_one(&[ve, vf, gap], &mut a, &mut scratch);
        prop_assert!(sh.system().action_bounds().contains(&a), "{:?} from ({}, {}, {}) proposal {}", a, ve, vf, gap, proposal);
    }
}

/// The default tolerances give actions close to a tight-tolerance solve
/// along a closed-loop trajectory.
#[test]
fn smpc_actions_match_a_tight_solve() {
    let loose = smpc_h20(0.1);
    let mut config = loose.config().clone();
    config.solver = QpSettings::tight();
    let tight = Smpc::new(CarFollowing::paper(), config).unwrap();
    let (mut sl, mut st) = (loose.new_scratch(1), tight.new_scratch(1));
    let (mut a, mut b, mut xi, mut next) = ([0.0], [0.0], [0.0], [0.0; 3]);
    let mut s = [5.0, 6.0, 6.0];
    let mut rng = stream(3, Purpose::Other, 0, 0);
    let mut worst: f64 = 0.0;
    for _ in 0..80 {
        loose.act(&s, &mut a, &mut sl, 0);
        tight.act(&s, &mut b, &mut st, 0);
        worst = worst.max((a[0] - b[0]).abs());
        loose.system().sample_noise(&mut rng, &mut xi);
        loose.system().step(&s[..], &b[..], &xi[..], &mut next[..]);
        s = next;
    }
    eprintln!("largest action difference to the tight solve: {worst:.2e} m/s²");
    assert!(worst < 0.05, "largest action difference {worst} m/s²");
}

/// Closed-loop evaluation of SMPC and of the shield gives bit-identical
/// outcomes on one and on two threads: every batch starts its own solver.
/// SMPC runs on the nonlinear drag plant, whose QP matrices change from
/// state to state (so a solver equilibrated on another batch's first
/// problem would give other last digits).
#[test]
fn online_controllers_are_deterministic_across_thread_counts() {
    use ccrl_core::evaluation::{simulate, SimulationSettings};
    use ccrl_core::initial::InitialDistribution;
    let initial = InitialDistribution::UniformBox { low: vec![4.0, 5.0, 5.0], high: vec![6.0, 7.0, 7.0] };
    let settings = SimulationSettings { trajectories: 96, steps: 25, chunk_size: 4, gamma: 0.98, seed: 5 };
    let mut config = SmpcConfig::new(0.1, 25, 0.98);
    config.prediction_horizon = 10;
    let drag = ccrl_systems::CarFollowingDrag::new(Default::default()).unwrap();
    let smpc = Smpc::new(drag, config.clone()).unwrap();
    // The active-set route too, which on a linear plant carries its factors
    // from step to step.
    config.solver = QpSettings { method: QpMethod::ActiveSet, ..QpSettings::default() };
    let dense = Smpc::new(CarFollowing::paper(), config).unwrap();
    let sh = shield(3.0);
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let a = simulate(smpc.system(), &smpc, &initial, &settings, Purpose::EvalSafety).unwrap();
            let b = simulate(sh.system(), &sh, &initial, &settings, Purpose::EvalSafety).unwrap();
            let c = simulate(dense.system(), &dense, &initial, &settings, Purpose::EvalSafety).unwrap();
            (a, b, c)
        })
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one, two);
    // Sanity: the outcomes are not all the same (the check has teeth).
    assert!(one.0.iter().any(|o| o.discounted_return != one.0[0].discounted_return));
}

/// Solver settings `method` with Clarabel at 1e-14: the reference. (The
/// QPs are nearly flat along some plans, the reward being linear, so even
/// `QpSettings::tight()` leaves first actions a few 1e-6 from the optimum.)
fn reference_settings(method: QpMethod) -> QpSettings {
    QpSettings { method, tol_gap_abs: 1e-14, tol_gap_rel: 1e-14, tol_feas: 1e-14, max_iter: 500, ..QpSettings::tight() }
}

/// SMPC with `method` and reference tolerances at prediction horizon `h`.
fn smpc_with(method: QpMethod, h: usize) -> Smpc<CarFollowing> {
    let mut config = SmpcConfig::new(0.1, 80, 0.98);
    config.prediction_horizon = h;
    config.solver = reference_settings(method);
    Smpc::new(CarFollowing::paper(), config).unwrap()
}

/// The active-set route gives Clarabel's actions (reference tolerances)
/// within 1e-6 on random states, settling every step itself: states whose
/// tightened rows can all hold, and states closing in on the front car
/// where some rows must be relaxed.
#[test]
fn active_set_smpc_agrees_with_clarabel() {
    for h in [20, 80] {
        let (fast, reference) = (smpc_with(QpMethod::ActiveSet, h), smpc_with(QpMethod::Clarabel, h));
        let (mut sf, mut sr) = (fast.new_scratch(1), reference.new_scratch(1));
        let mut rng = stream(21, Purpose::Other, 0, 0);
        let (mut a, mut b, mut compared, mut worst) = ([0.0], [0.0], [0, 0], 0.0f64);
        for k in 0..80 {
            use rand::RngExt;
            let s = if k % 2 == 0 {
                [rng.random_range(2.0..9.0), rng.random_range(2.0..9.0), rng.random_range(4.0..15.0)]
            } else {
                [rng.random_range(6.0..9.0), rng.random_range(2.0..5.0), rng.random_range(2.5..5.0)]
            };
            fast.start(&mut sf, 1);
            reference.start(&mut sr, 1);
            let rf = fast.act(&s, &mut a, &mut sf, 0);
            let rr = reference.act(&s, &mut b, &mut sr, 0);
            assert!(!rf.failed && !rr.failed, "{s:?}: {rf:?} {rr:?}");
            assert!(!rf.clarabel_fallback, "H = {h}, state {s:?}: the active-set route handed the step to Clarabel");
            assert_eq!(rf.softened, rr.softened, "H = {h}, state {s:?}");
            compared[usize::from(rr.softened)] += 1;
            worst = worst.max((a[0] - b[0]).abs());
            assert!((a[0] - b[0]).abs() < 1e-6, "H = {h}, state {s:?}: {} vs Clarabel {}", a[0], b[0]);
        }
        eprintln!("H = {h}: {compared:?} states (all rows held, some relaxed), largest action difference {worst:.1e}");
        assert!(compared[0] >= 20 && compared[1] >= 10, "too few states of a kind at H = {h}: {compared:?}");
    }
}

/// The same for the shield's projection, with proposals that it corrects.
#[test]
fn active_set_shield_agrees_with_clarabel() {
    let plant = CarFollowing::paper();
    let backup = ConstantBackup::most_reducing_bound(&plant, &[5.0, 6.0, 6.0], 20);
    let make = |method| {
        let config = ShieldConfig { solver: reference_settings(method), ..ShieldConfig::default() };
        Shield::new(plant.clone(), Constant(0.0), backup.clone(), 0.1, 80, config).unwrap()
    };
    let (fast, reference) = (make(QpMethod::ActiveSet), make(QpMethod::Clarabel));
    let (mut sf, mut sr) = (fast.new_scratch(1), reference.new_scratch(1));
    let mut rng = stream(22, Purpose::Other, 0, 0);
    let (mut a, mut b, mut compared, mut worst) = ([0.0], [0.0], [0u32, 0], 0.0f64);
    for _ in 0..1500 {
        use rand::RngExt;
        // Closing in on the front car with a high proposal: mostly corrected.
        let s = [rng.random_range(5.0..9.0), rng.random_range(2.0..6.0), rng.random_range(2.5..12.0)];
        let p = [rng.random_range(0.0..3.0)];
        let rf = fast.project(&s, &p, &mut a, &mut sf);
        let rr = reference.project(&s, &p, &mut b, &mut sr);
        assert!(!rr.failed && !rf.clarabel_fallback, "state {s:?}, proposal {p:?}: {rf:?} {rr:?}");
        assert_eq!((rf.corrected, rf.softened), (rr.corrected, rr.softened), "state {s:?}, proposal {p:?}");
        compared[usize::from(rr.softened)] += u32::from(rr.corrected);
        worst = worst.max((a[0] - b[0]).abs());
        assert!((a[0] - b[0]).abs() < 1e-6, "state {s:?}, proposal {p:?}: {} vs Clarabel {}", a[0], b[0]);
    }
    eprintln!(
        "{compared:?} corrected projections (all rows held, some relaxed), largest action difference {worst:.1e}"
    );
    assert!(compared[0] >= 20 && compared[1] >= 20, "too few corrected projections of a kind: {compared:?}");
}

/// Along closed-loop trajectories (so the active-set route starts hot from
/// the last step's active set and relaxed rows) the actions agree with
/// Clarabel's too, at every step, those that relax rows among them.
#[test]
fn hot_started_active_set_smpc_agrees_along_a_trajectory() {
    for h in [20, 80] {
        let (fast, reference) = (smpc_with(QpMethod::ActiveSet, h), smpc_with(QpMethod::Clarabel, h));
        let (mut sf, mut sr) = (fast.new_scratch(1), reference.new_scratch(1));
        let (mut a, mut b, mut xi, mut next) = ([0.0], [0.0], [0.0], [0.0; 3]);
        let mut s = [5.0, 6.0, 6.0];
        let mut rng = stream(9, Purpose::Other, 0, 0);
        let (mut compared, mut worst) = ([0, 0], 0.0f64);
        for _ in 0..80 {
            let rf = fast.act(&s, &mut a, &mut sf, 0);
            let report = reference.act(&s, &mut b, &mut sr, 0);
            assert!(!rf.clarabel_fallback, "H = {h}, state {s:?}: the active-set route handed the step to Clarabel");
            assert_eq!(rf.softened, report.softened, "H = {h}, state {s:?}");
            compared[usize::from(report.softened)] += 1;
            worst = worst.max((a[0] - b[0]).abs());
            assert!((a[0] - b[0]).abs() < 1e-6, "H = {h}, state {s:?}: {} vs Clarabel {}", a[0], b[0]);
            reference.system().sample_noise(&mut rng, &mut xi);
            reference.system().step(&s[..], &b[..], &xi[..], &mut next[..]);
            s = next;
        }
        eprintln!("H = {h}: {compared:?} closed-loop steps (all rows held, some relaxed), largest action difference {worst:.1e}");
        assert!(compared[1] >= 1, "no step relaxed a row at H = {h}: {compared:?}");
    }
}

/// The active-set route on plants it was not tuned on, along closed loops:
/// car-following with drag (nonlinear, so the factors are built afresh at
/// every step) and a coupled two-state linear plant (carried factors). It
/// settles every step itself and agrees with Clarabel within 1e-6.
#[test]
fn active_set_smpc_agrees_with_clarabel_on_other_plants() {
    fn closed_loop<S: System + Clone>(plant: S, start: &[f64], h: usize, label: &str) {
        let make = |method| {
            let mut config = SmpcConfig::new(0.1, 80, 0.98);
            config.prediction_horizon = h;
            config.solver = reference_settings(method);
            Smpc::new(plant.clone(), config).unwrap()
        };
        let (fast, reference) = (make(QpMethod::ActiveSet), make(QpMethod::Clarabel));
        let (mut sf, mut sr) = (fast.new_scratch(1), reference.new_scratch(1));
        let (mut a, mut b) = (vec![0.0; plant.action_dim()], vec![0.0; plant.action_dim()]);
        let (mut xi, mut next) = (vec![0.0; plant.noise_dim()], vec![0.0; plant.state_dim()]);
        let mut s = start.to_vec();
        let mut rng = stream(9, Purpose::Other, 0, 0);
        let (mut relaxed, mut worst) = (0, 0.0f64);
        for _ in 0..80 {
            let rf = fast.act(&s, &mut a, &mut sf, 0);
            let rr = reference.act(&s, &mut b, &mut sr, 0);
            assert!(!rf.clarabel_fallback, "{label}, H = {h}, state {s:?}: handed to Clarabel");
            assert_eq!(rf.softened, rr.softened, "{label}, H = {h}, state {s:?}");
            relaxed += usize::from(rr.softened);
            worst = worst.max((a[0] - b[0]).abs());
            assert!((a[0] - b[0]).abs() < 1e-6, "{label}, H = {h}, state {s:?}: {} vs Clarabel {}", a[0], b[0]);
            plant.sample_noise(&mut rng, &mut xi);
            plant.step(&s[..], &b[..], &xi[..], &mut next[..]);
            s.copy_from_slice(&next);
        }
        eprintln!("{label}, H = {h}: {relaxed} of 80 steps relaxed, largest action difference {worst:.1e}");
        assert!(relaxed >= 1, "{label}, H = {h}: no step relaxed a row");
    }
    for h in [20, 80] {
        closed_loop(ccrl_systems::CarFollowingDrag::new(Default::default()).unwrap(), &[5.0, 6.0, 6.0], h, "drag");
        closed_loop(coupled_plant(), &[0.0, 0.0], h, "coupled linear");
    }
}
