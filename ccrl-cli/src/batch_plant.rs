//! A registered plant as front ends outside the CLI drive it: many copies
//! stepped at once on `f64`, exact local Jacobians, and Monte Carlo
//! evaluation of a policy whose type the plant does not know.
//!
//! [`BatchPlant`] is object-safe, like [`crate::pipeline::PlantCommands`],
//! and implemented once, generically, on [`Built`]: every registered plant
//! (shipped, user-registered, linear Gaussian from RON) gets it, and the
//! per-row work inside each call is compiled for the plant's type.

use crate::config::ExperimentConfig;
use crate::outcomes::EvaluationSamples;
use crate::pipeline::Built;
use anyhow::Result;
use ccrl_core::evaluation::SimulationSettings;
use ccrl_core::initial::InitialDistribution;
use ccrl_core::jacobian::{JacobianWorkspace, LocalDerivatives};
use ccrl_core::policy::Policy;
use ccrl_core::rng::StreamRng;
use ccrl_core::Plant;
use faer::MatRef;

/// A deterministic batch policy whose type is erased: what
/// [`BatchPlant::simulate_evaluation`] evaluates (a callable of another
/// language, say).
pub trait BatchPolicy: Send + Sync {
    /// State dimension the policy reads.
    fn state_dim(&self) -> usize;
    /// Action dimension the policy writes.
    fn action_dim(&self) -> usize;
    /// Actions for `states` (`rows x state_dim`) into `actions`
    /// (`rows x action_dim`), both column-major.
    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64]);
}

/// [`Policy`] for a `&dyn BatchPolicy`, so the evaluator's generic code
/// runs it: one dynamic call per batch of rows and step.
struct ErasedPolicy<'a>(&'a dyn BatchPolicy);

impl Policy for ErasedPolicy<'_> {
    type Scratch = ();

    fn state_dim(&self) -> usize {
        self.0.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.0.action_dim()
    }
    fn scratch(&self, _capacity: usize) {}
    fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64], _scratch: &mut ()) {
        self.0.act_batch(states, actions)
    }
}

/// One batch step's outputs, row-major, one entry (or row) per copy.
pub struct StepOutputs<'a> {
    /// The next states, `rows x state_dim`.
    pub next: &'a mut [f64],
    /// `r(s, a)` per row.
    pub reward: &'a mut [f64],
    /// `h(s')` per row.
    pub constraint: &'a mut [f64],
}

/// A plant's `f64` face for batches of copies, behind one object-safe trait.
pub trait BatchPlant: Send + Sync {
    /// Draws one initial state per row of `states` (`rows x state_dim`,
    /// row-major) from `initial`, in row order.
    fn sample_initial(&self, initial: &InitialDistribution, rng: &mut StreamRng, states: &mut [f64]);
    /// `h(s)` of every row of `states` into `constraint`.
    fn constraints(&self, states: &[f64], constraint: &mut [f64]);
    /// Steps the rows whose `active` entry is true, in row order, each
    /// drawing its noise from `rng` into the scratch `xi`: the next state,
    /// the reward and the constraint of the next state go to `out`. Rows
    /// not active are left as they are.
    fn step_batch(
        &self,
        rng: &mut StreamRng,
        states: &[f64],
        actions: &[f64],
        active: &[bool],
        xi: &mut [f64],
        out: StepOutputs<'_>,
    );
    /// `f`, `r`, `h` and their exact derivatives at `(s, a, xi)`.
    fn local_derivatives(&self, s: &[f64], a: &[f64], xi: &[f64]) -> LocalDerivatives;
    /// Both evaluation samples of `policy` with `settings`, on the same
    /// streams the CLI's `eval` uses.
    fn simulate_evaluation(
        &self,
        policy: &dyn BatchPolicy,
        config: &ExperimentConfig,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> Result<EvaluationSamples>;
}

impl<P: Plant> BatchPlant for Built<P> {
    fn sample_initial(&self, initial: &InitialDistribution, rng: &mut StreamRng, states: &mut [f64]) {
        for row in states.chunks_exact_mut(self.plant().state_dim()) {
            initial.sample(rng, row);
        }
    }

    fn constraints(&self, states: &[f64], constraint: &mut [f64]) {
        for (row, h) in states.chunks_exact(self.plant().state_dim()).zip(constraint) {
            *h = self.plant().constraint(row);
        }
    }

