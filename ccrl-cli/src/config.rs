//! Experiment files: the RON form a user writes, and its validation.

use crate::plant_registry::PlantSpec;
use anyhow::{Context, Result};
use ccrl_algos::ccac::CcacConfig;
use ccrl_algos::ccac_pi::CcacPiConfig;
use ccrl_algos::mfpd::MfpdConfig;
use ccrl_algos::penalty::PenaltyRule;
use ccrl_algos::shield::ShieldConfig;
use ccrl_algos::smpc::SmpcConfig;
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

/// The algorithm and its settings.
///
/// A preset (`CcacPi`) is expanded into the configuration it stands for as
/// the file is read, so the saved `experiment.ron` lists every setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "AlgorithmFile")]
pub enum AlgorithmConfig {
    /// Model-based actor-critic: CCAC with `penalty: Adaptive(..)`, the FWP
    /// baseline with `penalty: Fixed(w)`.
    Ccac(CcacConfig),
    /// The model-free primal-dual baseline.
    Mfpd(MfpdConfig),
    /// Stochastic-tube model predictive control: no training, a QP per step.
    Smpc(SmpcConfig),
    /// Safety shielding: an unconstrained policy trained by the model-based
    /// trainer, projected each step onto the actions a backup keeps safe.
    Shield(ShieldExperiment),
}

/// [`AlgorithmConfig`] as a file may write it, presets included.
#[derive(Deserialize)]
enum AlgorithmFile {
    Ccac(CcacConfig),
    /// CCAC-PI with its defaults; any field may be given.
    CcacPi(CcacPiConfig),
    Mfpd(MfpdConfig),
    Smpc(SmpcConfig),
    Shield(ShieldExperiment),
}

impl From<AlgorithmFile> for AlgorithmConfig {
    fn from(file: AlgorithmFile) -> Self {
        match file {
            AlgorithmFile::Ccac(c) => AlgorithmConfig::Ccac(c),
            AlgorithmFile::CcacPi(p) => AlgorithmConfig::Ccac(p.into()),
            AlgorithmFile::Mfpd(c) => AlgorithmConfig::Mfpd(c),
            AlgorithmFile::Smpc(c) => AlgorithmConfig::Smpc(c),
            AlgorithmFile::Shield(c) => AlgorithmConfig::Shield(c),
        }
    }
}

/// The shielding method: how its unconstrained policy is trained and how
/// it is shielded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShieldExperiment {
    /// The model-based trainer's settings; its penalty must be `Fixed(0.0)`
    /// (the policy ignores the constraint, the shield enforces it). Its
    /// `delta` is the shield's risk.
    pub policy: CcacConfig,
    /// The projection.
    #[serde(default)]
    pub shield: ShieldConfig,
    /// A constant backup action; by default the action bound that most
    /// reduces `h` from the centre of the initial distribution (full
    /// braking on car-following).
    #[serde(default)]
    pub backup: Option<Vec<f64>>,
}

impl AlgorithmConfig {
    /// The name reports use (`CCAC`, `FWP-20`, `MF-PD`).
    pub fn name(&self) -> String {
        match self {
            AlgorithmConfig::Ccac(c) => c.penalty.method_name(),
            AlgorithmConfig::Mfpd(_) => "MF-PD".into(),
            AlgorithmConfig::Smpc(_) => "SMPC".into(),
            AlgorithmConfig::Shield(_) => "shielding".into(),
        }
    }

    /// Whether the method trains a network (all but SMPC).
    pub fn trains(&self) -> bool {
        !matches!(self, AlgorithmConfig::Smpc(_))
    }

    /// `delta` of the chance constraint.
    pub fn delta(&self) -> f64 {
        match self {
            AlgorithmConfig::Ccac(c) => c.delta,
            AlgorithmConfig::Mfpd(c) => c.delta,
            AlgorithmConfig::Smpc(c) => c.delta,
            AlgorithmConfig::Shield(c) => c.policy.delta,
        }
    }

    /// Constraint horizon `N`.
    pub fn horizon(&self) -> usize {
        match self {
            AlgorithmConfig::Ccac(c) => c.horizon,
            AlgorithmConfig::Mfpd(c) => c.horizon,
            AlgorithmConfig::Smpc(c) => c.horizon,
            AlgorithmConfig::Shield(c) => c.policy.horizon,
        }
    }

    /// Discount factor.
    pub fn gamma(&self) -> f64 {
        match self {
            AlgorithmConfig::Ccac(c) => c.gamma,
            AlgorithmConfig::Mfpd(c) => c.gamma,
            AlgorithmConfig::Smpc(c) => c.gamma,
            AlgorithmConfig::Shield(c) => c.policy.gamma,
        }
    }

    /// The stopping rule of training (`None` for SMPC, which does not train).
    pub fn stop(&self) -> Option<&ccrl_algos::executor::StopRule> {
        match self {
            AlgorithmConfig::Ccac(c) => Some(&c.stop),
            AlgorithmConfig::Mfpd(c) => Some(&c.stop),
            AlgorithmConfig::Smpc(_) => None,
            AlgorithmConfig::Shield(c) => Some(&c.policy.stop),
        }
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
        match &self.algorithm {
            AlgorithmConfig::Ccac(c) => c.validate("algorithm")?,
            AlgorithmConfig::Mfpd(c) => c.validate("algorithm")?,
            AlgorithmConfig::Smpc(c) => c.validate("algorithm")?,
            AlgorithmConfig::Shield(c) => {
                c.policy.validate("algorithm.policy")?;
                if c.policy.penalty != PenaltyRule::Fixed(0.0) {
                    anyhow::bail!(
                        "algorithm.policy.penalty: the shielded policy is trained without the constraint; use Fixed(0.0)"
                    );
                }
                c.shield.validate("algorithm.shield")?;
                if let Some(b) = &c.backup {
                    if !system.action_bounds().contains(b) {
                        anyhow::bail!(
                            "algorithm.backup: {b:?} must have {} components inside the action bounds",
                            system.action_dim()
                        );
                    }
                }
            }
        }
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
