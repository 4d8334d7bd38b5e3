//! Derivative checks a user runs after writing a plant: every num-dual
//! Jacobian, and any gradient with respect to the actor's parameters (a
//! method's whole-rollout gradient), against central finite differences.
//!
//! A `max`, `abs`, clamp or `if` on a state inside `step`, `reward` or
//! `constraint` makes the dual-number derivative differ from the function's
//! actual slope (or vanish); a bug in `step` that a hand-written derivative
//! would share cannot hide here, because the reference is the function
//! itself.

use crate::initial::InitialDistribution;
use crate::jacobian::JacobianWorkspace;
use crate::policy::Actor;
use crate::rng::{stream, Purpose};
use crate::{Result, System};
use faer::MatRef;
use rand::RngExt;

/// A point a plant is checked at: state, action and noise.
pub type Point = (Vec<f64>, Vec<f64>, Vec<f64>);

/// The largest disagreement found for one derivative.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckItem {
    /// Which derivative (`df/ds`, `grad J_r`, ...).
    pub name: String,
    /// Largest `|fd - exact| / max(|fd|, |exact|, 1)` over the samples.
    pub max_error: f64,
    /// Where it was largest, for the report.
    pub worst: String,
    /// Largest magnitude of the exact derivative compared. Near zero, the
    /// error is small whatever the code computes, and the check proves
    /// nothing.
    pub magnitude: f64,
}

fn error(fd: f64, exact: f64) -> f64 {
    let e = (fd - exact).abs() / fd.abs().max(exact.abs()).max(1.0);
    if e.is_nan() {
        f64::INFINITY
    } else {
        e
    }
}

fn record(item: &mut CheckItem, e: f64, exact: f64, at: impl FnOnce() -> String) {
    item.magnitude = item.magnitude.max(exact.abs());
    if e > item.max_error || (item.worst.is_empty() && e == item.max_error) {
        item.max_error = e;
        item.worst = at();
    }
}

fn item(name: &str) -> CheckItem {
    CheckItem { name: name.into(), max_error: 0.0, worst: String::new(), magnitude: 0.0 }
}

/// States, actions and noises at which to check a plant: `samples` states
/// from the initial distribution and along closed-loop trajectories of
/// `actor`, each with the actor's action and a uniform random action.
pub fn sample_points<S: System>(
    system: &S,
    initial: &InitialDistribution,
    actor: &Actor,
    samples: usize,
    seed: u64,
) -> Result<Vec<Point>> {
    initial.validate(system.state_dim())?;
    let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
    let mut rng = stream(seed, Purpose::Other, 0, 0);
    let mut scratch = actor.net.new_one_scratch();
    let mut points = Vec::new();
    let mut s = vec![0.0; n];
    let mut next = vec![0.0; n];
    let mut a = vec![0.0; m];
    let mut xi = vec![0.0; q];
    let bounds = system.action_bounds();
    while points.len() < samples {
        initial.sample(&mut rng, &mut s);
        for _ in 0..10 {
            actor.act_one(&s, &mut a, &mut scratch);
            system.sample_noise(&mut rng, &mut xi);
            let random: Vec<f64> =
                bounds.low().iter().zip(bounds.high()).map(|(l, h)| l + (h - l) * rng.random::<f64>()).collect();
            points.push((s.clone(), a.clone(), xi.clone()));
            points.push((s.clone(), random, xi.clone()));
            system.step(&s[..], &a[..], &xi[..], &mut next[..]);
            if next.iter().any(|v| !v.is_finite()) {
                break;
            }
            s.copy_from_slice(&next);
        }
    }
    points.truncate(samples);
    Ok(points)
}