    fn step_batch(
        &self,
        rng: &mut StreamRng,
        states: &[f64],
        actions: &[f64],
        active: &[bool],
        xi: &mut [f64],
        out: StepOutputs<'_>,
    ) {
        let plant = self.plant();
        let (n, m) = (plant.state_dim(), plant.action_dim());
        let rows = states.chunks_exact(n).zip(actions.chunks_exact(m)).zip(out.next.chunks_exact_mut(n));
        for (i, ((s, a), next)) in rows.enumerate() {
            if !active[i] {
                continue;
            }
            plant.sample_noise(rng, xi);
            plant.step(s, a, xi, next);
            out.reward[i] = plant.reward(s, a);
            out.constraint[i] = plant.constraint(&next[..]);
        }
    }

    fn local_derivatives(&self, s: &[f64], a: &[f64], xi: &[f64]) -> LocalDerivatives {
        let mut workspace = JacobianWorkspace::new(self.plant());
        let mut out = workspace.new_local();
        workspace.local(self.plant(), s, a, xi, true, true, &mut out);
        out
    }

    fn simulate_evaluation(
        &self,
        policy: &dyn BatchPolicy,
        config: &ExperimentConfig,
        settings: &(SimulationSettings, SimulationSettings),
    ) -> Result<EvaluationSamples> {
        crate::run::simulate_evaluation(self.plant(), &ErasedPolicy(policy), config, settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::deploy;
    use ccrl_core::mlp::Mlp;
    use ccrl_core::policy::Actor;
    use ccrl_core::rng::{stream, Purpose};
    use ccrl_core::System;
    use ccrl_systems::CarFollowing;

    /// An actor seen only through [`BatchPolicy`].
    struct Opaque(Actor);

    impl BatchPolicy for Opaque {
        fn state_dim(&self) -> usize {
            self.0.state_dim()
        }
        fn action_dim(&self) -> usize {
            self.0.action_dim()
        }
        fn act_batch(&self, states: MatRef<'_, f64>, actions: &mut [f64]) {
            let mut scratch = self.0.scratch(states.nrows());
            Policy::act_batch(&self.0, states, actions, &mut scratch);
        }
    }

    fn config() -> ExperimentConfig {
        let text = r#"(
            name: "t", seed: 3, system: CarFollowing(()),
            initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
            algorithm: Ccac((delta: 0.1, trajectories: 16, horizon: 20, gamma: 0.98, eta: 10.0,
                weighting: Relative, actor_lr: Constant(1e-3), critic_lr: Constant(1e-3),
                stop: (max_iterations: 1))),
            evaluation: (trajectories: 300, reward_steps: 30, reward_trajectories: 50, chunk_size: 128),
        )"#;
        ExperimentConfig::parse(text, "test").unwrap()
    }

    #[test]
    fn an_erased_policy_is_evaluated_on_the_same_streams_as_the_deployed_controller() {
        let config = config();
        let plant = CarFollowing::paper();
        let actor = Actor::new(
            Mlp::new(&[3, 8, 1], ccrl_core::activation::Activation::Tanh, &mut stream(1, Purpose::Init, 0, 0)).unwrap(),
            plant.action_bounds().clone(),
        )
        .unwrap();
        let settings = crate::run::evaluation_settings(&config, None);
        let direct = deploy(&config, Some(actor.clone())).unwrap().simulate_evaluation(&config, &settings).unwrap();
        let erased = Built::new(plant).simulate_evaluation(&Opaque(actor), &config, &settings).unwrap();
        assert_eq!(direct, erased);
    }

    #[test]
    fn a_batch_step_matches_the_plant_and_skips_inactive_rows() {
        let plant = CarFollowing::paper();
        let built = Built::new(plant.clone());
        let states = [5.0, 6.0, 6.0, 4.0, 4.0, 3.0];
        let actions = [1.0, -2.0];
        let (mut next, mut reward, mut h, mut xi) = ([9.0; 6], [0.0; 2], [0.0; 2], [0.0; 1]);
        let mut rng = stream(0, Purpose::Other, 0, 0);
        let out = StepOutputs { next: &mut next, reward: &mut reward, constraint: &mut h };
        built.step_batch(&mut rng, &states, &actions, &[true, false], &mut xi, out);
        let mut again = stream(0, Purpose::Other, 0, 0);
        let mut noise = [0.0];
        plant.sample_noise(&mut again, &mut noise);
        let mut expected = [0.0; 3];
        plant.step(&states[..3], &actions[..1], &noise, &mut expected);
        assert_eq!(&next[..3], &expected);
        assert_eq!(reward[0], plant.reward(&states[..3], &actions[..1]));
        assert_eq!(h[0], plant.constraint(&expected[..]));
        assert_eq!(&next[3..], &[9.0; 3], "an inactive row is untouched");
    }
}
