//! What a plant may promise about the shape of its functions, so that
//! derivatives which cannot change from step to step are taken once.
//!
//! The adjoint pass needs `df/ds`, `df/da`, `dr/ds`, `dr/da` and `dh/ds`
//! at every step of every trajectory, one dual-number pass per input
//! direction. Where a function is affine its derivatives are the same
//! everywhere, and evaluating them per step is wasted work: the rollout
//! takes them once, at the origin, and reads the constraint's value from
//! the forward pass. The promise is the plant's to keep; `ccrl-cli check`
//! tests it ([`crate::check::check_affine`]).

/// Which of a plant's functions are affine in all their inputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AffineParts {
    /// `f(s, a, xi)` is affine in `(s, a, xi)`.
    pub dynamics: bool,
    /// `r(s, a)` is affine in `(s, a)`.
    pub reward: bool,
    /// `h(s)` is affine in `s`.
    pub constraint: bool,
}

impl AffineParts {
    /// No promise: every derivative is evaluated where it is needed.
    pub const NONE: Self = Self { dynamics: false, reward: false, constraint: false };
    /// Dynamics, reward and constraint all affine.
    pub const ALL: Self = Self { dynamics: true, reward: true, constraint: true };
}
