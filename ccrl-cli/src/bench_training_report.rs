//! The files `bench --training` writes: `training_time.md` (the tables a
//! reader looks at), `training_time.csv` (one row per variant) and
//! `training_rounds.csv` (every timed round of every variant, with its
//! floor, its trip to memory and the host's steal time, so that any figure
//! can be recomputed).

use crate::bench_training::{median, IterationTiming, TrainingBenchPlan};
use crate::config::ExperimentConfig;
use ccrl_core::scalar::Precision;
use std::fmt::Write as _;

/// The host's share of the machine's processor time under which a round
/// counts as quiet: on two processors, 2% of the machine is 4% of one.
pub const QUIET_STEAL: f64 = 0.02;

fn precision_name(p: Precision) -> &'static str {
    match p {
        Precision::F32 => "f32",
        Precision::F64 => "f64",
    }
}

/// `training_time.md`: the variants' medians against their floors and
/// their trips to memory, the host's steal time, where the time went, the
/// products by shape and the speed-up from one to two threads.
pub(crate) fn markdown(config: &ExperimentConfig, plan: &TrainingBenchPlan, timings: &[IterationTiming]) -> String {
    let mut md = format!(
        "# One training iteration of {}\n\nMedian over {} iterations per variant (after {} untimed), the variants taking turns (in reverse order every other round; a number type's thread counts back to back, and the timings beside them after both). Floor: the iteration's own products (counted on one metered iteration) timed alone on one thread, divided by the threads, again after every timed iteration; × floor is the median of each round's ratio. The actor's passes leave out the hidden units that a batch keeps at zero on every row; the floor on all units is that of the same products on every unit (the dense iteration's shapes, timed the same way). Faster than 1 thread: the median of each round's ratio of the one-thread iteration to this one, run right beside it; the medians in the table come from different rounds, so their ratio is not this figure.\n",
        config.name, plan.iterations, plan.warmup
    );
    iteration_table(&mut md, timings);
    together_table(&mut md, timings);
    trip_table(&mut md, timings);
    steal_paragraph(&mut md, timings);
    md.push_str("\nWhere the metered iteration spent its time: shares of thread time (wall time times threads); the products and the element-wise passes lie inside the actor's passes and the critic; serial is the share of wall time outside the parallel regions.\n\n| actor passes | threads | products | element-wise passes | actor passes | critic | plant, Jacobians, adjoint step | optimisers | serial |\n|---|---|---|---|---|---|---|---|---|\n");
    for t in timings {
        let (p, pct) = (&t.phase_shares, |x: f64| format!("{:.0}%", 100.0 * x));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            precision_name(t.precision),
            t.threads,
            pct(t.product_share),
            pct(p.elementwise),
            pct(p.actor),
            pct(p.critic),
            pct(p.plant),
            pct(p.optimiser),
            pct(t.serial_share)
        );
    }
    for t in timings.iter().filter(|t| t.threads == 1) {
        shape_table(&mut md, t);
    }
    speedup_lines(&mut md, plan, timings);
    md
}

/// The one-thread variant of `t`'s number type, when `t` runs on more.
fn one_thread_beside<'a>(timings: &'a [IterationTiming], t: &IterationTiming) -> Option<&'a IterationTiming> {
    timings.iter().find(|o| o.precision == t.precision && o.threads == 1 && t.threads > 1)
}

