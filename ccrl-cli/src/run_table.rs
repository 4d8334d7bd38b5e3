//! The report's table of every finished run: its seed, its evaluated
//! safety and reward, and what an online controller did on the way, so a
//! reader can see which seeds a row's mean and spread come from.

use crate::summary::Summary;
use anyhow::Result;
use ccrl_algos::controller_stats::ControllerStats;
use std::fmt::Write as _;

/// The per-run section of `tables.md` and the rows of `runs.csv`, ordered
/// by threshold, method and seed.
pub fn run_tables(summaries: &[&Summary]) -> Result<(String, String)> {
    let mut rows: Vec<&Summary> = summaries.to_vec();
    rows.sort_by(|a, b| {
        a.threshold.total_cmp(&b.threshold).then_with(|| a.algorithm.cmp(&b.algorithm)).then(a.seed.cmp(&b.seed))
    });
    let mut md = String::from(
        "\n## Per run\n\n`p_s` with its 95% Wilson interval over `trajectories`; the reward with its standard error. \
         For the online controllers, shares of all evaluated steps: `corrected`, where the shield changed the \
         policy's action; `softened`, where the tightened constraints could not all hold and the exact L1 penalty \
         chose the least violation (a step outside the tightened set, not an unsafe one); `failed`, where the \
         solver returned nothing and a fallback acted.\n\n\
         | threshold | method | seed | p_s (95% CI) | trajectories | reward ± se | corrected | softened | failed |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "threshold,method,seed,safe_probability,ci_low,ci_high,trajectories,reward,reward_std_error,steps,corrected,softened,failed\n",
    );
    for s in rows {
        md_row(&mut md, s)?;
        csv_row(&mut csv, s)?;
    }
    Ok((md, csv))
}

/// One run's line of the markdown table; the controller columns as shares
/// of the evaluated steps.
fn md_row(md: &mut String, s: &Summary) -> std::fmt::Result {
    let [low, high] = s.safe_probability_ci;
    let share = |count: fn(&ControllerStats) -> u64| match &s.controller_stats {
        Some(c) if c.steps > 0 => format!("{:.1}%", 100.0 * count(c) as f64 / c.steps as f64),
        _ => "—".to_string(),
    };
    writeln!(
        md,
        "| {:.1}% | {} | {} | {:.2}% ({:.2}, {:.2}) | {} | {:.2} ± {:.2} | {} | {} | {} |",
        s.threshold * 100.0,
        s.algorithm,
        s.seed,
        s.safe_probability * 100.0,
        low * 100.0,
        high * 100.0,
        s.eval_trajectories,
        s.discounted_reward,
        s.discounted_reward_std_error,
        share(|c| c.corrected),
        share(|c| c.softened),
        share(|c| c.failed),
    )
}

/// One run's line of `runs.csv`; the controller columns as counts, empty
/// for a learned policy.
fn csv_row(csv: &mut String, s: &Summary) -> std::fmt::Result {
    let [low, high] = s.safe_probability_ci;
    let counts = s
        .controller_stats
        .as_ref()
        .map_or_else(|| ",,,".to_string(), |c| format!("{},{},{},{}", c.steps, c.corrected, c.softened, c.failed));
    writeln!(
        csv,
        "{},{},{},{},{low},{high},{},{},{},{counts}",
        s.threshold,
        s.algorithm,
        s.seed,
        s.safe_probability,
        s.eval_trajectories,
        s.discounted_reward,
        s.discounted_reward_std_error,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(algorithm: &str, threshold: f64, seed: u64, stats: Option<ControllerStats>) -> Summary {
        Summary {
            experiment: format!("{algorithm}-{threshold}"),
            algorithm: algorithm.into(),
            delta: 1.0 - threshold,
            threshold,
            iterations: 10,
            stop_reason: "max_iterations".into(),
            wall_seconds: 1.0,
            eval_seconds: 1.0,
            safe_probability: 0.9125,
            safe_probability_ci: [0.91, 0.915],
            eval_trajectories: 8000,
            eval_failures: 700,
            eval_horizon: 80,
            discounted_reward: 55.5,
            discounted_reward_std_error: 0.25,
            reward_steps: 500,
            reward_trajectories: 100,
            final_training_safe_probability: None,
            seed,
            notes: vec![],
            controller_stats: stats,
        }
    }

    #[test]
    fn rows_come_in_threshold_method_seed_order_with_controller_shares() {
        let shield = ControllerStats { steps: 1000, corrected: 640, softened: 197, failed: 0 };
        let runs = [
            summary("shielding", 0.999, 1, Some(shield)),
            summary("CCAC", 0.999, 0, None),
            summary("shielding", 0.999, 0, Some(shield)),
            summary("CCAC", 0.9, 3, None),
        ];
        let refs: Vec<&Summary> = runs.iter().collect();
        let (md, csv) = run_tables(&refs).unwrap();
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| 9")).collect();
        assert_eq!(rows.len(), 4);
        assert!(rows[0].starts_with("| 90.0% | CCAC | 3 | 91.25% (91.00, 91.50) | 8000 | 55.50 ± 0.25 | — | — | — |"));
        assert!(rows[1].starts_with("| 99.9% | CCAC | 0 |"));
        assert!(rows[2].starts_with("| 99.9% | shielding | 0 |"));
        assert!(rows[3].ends_with("| 64.0% | 19.7% | 0.0% |"), "{}", rows[3]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 5);
        assert!(lines[4].ends_with(",1000,640,197,0"), "{}", lines[4]);
        assert!(lines[1].ends_with(",,,,"), "{}", lines[1]);
    }
}
