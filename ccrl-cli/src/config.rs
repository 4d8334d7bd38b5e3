//! Experiment files: the RON form a user writes, and its validation.

use crate::plant_registry::PlantSpec;
use anyhow::{Context, Result};
use ccrl_algos::ccac_pi::CcacPiConfig;
use ccrl_algos::method::{Method, MethodInfo};
use ccrl_algos::methods::ccac::CcacMethod;
use ccrl_algos::methods::mfpd::MfpdMethod;
use ccrl_algos::methods::shield::ShieldMethod;
use ccrl_algos::methods::smpc::SmpcMethod;
use ccrl_core::initial::InitialDistribution;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One experiment: a plant, where it starts, an algorithm with all its
/// hyper-parameters, how to evaluate the result, and a seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name of the experiment; the default output folder is `results/<name>/`.
    pub name: String,
    /// Seed of every random stream (initialisation, training, evaluation).
    #[serde(default)]
    pub seed: u64,
    /// The plant, by registered name with its parameters.
    pub system: PlantSpec,
    /// Distribution of the initial state.
    pub initial: InitialDistribution,
    /// The training algorithm.
    pub algorithm: AlgorithmConfig,
    /// Monte Carlo evaluation after training.
    #[serde(default)]
    pub evaluation: EvaluationConfig,
    /// Save the full training state every this many iterations (and at the
    /// end), for `run --resume`.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
}

fn default_checkpoint_every() -> u64 {
    50
}

/// The name experiment files give the method in messages.
const ALGORITHM_FIELD: &str = "algorithm";

/// Work a front end does with the experiment's method, compiled for the
/// method's type: [`AlgorithmConfig::visit`] calls it with the method.
pub trait MethodVisitor {
    /// What the work returns.
    type Output;
    /// Does the work with `method`.
    fn visit<M: Method>(self, method: &M) -> Self::Output;
}

