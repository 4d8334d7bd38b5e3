//! `metrics.csv`: one row per training iteration, written as training goes
//! so an interrupted run keeps every finished iteration.
//!
//! The columns are the fields every method reports (`iteration`,
//! `wall_seconds`, `safe_probability`, `reward_objective`,
//! `constraint_objective`), then the method's own values under the names
//! it gives them, then `update_size`. Reading a file back goes by the
//! header, so files of every method (and of earlier versions) read alike.

use anyhow::{Context, Result};
use ccrl_algos::observer::Observer;
use ccrl_algos::record::{IterationRecord, NamedValue};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The columns before the method's own values, in order.
pub const LEADING: [&str; 5] =
    ["iteration", "wall_seconds", "safe_probability", "reward_objective", "constraint_objective"];
/// The column after them.
pub const TRAILING: &str = "update_size";

/// Observer that appends every iteration to a CSV file; the header is
/// written with the first record, whose value names it takes.
pub struct MetricsCsv {
    out: BufWriter<File>,
    path: String,
    names: Option<Vec<String>>,
}

impl MetricsCsv {
    /// Creates (truncates) the file.
    pub fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self { out: BufWriter::new(file), path: path.display().to_string(), names: None })
    }

    fn write(&mut self, r: &IterationRecord) -> std::result::Result<(), String> {
        let names = || r.values.iter().map(|v| v.name.as_str());
        match &self.names {
            None => {
                let header: Vec<&str> = LEADING.iter().copied().chain(names()).chain([TRAILING]).collect();
                writeln!(self.out, "{}", header.join(",")).map_err(|e| e.to_string())?;
                self.names = Some(names().map(String::from).collect());
            }
            Some(known) if !known.iter().map(String::as_str).eq(names()) => {
                let got: Vec<&str> = names().collect();
                return Err(format!("iteration {} reports values {got:?}, the header has {known:?}", r.iteration));
            }
            Some(_) => {}
        }
        // `{:?}` prints f64 in the shortest form that reads back exactly.
        let mut line = format!(
            "{},{:?},{:?},{:?},{:?}",
            r.iteration, r.wall_seconds, r.safe_probability, r.reward_objective, r.constraint_objective
        );
        for v in &r.values {
            line.push_str(&format!(",{:?}", v.value));
        }
        line.push_str(&format!(",{:?}", r.update_size));
        writeln!(self.out, "{line}").and_then(|_| self.out.flush()).map_err(|e| e.to_string())
    }
}

impl Observer for MetricsCsv {
    fn observe_iter(&mut self, record: &IterationRecord) -> ccrl_algos::Result<()> {
        self.write(record).map_err(|e| ccrl_algos::Error::Observer(format!("writing {}: {e}", self.path)))
    }
}

/// Reads a `metrics.csv` back into records, by its header.
pub fn read(path: &Path) -> Result<Vec<IterationRecord>> {
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("cannot open {}", path.display()))?;
    let header: Vec<String> =
        reader.headers().with_context(|| format!("{}: no header", path.display()))?.iter().map(String::from).collect();
    for needed in LEADING.iter().chain([&TRAILING]) {
        if !header.iter().any(|h| h == needed) {
            anyhow::bail!("{}: the header {header:?} has no {needed} column", path.display());
        }
    }
    let own: Vec<&String> = header.iter().filter(|h| !LEADING.contains(&h.as_str()) && *h != TRAILING).collect();
    let mut records = Vec::new();
    for (i, row) in reader.deserialize::<HashMap<String, f64>>().enumerate() {
        let row = row.with_context(|| format!("{}:{}: not a row of numbers", path.display(), i + 2))?;
        let get = |name: &str| row[name];
        records.push(IterationRecord {
            iteration: get("iteration") as u64,
            wall_seconds: get("wall_seconds"),
            safe_probability: get("safe_probability"),
            reward_objective: get("reward_objective"),
            constraint_objective: get("constraint_objective"),
            values: own.iter().map(|n| NamedValue { name: (*n).clone(), value: get(n) }).collect(),
            update_size: get(TRAILING),
        });
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccrl_algos::record::named;

    fn record(k: u64, names: &[&str]) -> IterationRecord {
        let values: Vec<(&str, f64)> = names.iter().enumerate().map(|(i, n)| (*n, 0.1 * i as f64 + k as f64)).collect();
        IterationRecord {
            iteration: k,
            wall_seconds: 1.5 * k as f64,
            safe_probability: 0.9 + 1e-17 * k as f64,
            reward_objective: 54.321,
            constraint_objective: 1.0 / 3.0,
            values: named(&values),
            update_size: 1e-300,
        }
    }

    #[test]
    fn the_header_comes_from_the_method_and_rows_read_back_exactly() {
        let dir = std::env::temp_dir().join(format!("ccrl-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.csv");
        let records: Vec<IterationRecord> = (0..3).map(|k| record(k, &["multiplier", "value_loss"])).collect();
        let mut csv = MetricsCsv::create(&path).unwrap();
        for r in &records {
            csv.observe_iter(r).unwrap();
        }
        drop(csv);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("iteration,wall_seconds,safe_probability,reward_objective,constraint_objective,multiplier,value_loss,update_size\n"), "{text}");
        assert_eq!(read(&path).unwrap(), records);
        // A record with other value names than the header is refused.
        let mut csv = MetricsCsv::create(&path).unwrap();
        csv.observe_iter(&records[0]).unwrap();
        assert!(csv.observe_iter(&record(1, &["penalty_weight"])).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
