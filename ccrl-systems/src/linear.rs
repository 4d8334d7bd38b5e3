//! A linear Gaussian plant defined entirely by its matrices, so an
//! experiment file can describe a new plant without any Rust:
//!
//! ```text
//! s' = A s + B a + D xi,         xi ~ N(0, I), optionally truncated to (-t, t)
//! r  = q.s + p.a + s'Qs + a'Ra   (linear and/or quadratic)
//! h  = c.s - d                   (safe where h < 0)
//! ```
//!
//! One constraint row: the joint chance constraint of CCAC is on one
//! function `h`. Several half-planes can be combined by the user into one
//! smooth `h` in a Rust plant; a single row keeps this plant exactly linear.

use ccrl_core::affine::AffineParts;
use ccrl_core::bounds::ActionBounds;
use ccrl_core::noise::{standard_normal, TruncatedNormal};
use ccrl_core::noise_density::NoiseDensity;
use ccrl_core::{Error, Plant, Real, Result, System};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The plant as an experiment file writes it; matrices are lists of rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearGaussianParams {
    /// `A`, `n x n`.
    pub a: Vec<Vec<f64>>,
    /// `B`, `n x m`.
    pub b: Vec<Vec<f64>>,
    /// `D`, `n x q`.
    pub d: Vec<Vec<f64>>,
    /// Truncation `t` of every noise component to `(-t, t)`; none by default.
    #[serde(default)]
    pub noise_truncation: Option<f64>,
    /// Reward terms.
    pub reward: LinearReward,
    /// Constraint `h(s) = c.s - d`.
    pub constraint: HalfPlane,
    /// Lower action bounds (length m).
    pub action_low: Vec<f64>,
    /// Upper action bounds (length m).
    pub action_high: Vec<f64>,
}

/// `r(s, a) = state.s + action.a + s' state_quadratic s + a' action_quadratic a`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinearReward {
    /// `q` (length n); empty means zero.
    pub state: Vec<f64>,
    /// `p` (length m); empty means zero.
    pub action: Vec<f64>,
    /// `Q` (`n x n`), if any.
    pub state_quadratic: Option<Vec<Vec<f64>>>,
    /// `R` (`m x m`), if any.
    pub action_quadratic: Option<Vec<Vec<f64>>>,
}

/// `h(s) = c.s - d`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HalfPlane {
    /// `c` (length n).
    pub c: Vec<f64>,
    /// `d`.
    pub d: f64,
}

/// The built plant, matrices flattened row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearGaussian {
    n: usize,
    m: usize,
    q: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    d: Vec<f64>,
    reward_s: Vec<f64>,
    reward_a: Vec<f64>,
    quad_s: Option<Vec<f64>>,
    quad_a: Option<Vec<f64>>,
    c: Vec<f64>,
    offset: f64,
    noise: Option<TruncatedNormal>,
    bounds: ActionBounds,
}

/// Flattens `rows` after checking it is `rows x cols`; `field` names it.
fn matrix(field: &str, m: &[Vec<f64>], rows: usize, cols: Option<usize>) -> Result<(Vec<f64>, usize)> {
    if m.len() != rows {
        return Err(Error::out_of_range(field, format!("expected {rows} rows, got {}", m.len())));
    }
    let cols = cols.unwrap_or_else(|| m.first().map_or(0, |r| r.len()));
    let mut flat = Vec::with_capacity(rows * cols);
    for (i, row) in m.iter().enumerate() {
        if row.len() != cols {
            return Err(Error::out_of_range(
                format!("{field}[{i}]"),
                format!("expected {cols} columns, got {}", row.len()),
            ));
        }
        if let Some(j) = row.iter().position(|x| !x.is_finite()) {
            return Err(Error::out_of_range(format!("{field}[{i}][{j}]"), "must be finite"));
        }
        flat.extend_from_slice(row);
    }
    Ok((flat, cols))
}

fn vector(field: &str, v: &[f64], len: usize, empty_is_zero: bool) -> Result<Vec<f64>> {
    if v.is_empty() && empty_is_zero {
        return Ok(vec![0.0; len]);
    }
    if v.len() != len {
        return Err(Error::out_of_range(field, format!("expected length {len}, got {}", v.len())));
    }
    if let Some(j) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::out_of_range(format!("{field}[{j}]"), "must be finite"));
    }
    Ok(v.to_vec())
}

