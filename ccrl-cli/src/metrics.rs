//! `metrics.csv`: one row per training iteration, written as training goes
//! so an interrupted run keeps every finished iteration.

use ccrl_algos::observer::Observer;
use ccrl_algos::record::IterationRecord;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

/// Column names of `metrics.csv`, in order.
pub const COLUMNS: [&str; 11] = [
    "iteration",
    "wall_seconds",
    "safe_probability",
    "reward_objective",
    "constraint_objective",
    "penalty_factor",
    "penalty_weight",
    "critic_loss",
    "actor_lr",
    "critic_lr",
    "update_size",
];

/// Observer that appends every iteration to a CSV file.
pub struct MetricsCsv {
    out: BufWriter<File>,
    path: String,
}

impl MetricsCsv {
    /// Creates (truncates) the file and writes the header.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file = File::create(path).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))?;
        let mut out = BufWriter::new(file);
        writeln!(out, "{}", COLUMNS.join(","))?;
        Ok(Self { out, path: path.display().to_string() })
    }

    fn write(&mut self, r: &IterationRecord) -> std::io::Result<()> {
        // `{:?}` prints f64 in the shortest form that reads back exactly.
        writeln!(
            self.out,
            "{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}",
            r.iteration,
            r.wall_seconds,
            r.safe_probability,
            r.reward_objective,
            r.constraint_objective,
            r.penalty_factor,
            r.penalty_weight,
            r.critic_loss,
            r.actor_lr,
            r.critic_lr,
            r.update_size
        )?;
        self.out.flush()
    }
}

impl Observer for MetricsCsv {
    fn observe_iter(&mut self, record: &IterationRecord) -> ccrl_algos::Result<()> {
        self.write(record).map_err(|e| ccrl_algos::Error::Observer(format!("writing {}: {e}", self.path)))
    }
}

/// Reads a `metrics.csv` back into records.
pub fn read(path: &Path) -> anyhow::Result<Vec<IterationRecord>> {
    let file = File::open(path).map_err(|e| anyhow::anyhow!("cannot open {}: {e}", path.display()))?;
    let mut lines = BufReader::new(file).lines();
    let header = lines.next().transpose()?.unwrap_or_default();
    if header != COLUMNS.join(",") {
        anyhow::bail!("{}: unexpected header {header:?}", path.display());
    }
    let mut records = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line?;
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != COLUMNS.len() {
            anyhow::bail!("{}:{}: expected {} fields, got {}", path.display(), i + 2, COLUMNS.len(), f.len());
        }
        let num = |k: usize| -> anyhow::Result<f64> {
            f[k].parse().map_err(|_| {
                anyhow::anyhow!("{}:{}: {} is not a number: {:?}", path.display(), i + 2, COLUMNS[k], f[k])
            })
        };
        records.push(IterationRecord {
            iteration: num(0)? as u64,
            wall_seconds: num(1)?,
            safe_probability: num(2)?,
            reward_objective: num(3)?,
            constraint_objective: num(4)?,
            penalty_factor: num(5)?,
            penalty_weight: num(6)?,
            critic_loss: num(7)?,
            actor_lr: num(8)?,
            critic_lr: num(9)?,
            update_size: num(10)?,
        });
    }
    Ok(records)
}