/// The variants' medians against their floors, and each one's speed-up
/// from one thread paired round by round.
fn iteration_table(md: &mut String, timings: &[IterationTiming]) {
    md.push_str("\n| actor passes | threads | median (s) | min–max (s) | faster than 1 thread (median of each round's ratio) | GFLOP | floor (s) | × floor | product rate (GFLOP/s per thread) | GFLOP on all units | floor on all units (s) | × that floor |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for t in timings {
        let (lo, hi) = t.seconds.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &s| (l.min(s), h.max(s)));
        let one = one_thread_beside(timings, t);
        let speedup = one.map_or("–".to_string(), |o| format!("{:.2}", o.speedup_to(t)));
        let _ = writeln!(
            md,
            "| {} | {} | {:.4} | {lo:.4}–{hi:.4} | {speedup} | {:.2} | {:.4} | {:.2} | {:.1} | {:.2} | {:.4} | {:.2} |",
            precision_name(t.precision),
            t.threads,
            t.median,
            t.flops / 1e9,
            t.floor,
            t.floor_multiple(),
            t.product_rate(),
            t.uncut_flops / 1e9,
            median(&t.uncut_floors),
            t.uncut_floor_multiple()
        );
    }
}

/// The one-thread metered iteration's products by shape: where the
/// products run slower than alone.
fn shape_table(md: &mut String, t: &IterationTiming) {
    let _ = write!(
        md,
        "\nProducts of the metered {} iteration on one thread, by shape (`dst rows x inner x cols`; `T` marks an operand read transposed, `+=` a product added to its destination):\n\n| shape | calls | GFLOP | inside (s) | alone (s) | inside / alone |\n|---|---|---|---|---|---|\n",
        precision_name(t.precision)
    );
    for s in t.shapes.iter().take(LISTED_SHAPES) {
        let sh = &s.shape;
        let mark = |transposed: bool| if transposed { "T" } else { "" };
        let _ = writeln!(
            md,
            "| {} x {}{} x {}{}{} | {} | {:.2} | {:.4} | {:.4} | {:.2} |",
            sh.rows,
            sh.inner,
            mark(sh.lhs_transposed),
            sh.cols,
            mark(sh.rhs_transposed),
            if sh.accumulate { " +=" } else { "" },
            s.calls,
            sh.flops() * s.calls as f64 / 1e9,
            s.inside,
            s.alone,
            s.inside / s.alone
        );
    }
    let rest = &t.shapes[t.shapes.len().min(LISTED_SHAPES)..];
    if !rest.is_empty() {
        let sum = |f: &dyn Fn(&crate::bench_training::ShapeTiming) -> f64| rest.iter().map(f).sum::<f64>();
        let (calls, inside, alone) = (sum(&|s| s.calls as f64), sum(&|s| s.inside), sum(&|s| s.alone));
        let gflop = sum(&|s| s.shape.flops() * s.calls as f64) / 1e9;
        let _ = writeln!(
            md,
            "| {} other shapes | {calls} | {gflop:.2} | {inside:.4} | {alone:.4} | {:.2} |",
            rest.len(),
            inside / alone
        );
    }
}

/// The product shapes listed one by one, largest first; the rest share
/// one line.
const LISTED_SHAPES: usize = 24;

/// `training_time.csv`: one row per variant.
pub(crate) fn csv(timings: &[IterationTiming]) -> String {
    let mut s = String::from(
        "precision,threads,median_seconds,flops,floor_seconds,floor_multiple,product_share,elementwise_share,actor_share,critic_share,plant_share,optimiser_share,serial_share,workspace_bytes,trip_seconds,floor_and_trip_multiple,together_floor_seconds,together_floor_multiple,uncut_flops,uncut_floor_seconds,uncut_floor_multiple\n",
    );
    for t in timings {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            precision_name(t.precision),
            t.threads,
            t.median,
            t.flops,
            t.floor,
            t.floor_multiple(),
            t.product_share,
            t.phase_shares.elementwise,
            t.phase_shares.actor,
            t.phase_shares.critic,
            t.phase_shares.plant,
            t.phase_shares.optimiser,
            t.serial_share,
            t.workspace_bytes,
            median(&t.trips),
            t.floor_and_trip_multiple(),
            median(&t.together_floors),
            t.together_floor_multiple(),
            t.uncut_flops,
            median(&t.uncut_floors),
            t.uncut_floor_multiple()
        );
    }
    s
}

