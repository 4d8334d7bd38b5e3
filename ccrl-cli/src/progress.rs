//! The training progress bar.

use ccrl_algos::observer::{Observer, StopReason};
use ccrl_algos::record::IterationRecord;
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::{AtomicBool, Ordering};

/// Whether bars are drawn at all (an embedding front end may turn them off).
static SHOWN: AtomicBool = AtomicBool::new(true);

/// Turns the progress bars of later runs in this process on or off.
pub fn set_shown(shown: bool) {
    SHOWN.store(shown, Ordering::Relaxed);
}

/// Observer showing iteration, safe probability, reward estimate, the
/// method's headline value and ETA on standard error (hidden when it is
/// not a terminal).
pub struct Progress {
    bar: ProgressBar,
    delta: f64,
    headline: Option<(&'static str, &'static str)>,
}

impl Progress {
    /// A bar for a run with threshold `1 - delta`, showing the method value
    /// `headline` (column name, label) too.
    pub fn new(delta: f64, headline: Option<(&'static str, &'static str)>) -> Self {
        Self { bar: ProgressBar::hidden(), delta, headline }
    }
}

impl Observer for Progress {
    fn observe_init(&mut self, max_iterations: u64) -> ccrl_algos::Result<()> {
        if !SHOWN.load(Ordering::Relaxed) {
            return Ok(());
        }
        self.bar = ProgressBar::new(max_iterations);
        let style = ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} ETA {eta} | {msg}")
            .expect("the template is valid")
            .progress_chars("=> ");
        self.bar.set_style(style);
        Ok(())
    }

    fn observe_iter(&mut self, r: &IterationRecord) -> ccrl_algos::Result<()> {
        let mut message =
            format!("p_s {:.4} (target {:.4})  J_r {:.2}", r.safe_probability, 1.0 - self.delta, r.reward_objective);
        if let Some(v) = self.headline.and_then(|(name, label)| r.value(name).map(|v| (label, v))) {
            message.push_str(&format!("  {} {:.2}", v.0, v.1));
        }
        self.bar.set_message(message);
        self.bar.set_position(r.iteration + 1);
        Ok(())
    }

    fn observe_final(&mut self, _reason: StopReason, _records: &[IterationRecord]) -> ccrl_algos::Result<()> {
        self.bar.finish();
        Ok(())
    }
}