/// Declares the experiment schema's methods in one list: the checked
/// [`AlgorithmConfig`], the file form it is read from (presets included),
/// and the two ways to reach the method ([`AlgorithmConfig::info`],
/// [`AlgorithmConfig::visit`]). A new method is one more entry.
macro_rules! methods {
    (
        methods: { $( $(#[$doc:meta])* $variant:ident($method:ty), )* }
        presets: { $( $(#[$pdoc:meta])* $preset:ident($pconfig:ty) => $target:ident, )* }
    ) => {
        /// The algorithm, checked as the file is read.
        ///
        /// A preset (`CcacPi`) is expanded into the configuration it stands
        /// for, so the saved `experiment.ron` lists every setting.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(try_from = "AlgorithmFile")]
        pub enum AlgorithmConfig {
            $( $(#[$doc])* $variant($method), )*
        }

        /// [`AlgorithmConfig`] as a file may write it, presets included.
        #[derive(Deserialize)]
        enum AlgorithmFile {
            $( $variant(<$method as Method>::Config), )*
            $( $(#[$pdoc])* $preset($pconfig), )*
        }

        impl TryFrom<AlgorithmFile> for AlgorithmConfig {
            type Error = ccrl_algos::Error;
            fn try_from(file: AlgorithmFile) -> Result<Self, Self::Error> {
                Ok(match file {
                    $( AlgorithmFile::$variant(c) => Self::$variant(<$method>::check(c, ALGORITHM_FIELD)?), )*
                    $( AlgorithmFile::$preset(p) => Self::$target(Method::check(p.into(), ALGORITHM_FIELD)?), )*
                })
            }
        }

        impl AlgorithmConfig {
            /// The method's plant-independent facts.
            pub fn info(&self) -> &dyn MethodInfo {
                match self {
                    $( Self::$variant(m) => m, )*
                }
            }

            /// Runs `visitor` with the method, compiled for its type.
            pub fn visit<V: MethodVisitor>(&self, visitor: V) -> V::Output {
                match self {
                    $( Self::$variant(m) => visitor.visit(m), )*
                }
            }
        }
    };
}

methods! {
    methods: {
    /// Model-based actor-critic: CCAC with `penalty: Adaptive(..)` or
    /// `Lagrangian(..)`, the FWP baseline with `penalty: Fixed(w)`.
    Ccac(CcacMethod),
    /// The model-free primal-dual baseline.
    Mfpd(MfpdMethod),
    /// Stochastic-tube model predictive control: no training, a QP per step.
    Smpc(SmpcMethod),
    /// Safety shielding: an unconstrained policy trained by the model-based
    /// trainer, projected each step onto the actions a backup keeps safe.
    Shield(ShieldMethod),
    }
    presets: {
        /// CCAC-PI with its defaults; any field may be given.
        CcacPi(CcacPiConfig) => Ccac,
    }
}

impl AlgorithmConfig {
    /// The name reports use (`CCAC`, `FWP-20`, `MF-PD`).
    pub fn name(&self) -> String {
        self.info().name()
    }

    /// Whether the method trains a network (all but SMPC).
    pub fn trains(&self) -> bool {
        self.info().training().is_some()
    }

    /// `delta` of the chance constraint.
    pub fn delta(&self) -> f64 {
        self.info().delta()
    }

    /// Constraint horizon `N`.
    pub fn horizon(&self) -> usize {
        self.info().horizon()
    }

    /// Discount factor.
    pub fn gamma(&self) -> f64 {
        self.info().gamma()
    }

    /// The stopping rule of training (`None` for a method that does not
    /// train).
    pub fn stop(&self) -> Option<&ccrl_algos::executor::StopRule> {
        self.info().training().map(|t| &t.stop)
    }
}

/// How a trained policy is evaluated (SPEC section 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationConfig {
    /// Fresh trajectories for the safe probability.
    pub trajectories: usize,
    /// Steps of the joint constraint; `None` uses the algorithm's horizon N.
    pub horizon: Option<usize>,
    /// Steps of the long rollouts for the discounted reward.
    pub reward_steps: usize,
    /// Trajectories for the discounted reward.
    pub reward_trajectories: usize,
    /// Trajectories per parallel chunk.
    pub chunk_size: usize,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self { trajectories: 100_000, horizon: None, reward_steps: 500, reward_trajectories: 10_000, chunk_size: 1000 }
    }
}

impl ExperimentConfig {
    /// Parses RON text; `origin` names the file in messages, which carry the
    /// parser's line and column.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let config: Self = ron::Options::default()
            .from_str(text)
            .map_err(|e| anyhow::anyhow!("{origin}:{}:{}: {}", e.span.start.line, e.span.start.col, e.code))?;
        config.validate().with_context(|| format!("{origin}: invalid experiment"))?;
        Ok(config)
    }

    /// Reads and parses an experiment file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Checks everything the parser cannot: ranges, and that the parts fit
    /// the plant.
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() || self.name.contains(['/', '\\']) {
            anyhow::bail!("name: must be non-empty and contain no path separators, got {:?}", self.name);
        }
        let system = self.system.commands().context("system")?;
        self.initial.validate(system.state_dim()).context("initial")?;
        self.algorithm.info().check_plant(system.action_bounds(), ALGORITHM_FIELD)?;
        let e = &self.evaluation;
        for (field, v) in [
            ("evaluation.trajectories", e.trajectories),
            ("evaluation.reward_steps", e.reward_steps),
            ("evaluation.reward_trajectories", e.reward_trajectories),
            ("evaluation.chunk_size", e.chunk_size),
        ] {
            if v == 0 {
                anyhow::bail!("{field}: must be at least 1");
            }
        }
        if self.checkpoint_every == 0 {
            anyhow::bail!("checkpoint_every: must be at least 1");
        }
        if e.horizon == Some(0) {
            anyhow::bail!("evaluation.horizon: must be at least 1");
        }
        Ok(())
    }

    /// The experiment as RON text (what is saved next to the results).
    pub fn to_ron(&self) -> Result<String> {
        Ok(ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default())?)
    }
}
