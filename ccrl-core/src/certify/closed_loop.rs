//! One closed-loop trajectory from a given start and noise sequence: the
//! single simulation primitive every estimator is built on.

use crate::policy::Policy;
use crate::System;

/// What one trajectory showed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryScore {
    /// `max_{t in 1..=N} h(s_t)`; failure is `max_h >= 0`. Infinite when
    /// the controller or plant broke down.
    pub max_h: f64,
    /// The controller returned a non-finite action, or the plant a
    /// non-finite state, at some step.
    pub broke_down: bool,
}

impl TrajectoryScore {
    /// Whether the trajectory failed (a breakdown counts as failure).
    pub fn failed(&self) -> bool {
        self.max_h >= 0.0
    }
}

/// A controller on a plant with its buffers, ready to simulate
/// trajectories one at a time.
pub struct ClosedLoop<'a, S: System, P: Policy> {
    system: &'a S,
    policy: &'a P,
    horizon: usize,
    scratch: P::Scratch,
    state: Vec<f64>,
    action: Vec<f64>,
    next: Vec<f64>,
}

impl<'a, S: System, P: Policy> ClosedLoop<'a, S, P> {
    /// Buffers for `policy` on `system` over `horizon` steps (dimensions
    /// checked by the caller).
    pub fn new(system: &'a S, policy: &'a P, horizon: usize) -> Self {
        Self {
            system,
            policy,
            horizon,
            scratch: policy.scratch(1),
            state: vec![0.0; system.state_dim()],
            action: vec![0.0; system.action_dim()],
            next: vec![0.0; system.state_dim()],
        }
    }

    /// The plant.
    pub fn system(&self) -> &S {
        self.system
    }

    /// Steps per trajectory.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Simulates the horizon from `start` as a new episode, with `noise`
    /// holding `horizon * q` values. When given, `running_max[t]` receives
    /// `max_{j <= t} h(s_{j+1})`.
    pub fn run(&mut self, start: &[f64], noise: &[f64], mut running_max: Option<&mut [f64]>) -> TrajectoryScore {
        let q = self.system.noise_dim();
        self.state.copy_from_slice(start);
        self.policy.start_episodes(&mut self.scratch, 1);
        let mut score = TrajectoryScore { max_h: f64::NEG_INFINITY, broke_down: false };
        for t in 0..self.horizon {
            if !score.broke_down {
                self.policy.act_one(&self.state, &mut self.action, &mut self.scratch);
                let xi = &noise[t * q..(t + 1) * q];
                self.system.step(&self.state, &self.action, xi, &mut self.next);
                let h = self.system.constraint(&self.next);
                if !h.is_finite() || self.action.iter().chain(&self.next).any(|x| !x.is_finite()) {
                    score = TrajectoryScore { max_h: f64::INFINITY, broke_down: true };
                } else {
                    score.max_h = score.max_h.max(h);
                }
                std::mem::swap(&mut self.state, &mut self.next);
            }
            if let Some(m) = running_max.as_deref_mut() {
                m[t] = score.max_h;
            }
        }
        score
    }
}

/// Checks that `policy` and `initial` fit `system` and that the settings
/// are valid, before any estimator allocates.
pub fn check_inputs<S: System, P: Policy>(
    system: &S,
    policy: &P,
    initial: &crate::initial::InitialDistribution,
    settings: &super::CertifySettings,
) -> crate::Result<()> {
    let n = system.state_dim();
    crate::Error::check_dim("policy state dimension", n, policy.state_dim())?;
    crate::Error::check_dim("policy action dimension", system.action_dim(), policy.action_dim())?;
    initial.validate(n)?;
    settings.validate()?;
    let per_trajectory = settings.horizon.saturating_mul(system.noise_dim().max(1));
    if per_trajectory > MAX_NOISE_VALUES {
        return Err(crate::Error::out_of_range(
            "certify.horizon",
            format!(
                "{} steps of {} noise values exceed {MAX_NOISE_VALUES} values per trajectory",
                settings.horizon,
                system.noise_dim()
            ),
        ));
    }
    Ok(())
}

/// Most noise values one stored trajectory may hold (splitting keeps one
/// sequence per particle).
pub const MAX_NOISE_VALUES: usize = 1 << 20;
