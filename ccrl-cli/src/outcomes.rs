//! `outcomes.csv`: every evaluation trajectory of a run, with its initial
//! state, whether it stayed safe and its discounted return.
//!
//! The summary holds only totals. Comparing two methods on the same
//! initial states and noise (paired differences) and breaking the safe
//! probability down by region of the initial box both need the
//! trajectories themselves; the report reads them from here.

use anyhow::{Context, Result};
use ccrl_core::evaluation::{Sample, TrajectoryOutcome};
use std::path::Path;

/// File name in a run folder.
pub const OUTCOMES_FILE: &str = "outcomes.csv";

/// The two evaluation samples of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationSamples {
    /// The joint-constraint sample (N steps).
    pub safety: Sample,
    /// The long-rollout reward sample.
    pub reward: Sample,
}

const KINDS: [&str; 2] = ["safety", "reward"];

/// Writes both samples of a run with state dimension `n`.
pub fn write(path: &Path, samples: &EvaluationSamples, n: usize) -> Result<()> {
    let mut bytes = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut bytes);
        let mut header: Vec<String> = ["sample", "trajectory", "safe", "discounted_return"].map(String::from).to_vec();
        header.extend((0..n).map(|j| format!("s0_{j}")));
        w.write_record(&header)?;
        for (kind, sample) in KINDS.iter().zip([&samples.safety, &samples.reward]) {
            for (i, (o, s0)) in sample.outcomes.iter().zip(sample.initial_states.chunks_exact(n)).enumerate() {
                let mut row = vec![kind.to_string(), i.to_string(), u8::from(o.safe).to_string()];
                // `{:?}` prints f64 in the shortest form that reads back exactly.
                row.push(format!("{:?}", o.discounted_return));
                row.extend(s0.iter().map(|v| format!("{v:?}")));
                w.write_record(&row)?;
            }
        }
        w.flush()?;
    }
    crate::files::write_atomic(path, &bytes)
}

/// Reads the samples back; `n` is the plant's state dimension.
pub fn read(path: &Path, n: usize) -> Result<EvaluationSamples> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("cannot open {}", path.display()))?;
    let width = r.headers().with_context(|| format!("{}: no header", path.display()))?.len();
    if width != 4 + n {
        anyhow::bail!("{}: expected {} columns for a plant of {n} states, got {width}", path.display(), 4 + n);
    }
    let empty = || Sample { outcomes: Vec::new(), initial_states: Vec::new() };
    let mut samples = EvaluationSamples { safety: empty(), reward: empty() };
    for (line, record) in r.records().enumerate() {
        let record = record.with_context(|| format!("{}: record {}", path.display(), line + 1))?;
        let at = |k: usize| -> Result<f64> {
            record[k].parse().with_context(|| format!("{}:{}: column {k} is not a number", path.display(), line + 2))
        };
        let sample = match &record[0] {
            "safety" => &mut samples.safety,
            "reward" => &mut samples.reward,
            other => anyhow::bail!("{}:{}: unknown sample {other:?}", path.display(), line + 2),
        };
        sample.outcomes.push(TrajectoryOutcome { safe: &record[2] == "1", discounted_return: at(3)? });
        for k in 4..4 + n {
            sample.initial_states.push(at(k)?);
        }
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_exactly() {
        let sample = |k: f64| Sample {
            outcomes: vec![
                TrajectoryOutcome { safe: true, discounted_return: 0.1 + k },
                TrajectoryOutcome { safe: false, discounted_return: -1.0 / 3.0 },
            ],
            initial_states: vec![1.0, 2.5, 1e-17, k],
        };
        let samples = EvaluationSamples { safety: sample(0.0), reward: sample(7.0) };
        let dir = std::env::temp_dir().join(format!("ccrl-outcomes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(OUTCOMES_FILE);
        write(&path, &samples, 2).unwrap();
        assert_eq!(read(&path, 2).unwrap(), samples);
        assert!(read(&path, 3).unwrap_err().to_string().contains("expected 7 columns"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