/// From one to two threads, per number type: over every round, and over
/// the quiet rounds alone.
fn speedup_lines(md: &mut String, plan: &TrainingBenchPlan, timings: &[IterationTiming]) {
    for p in &plan.precisions {
        let of = |n| timings.iter().find(|t| t.precision == *p && t.threads == n);
        if let (Some(one), Some(two)) = (of(1), of(2)) {
            let quiet = match one.quiet_speedup_to(two, QUIET_STEAL) {
                Some((x, n)) => {
                    let rounds = if n == 1 { "round" } else { "rounds" };
                    format!(
                        "; {x:.2}x over the {n} {rounds} in which the host took at most {:.0}%",
                        100.0 * QUIET_STEAL
                    )
                }
                None => String::new(),
            };
            let (low, high) = one.speedup_quartiles_to(two);
            let _ = writeln!(
                md,
                "\n{}: 1 to 2 threads, {:.2}x faster (median of each round's ratio; the middle half of the rounds {low:.2}-{high:.2}x){quiet}; the products alone, timed on both threads together in the same rounds, {:.2}x.",
                precision_name(*p),
                one.speedup_to(two),
                one.products_speedup_to(two)
            );
        }
    }
}

/// The floor with each variant's threads doing products together: what
/// the processors allowed at the moment, which the floor above assumes.
fn together_table(md: &mut String, timings: &[IterationTiming]) {
    md.push_str("\nThe floor with the threads together: every shape of the iteration's products timed on all of the variant's threads at once, the threads' rates added, after every timed iteration (on one thread, the floor above). A host that runs other work on the cores behind the processors slows them without counting as steal time; so do two threads sharing the caches and the memory. The products' own speed-up is the median of each round's ratio to the one-thread floor of the same number type.\n\n| actor passes | threads | floor, threads together (s) | × that floor | products' own speed-up from 1 thread |\n|---|---|---|---|---|\n");
    for t in timings {
        let one = one_thread_beside(timings, t);
        let speedup = one.map_or("–".to_string(), |o| format!("{:.2}", o.products_speedup_to(t)));
        let _ = writeln!(
            md,
            "| {} | {} | {:.4} | {:.2} | {speedup} |",
            precision_name(t.precision),
            t.threads,
            median(&t.together_floors),
            t.together_floor_multiple()
        );
    }
}

/// The stored workspaces' trip to memory and back beside the floor: what
/// the products' floor leaves out.
fn trip_table(md: &mut String, timings: &[IterationTiming]) {
    md.push_str("\nThe trip to memory: the stored workspaces (tapes, trajectories and the method's chunk state), which an iteration writes on its way forward and reads back in reverse, written past the caches and read back alone, on the variant's threads, after every timed iteration; the rate counts the bytes both ways.\n\n| actor passes | threads | workspaces (MB) | trip (s) | rate (GB/s) | floor + trip (s) | × (floor + trip) |\n|---|---|---|---|---|---|---|\n");
    for t in timings {
        let trip = median(&t.trips);
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} | {trip:.4} | {:.1} | {:.4} | {:.2} |",
            precision_name(t.precision),
            t.threads,
            t.workspace_bytes / 1e6,
            2.0 * t.workspace_bytes / trip / 1e9,
            t.floor + trip,
            t.floor_and_trip_multiple()
        );
    }
}

/// How much of the machine's processor time the host took over the
/// rounds, or that the system does not say.
fn steal_paragraph(md: &mut String, timings: &[IterationTiming]) {
    let Some(first) = timings.first() else { return };
    let known: Vec<f64> = first.steal.iter().flatten().copied().collect();
    if known.is_empty() {
        md.push_str(
            "\nSteal time (the host's share of the machine's processor time) is not reported on this system.\n",
        );
        return;
    }
    let (max, quiet) =
        (known.iter().fold(0.0f64, |m, &s| m.max(s)), known.iter().filter(|&&s| s <= QUIET_STEAL).count());
    let _ = writeln!(
        md,
        "\nSteal time: the host took {:.1}% of the machine's processor time in the median round, at most {:.1}%; {quiet} of {} rounds took at most {:.0}% (every round's figure is in `training_rounds.csv`).",
        100.0 * median(&known),
        100.0 * max,
        known.len(),
        100.0 * QUIET_STEAL
    );
}

