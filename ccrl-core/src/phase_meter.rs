//! A meter on where a training iteration spends its time, for benchmarks
//! (`ccrl-cli bench --training`); the products have their own meter,
//! [`crate::product_meter`].
//!
//! Code marks a span with [`span`]; the returned guard adds the span's
//! duration to its phase when dropped. Time is summed over threads, so a
//! phase that runs on two threads for a second counts two seconds. The
//! meter is off unless [`start`] switches it on, and then a span costs one
//! relaxed atomic load. Spans of one phase must not nest, or their time is
//! counted twice.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

/// The phases an iteration's time is split into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Phase {
    /// The networks' batched passes, products included.
    Network,
    /// The plant's steps, rewards and constraints, their Jacobians, and the
    /// adjoint's step through them.
    Plant,
    /// The critic's passes and its fit, products included.
    Critic,
    /// Both optimiser steps.
    Optimiser,
    /// Wall time of the parallel regions, on the thread that starts them:
    /// what is not in them is serial.
    Parallel,
    /// The networks' element-wise passes, inside [`Phase::Network`] and
    /// [`Phase::Critic`]: bias and activation, slopes and bias sums, the
    /// squash, conversions between number types, and the tape copies.
    Elementwise,
}

impl Phase {
    /// Every phase, in the order they are reported.
    pub const ALL: [Phase; 6] =
        [Phase::Network, Phase::Plant, Phase::Critic, Phase::Optimiser, Phase::Parallel, Phase::Elementwise];

    fn index(self) -> usize {
        self as usize
    }
}

static ON: AtomicBool = AtomicBool::new(false);
static NANOS: [AtomicU64; Phase::ALL.len()] = [const { AtomicU64::new(0) }; Phase::ALL.len()];

/// Seconds per phase between [`start`] and [`stop`], summed over threads.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTally {
    seconds: [f64; Phase::ALL.len()],
}

impl PhaseTally {
    /// Seconds spent in `phase`.
    pub fn seconds(&self, phase: Phase) -> f64 {
        self.seconds[phase.index()]
    }
}

/// Clears the tally and switches the meter on.
pub fn start() {
    NANOS.iter().for_each(|n| n.store(0, Ordering::SeqCst));
    ON.store(true, Ordering::SeqCst);
}

/// Switches the meter off and returns what it measured since [`start`].
pub fn stop() -> PhaseTally {
    ON.store(false, Ordering::SeqCst);
    let mut seconds = [0.0; Phase::ALL.len()];
    for (s, n) in seconds.iter_mut().zip(&NANOS) {
        *s = n.load(Ordering::SeqCst) as f64 * 1e-9;
    }
    PhaseTally { seconds }
}

/// A running span; its time goes to its phase when it is dropped.
#[must_use = "a span measures until it is dropped"]
pub struct Span {
    open: Option<(Phase, Instant)>,
}

/// Opens a span of `phase` (inert while the meter is off).
#[inline]
pub fn span(phase: Phase) -> Span {
    Span { open: ON.load(Ordering::Relaxed).then(|| (phase, Instant::now())) }
}

impl Drop for Span {
    #[inline]
    fn drop(&mut self) {
        if let Some((phase, start)) = self.open {
            NANOS[phase.index()].fetch_add(start.elapsed().as_nanos() as u64, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_count_only_while_the_meter_is_on() {
        let busy = || {
            let t = Instant::now();
            while t.elapsed().as_micros() < 300 {}
        };
        {
            let _s = span(Phase::Optimiser);
            busy();
        }
        start();
        {
            let _s = span(Phase::Optimiser);
            busy();
        }
        let tally = stop();
        {
            let _s = span(Phase::Optimiser);
            busy();
        }
        // One 300 µs span was on; the off ones add nothing (a second
        // counted span would pass 600 µs only if the machine stalled).
        let t = tally.seconds(Phase::Optimiser);
        assert!(t >= 300e-6, "{t}");
        assert_eq!(stop().seconds(Phase::Optimiser), t);
    }
}