impl LinearGaussian {
    /// Builds and checks the plant; every shape error names the field and
    /// the expected shape.
    pub fn new(p: &LinearGaussianParams) -> Result<Self> {
        let n = p.a.len();
        if n == 0 {
            return Err(Error::out_of_range("linear_gaussian.a", "needs at least one row"));
        }
        let (a, _) = matrix("linear_gaussian.a", &p.a, n, Some(n))?;
        let (b, m) = matrix("linear_gaussian.b", &p.b, n, None)?;
        let (d, q) = matrix("linear_gaussian.d", &p.d, n, None)?;
        if m == 0 {
            return Err(Error::out_of_range("linear_gaussian.b", "needs at least one column (one action)"));
        }
        let reward_s = vector("linear_gaussian.reward.state", &p.reward.state, n, true)?;
        let reward_a = vector("linear_gaussian.reward.action", &p.reward.action, m, true)?;
        let quad_s = p
            .reward
            .state_quadratic
            .as_ref()
            .map(|qm| matrix("linear_gaussian.reward.state_quadratic", qm, n, Some(n)))
            .transpose()?
            .map(|x| x.0);
        let quad_a = p
            .reward
            .action_quadratic
            .as_ref()
            .map(|r| matrix("linear_gaussian.reward.action_quadratic", r, m, Some(m)))
            .transpose()?
            .map(|x| x.0);
        let c = vector("linear_gaussian.constraint.c", &p.constraint.c, n, false)?;
        if !p.constraint.d.is_finite() {
            return Err(Error::out_of_range("linear_gaussian.constraint.d", "must be finite"));
        }
        let low = vector("linear_gaussian.action_low", &p.action_low, m, false)?;
        let high = vector("linear_gaussian.action_high", &p.action_high, m, false)?;
        let bounds = ActionBounds::new(low, high)
            .map_err(|e| Error::out_of_range("linear_gaussian.action_low/action_high", e.to_string()))?;
        let noise = p
            .noise_truncation
            .map(|t| {
                TruncatedNormal::new(-t, t)
                    .map_err(|e| Error::out_of_range("linear_gaussian.noise_truncation", e.to_string()))
            })
            .transpose()?;
        Ok(Self { n, m, q, a, b, d, reward_s, reward_a, quad_s, quad_a, c, offset: p.constraint.d, noise, bounds })
    }
}

fn quadratic<D: Real>(x: &[D], m: &[f64]) -> D {
    let k = x.len();
    let mut total = D::from(0.0);
    for i in 0..k {
        for j in 0..k {
            total += x[i] * x[j] * m[i * k + j];
        }
    }
    total
}

impl Plant for LinearGaussian {
    type Params = LinearGaussianParams;

    fn from_params(params: &LinearGaussianParams) -> Result<Self> {
        Self::new(params)
    }
}

impl System for LinearGaussian {
    fn state_dim(&self) -> usize {
        self.n
    }

    fn action_dim(&self) -> usize {
        self.m
    }

    fn noise_dim(&self) -> usize {
        self.q
    }

    fn action_bounds(&self) -> &ActionBounds {
        &self.bounds
    }

    #[inline]
    fn step<D: Real>(&self, s: &[D], a: &[D], xi: &[D], next: &mut [D]) {
        for (i, out) in next.iter_mut().enumerate().take(self.n) {
            let mut v = D::from(0.0);
            for (j, sj) in s.iter().enumerate() {
                v += *sj * self.a[i * self.n + j];
            }
            for (k, ak) in a.iter().enumerate() {
                v += *ak * self.b[i * self.m + k];
            }
            for (l, xl) in xi.iter().enumerate() {
                v += *xl * self.d[i * self.q + l];
            }
            *out = v;
        }
    }

    #[inline]
    fn reward<D: Real>(&self, s: &[D], a: &[D]) -> D {
        let mut r = D::from(0.0);
        for (x, w) in s.iter().zip(&self.reward_s) {
            r += *x * *w;
        }
        for (x, w) in a.iter().zip(&self.reward_a) {
            r += *x * *w;
        }
        if let Some(qm) = &self.quad_s {
            r += quadratic(s, qm);
        }
        if let Some(rm) = &self.quad_a {
            r += quadratic(a, rm);
        }
        r
    }

    #[inline]
    fn constraint<D: Real>(&self, s: &[D]) -> D {
        let mut h = D::from(-self.offset);
        for (x, w) in s.iter().zip(&self.c) {
            h += *x * *w;
        }
        h
    }

    fn sample_noise<R: Rng + ?Sized>(&self, rng: &mut R, xi: &mut [f64]) {
        for x in xi {
            *x = match &self.noise {
                Some(t) => t.sample(rng),
                None => standard_normal(rng),
            };
        }
    }

    fn noise_density(&self) -> Option<NoiseDensity> {
        Some(self.noise.map_or(NoiseDensity::StandardNormal, NoiseDensity::Truncated))
    }

    fn noise_covariance(&self) -> Option<Vec<f64>> {
        let v = self.noise.as_ref().map_or(1.0, TruncatedNormal::variance);
        let q = self.q;
        Some((0..q * q).map(|k| if k % (q + 1) == 0 { v } else { 0.0 }).collect())
    }

    fn affine(&self) -> AffineParts {
        AffineParts { dynamics: true, reward: self.quad_s.is_none() && self.quad_a.is_none(), constraint: true }
    }
}