/// `training_rounds.csv`: every timed round of every variant, its floor,
/// its trip, the round's steal share (empty where not reported) and its
/// floor with the threads together.
pub(crate) fn rounds_csv(timings: &[IterationTiming]) -> String {
    let mut s =
        String::from("round,precision,threads,seconds,floor_seconds,trip_seconds,steal_share,together_floor_seconds\n");
    for t in timings {
        let rounds = t.seconds.iter().zip(&t.floors).zip(t.trips.iter().zip(&t.together_floors));
        for (round, ((seconds, floor), (trip, together))) in rounds.enumerate() {
            let steal = t.steal.get(round).copied().flatten().map(|x| x.to_string()).unwrap_or_default();
            let (precision, threads) = (precision_name(t.precision), t.threads);
            let _ = writeln!(s, "{round},{precision},{threads},{seconds},{floor},{trip},{steal},{together}");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(threads: usize, seconds: Vec<f64>, steal: Vec<Option<f64>>) -> IterationTiming {
        let rounds = seconds.len();
        IterationTiming::of_rounds(threads, seconds, vec![0.5; rounds], vec![0.25; rounds], steal)
    }

    #[test]
    fn the_iteration_table_pairs_the_speed_up_round_by_round() {
        // Rounds 2/1, 4/1, 3/3: ratios 2, 4, 1, median 2; the medians'
        // ratio would be 3 / 1.
        let (one, two) = (timing(1, vec![2.0, 4.0, 3.0], vec![None; 3]), timing(2, vec![1.0, 1.0, 3.0], vec![None; 3]));
        let mut md = String::new();
        iteration_table(&mut md, &[one, two]);
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| f32")).collect();
        assert!(rows[0].starts_with("| f32 | 1 | 3.0000 | 2.0000–4.0000 | – |"), "{md}");
        assert!(rows[1].starts_with("| f32 | 2 | 1.0000 | 1.0000–3.0000 | 2.00 |"), "{md}");
    }

    #[test]
    fn every_round_of_every_variant_gets_a_row_with_its_rounds_steal() {
        let steal = vec![Some(0.25), None];
        let csv = rounds_csv(&[timing(1, vec![2.0, 3.0], steal.clone()), timing(2, vec![1.0, 1.5], steal)]);
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(
            rows[0],
            "round,precision,threads,seconds,floor_seconds,trip_seconds,steal_share,together_floor_seconds"
        );
        let want = [
            "0,f32,1,2,0.5,0.25,0.25,0.5",
            "1,f32,1,3,0.5,0.25,,0.5",
            "0,f32,2,1,0.5,0.25,0.25,0.5",
            "1,f32,2,1.5,0.5,0.25,,0.5",
        ];
        assert_eq!(&rows[1..], want);
    }

    #[test]
    fn the_steal_paragraph_counts_the_quiet_rounds_or_says_none_was_reported() {
        let mut md = String::new();
        steal_paragraph(&mut md, &[timing(1, vec![1.0; 3], vec![Some(0.01), Some(0.1), Some(0.0)])]);
        assert!(md.contains("1.0% of the machine's processor time in the median round, at most 10.0%"), "{md}");
        assert!(md.contains("2 of 3 rounds took at most 2%"), "{md}");
        let mut none = String::new();
        steal_paragraph(&mut none, &[timing(1, vec![1.0; 2], vec![None; 2])]);
        assert!(none.contains("not reported"), "{none}");
    }
}