/// Compares `df/ds`, `df/da`, `df/dxi`, `dr/ds`, `dr/da` and `dh/ds` from
/// dual numbers with central differences at every point.
pub fn check_jacobians<S: System>(system: &S, points: &[Point]) -> Vec<CheckItem> {
    let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
    let mut ws = JacobianWorkspace::new(system);
    let mut tr = ws.new_transition();
    let (mut rs, mut ra, mut hs) = (vec![0.0; n], vec![0.0; m], vec![0.0; n]);
    let mut items: Vec<CheckItem> =
        ["df/ds", "df/da", "df/dxi", "dr/ds", "dr/da", "dh/ds"].iter().map(|n| item(n)).collect();
    let mut fp = vec![0.0; n];
    let mut fm = vec![0.0; n];
    for (p, (s, a, xi)) in points.iter().enumerate() {
        ws.transition(system, s, a, xi, &mut tr);
        ws.reward(system, s, a, &mut rs, &mut ra);
        ws.constraint(system, s, &mut hs);
        let step = |x: f64| 1e-6 * x.abs().max(1.0);
        let bumped = |v: &[f64], j: usize, d: f64| {
            let mut w = v.to_vec();
            w[j] += d;
            w
        };
        for j in 0..n {
            let h = step(s[j]);
            let (sp, sm) = (bumped(s, j, h), bumped(s, j, -h));
            system.step(&sp[..], &a[..], &xi[..], &mut fp[..]);
            system.step(&sm[..], &a[..], &xi[..], &mut fm[..]);
            for i in 0..n {
                let e = error((fp[i] - fm[i]) / (2.0 * h), tr.fs[(i, j)]);
                record(&mut items[0], e, tr.fs[(i, j)], || {
                    format!("d f[{i}] / d s[{j}] at sample {p}, s = {s:?}, a = {a:?}")
                });
            }
            let fd = (system.reward(&sp[..], &a[..]) - system.reward(&sm[..], &a[..])) / (2.0 * h);
            record(&mut items[3], error(fd, rs[j]), rs[j], || format!("d r / d s[{j}] at s = {s:?}, a = {a:?}"));
            let fd = (system.constraint(&sp[..]) - system.constraint(&sm[..])) / (2.0 * h);
            record(&mut items[5], error(fd, hs[j]), hs[j], || format!("d h / d s[{j}] at s = {s:?}"));
        }
        for k in 0..m {
            let h = step(a[k]);
            let (ap, am) = (bumped(a, k, h), bumped(a, k, -h));
            system.step(&s[..], &ap[..], &xi[..], &mut fp[..]);
            system.step(&s[..], &am[..], &xi[..], &mut fm[..]);
            for i in 0..n {
                let e = error((fp[i] - fm[i]) / (2.0 * h), tr.fa[(i, k)]);
                record(&mut items[1], e, tr.fa[(i, k)], || format!("d f[{i}] / d a[{k}] at s = {s:?}, a = {a:?}"));
            }
            let fd = (system.reward(&s[..], &ap[..]) - system.reward(&s[..], &am[..])) / (2.0 * h);
            record(&mut items[4], error(fd, ra[k]), ra[k], || format!("d r / d a[{k}] at s = {s:?}, a = {a:?}"));
        }
        for l in 0..q {
            let h = step(xi[l]);
            let (xp, xm) = (bumped(xi, l, h), bumped(xi, l, -h));
            system.step(&s[..], &a[..], &xp[..], &mut fp[..]);
            system.step(&s[..], &a[..], &xm[..], &mut fm[..]);
            for i in 0..n {
                let e = error((fp[i] - fm[i]) / (2.0 * h), tr.fxi[(i, l)]);
                record(&mut items[2], e, tr.fxi[(i, l)], || {
                    format!("d f[{i}] / d xi[{l}] at s = {s:?}, a = {a:?}, xi = {xi:?}")
                });
            }
        }
    }
    items
}

/// Tests the plant's [`System::affine`] promise: for every part it declares
/// affine, its derivatives at every point against those at the origin,
/// where the rollout takes them once. Parts not declared are not listed.
pub fn check_affine<S: System>(system: &S, points: &[Point]) -> Vec<CheckItem> {
    let declared = system.affine();
    let (n, m, q) = (system.state_dim(), system.action_dim(), system.noise_dim());
    let mut ws = JacobianWorkspace::new(system);
    let mut origin = ws.new_local();
    let mut here = ws.new_local();
    ws.local(system, &vec![0.0; n], &vec![0.0; m], &vec![0.0; q], true, true, &mut origin);
    let mut items = Vec::new();
    let parts = [(declared.dynamics, "affine f"), (declared.reward, "affine r"), (declared.constraint, "affine h")];
    for (k, (_, name)) in parts.iter().enumerate().filter(|(_, (on, _))| *on) {
        let mut it = item(name);
        for (p, (s, a, xi)) in points.iter().enumerate() {
            ws.local(system, s, a, xi, true, true, &mut here);
            let mut pairs = Vec::new();
            match k {
                0 => {
                    matrix_pairs(origin.fs.as_ref(), here.fs.as_ref(), &mut pairs);
                    matrix_pairs(origin.fa.as_ref(), here.fa.as_ref(), &mut pairs);
                }
                1 => pairs.extend(origin.rs.iter().chain(&origin.ra).zip(here.rs.iter().chain(&here.ra))),
                _ => pairs.extend(origin.hs.iter().zip(&here.hs)),
            }
            for (&at_origin, &at_point) in pairs {
                record(&mut it, error(at_point, at_origin), at_origin, || {
                    format!("{name}: a derivative differs from the origin's at sample {p}, s = {s:?}, a = {a:?}")
                });
            }
        }
        items.push(it);
    }
    items
}

fn matrix_pairs<'a>(x: MatRef<'a, f64>, y: MatRef<'a, f64>, out: &mut Vec<(&'a f64, &'a f64)>) {
    for j in 0..x.ncols() {
        for i in 0..x.nrows() {
            out.push((x.get(i, j), y.get(i, j)));
        }
    }
}

/// Compares exact gradients with (Richardson extrapolated) central
/// differences of the objectives along `directions` random directions of
/// the actor's parameters: `gradients[k]` is named `gradients[k].0` and is
/// the gradient of the `k`-th value `objectives` returns. Where a ReLU kink
/// falls inside the step, the better of the two one-sided differences is
/// used (an adjoint gradient is the slope of the piece the parameters lie
/// on).
pub fn check_directional_derivatives(
    actor: &Actor,
    gradients: &[(&str, &[f64])],
    mut objectives: impl FnMut(&Actor) -> Result<Vec<f64>>,
    directions: usize,
    seed: u64,
) -> Result<Vec<CheckItem>> {
    let mut items: Vec<CheckItem> = gradients.iter().map(|(name, _)| item(name)).collect();
    let mut rng = stream(seed, Purpose::Other, 1, 0);
    let h = 1e-6;
    for d in 0..directions {
        let dir: Vec<f64> = (0..actor.net.num_params()).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let mut shifted = |step: f64| {
            let mut a = actor.clone();
            for (p, v) in a.net.params_mut().iter_mut().zip(&dir) {
                *p += step * v;
            }
            objectives(&a)
        };
        let (zero, plus, minus) = (shifted(0.0)?, shifted(h)?, shifted(-h)?);
        let (half_plus, half_minus) = (shifted(h / 2.0)?, shifted(-h / 2.0)?);
        for (k, (_, grad)) in gradients.iter().enumerate() {
            let exact: f64 = grad.iter().zip(&dir).map(|(g, v)| g * v).sum();
            // Richardson extrapolation of two central differences cancels
            // their h^2 error, which unstable plants amplify over N steps.
            let (wide, narrow) = ((plus[k] - minus[k]) / (2.0 * h), (half_plus[k] - half_minus[k]) / h);
            let central = error((4.0 * narrow - wide) / 3.0, exact);
            let one_sided = error((plus[k] - zero[k]) / h, exact).min(error((zero[k] - minus[k]) / h, exact));
            // One-sided differences carry an O(h) error, so they stand in
            // only when the central one is clearly spoiled by a kink.
            let e = if central > 1e-4 && one_sided < 1e-4 { one_sided } else { central };
            record(&mut items[k], e, exact, || format!("random direction {d}"));
        }
    }
    Ok(items)
}
