//! `ccrl-cli bench --training`: the time of one whole CCAC training
//! iteration (rollout, adjoint, critic step and both Adam steps) exactly as
//! `run` executes it, set against the time its dense products alone would
//! take.
//!
//! Each variant (number type of the actor's passes, thread count) gets a
//! trainer of its own, and the variants take turns, one iteration each, so
//! that a shared machine's slow spells fall on all of them alike; medians
//! are reported. Every other round runs them in reverse order: on this
//! project's machines a variant ran 1-3% faster second in a round than
//! first, and alternating the order cancels that from the ratios between
//! variants. After the untimed iterations, one further iteration per
//! variant runs with the [`product_meter`] on: it counts every product's
//! shape and the time spent in products. The product floor is the sum of
//! count times each shape's time alone on one thread, divided by the thread
//! count: what the iteration would take if it did nothing but its
//! products, perfectly spread over the threads.
//!
//! The floor is timed again right after every timed iteration, so that an
//! iteration and its floor share the machine's state of the moment: the
//! multiple of the floor is the median of each round's ratio, and the
//! speed-up from one to two threads the median of each round's ratio too.
//! On a shared machine whose speed drifts by a fifth within a minute, the
//! ratio of two medians taken apart would move with the drift. Each round
//! also records how much of the machine's processor time the host took
//! ([`crate::host_steal`]): the one-to-two-thread speed-up is given again
//! over the quiet rounds alone. And each round times, on each variant's
//! threads, the trip its stored workspaces make to memory and back
//! ([`crate::memory_trip`]): the floor counts only arithmetic, while the
//! stored form also moves a few hundred megabytes each iteration. Last,
//! each round times the floor again with all of the variant's threads
//! doing products at once ([`crate::together_floor`]): the floor above
//! assumes that two threads do products twice as fast as one, which a
//! shared host need not allow.

use crate::bench_training_report::{csv, markdown, rounds_csv};
use crate::config::{AlgorithmConfig, ExperimentConfig};
use crate::host_steal::CpuTimes;
use crate::memory_trip::MemoryTrip;
use crate::run::InputError;
use crate::together_floor::{together_floor_seconds, BATCH_SECONDS};
use anyhow::{Context, Result};
use ccrl_algos::method::Method;
use ccrl_algos::methods::ccac::CcacMethod;
use ccrl_algos::trainer::Trainer;
use ccrl_core::phase_meter::{self, Phase, PhaseTally};
use ccrl_core::product_meter::{self, ProductShape, ProductTally};
use ccrl_core::scalar::Precision;
use ccrl_core::Plant;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `bench --training` measures.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingBenchPlan {
    /// Timed iterations per variant.
    pub iterations: usize,
    /// Untimed iterations per variant first (allocation, caches).
    pub warmup: usize,
    /// Thread counts.
    pub threads: Vec<usize>,
    /// Number types of the actor's batched passes.
    pub precisions: Vec<Precision>,
}

impl TrainingBenchPlan {
    /// Checks the plan, naming the command-line option at fault.
    pub fn validate(&self) -> Result<()> {
        let fail = |msg: &str| Err(InputError(anyhow::anyhow!("{msg}")).into());
        if self.iterations == 0 {
            return fail("--iterations: must be at least 1");
        }
        if self.threads.is_empty() || self.threads.contains(&0) {
            return fail("--threads: give one or more thread counts, each at least 1");
        }
        if self.precisions.is_empty() {
            return fail("--precision: give f32, f64 or both");
        }
        Ok(())
    }
}

/// One variant's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationTiming {
    /// Number type of the actor's passes.
    pub precision: Precision,
    /// Threads.
    pub threads: usize,
    /// Seconds of each timed iteration, in order.
    pub seconds: Vec<f64>,
    /// Median of `seconds`.
    pub median: f64,
    /// Floating-point operations of one iteration's products.
    pub flops: f64,
    /// The floor timed right after each timed iteration: seconds the
    /// products would take alone, spread over the threads.
    pub floors: Vec<f64>,
    /// Median of `floors`.
    pub floor: f64,
    /// Floating-point operations of the same products on every unit of
    /// the networks' layers: more than `flops` where the actor's passes
    /// leave out the units a batch keeps at zero
    /// ([`ccrl_core::mlp::MlpTape::live_units`]).
    pub uncut_flops: f64,
    /// The floor of those uncut products (the dense iteration's own
    /// shapes, each timed alone), spread over the threads, timed after each
    /// timed iteration.
    pub uncut_floors: Vec<f64>,
    /// The floor timed right after each timed iteration with all the
    /// variant's threads doing products at once, their rates added
    /// ([`crate::together_floor`]); on one thread, `floors`.
    pub together_floors: Vec<f64>,
    /// About the bytes of the stored workspaces: what an iteration sends
    /// to memory and reads back.
    pub workspace_bytes: f64,
    /// Seconds that trip to memory and back takes alone on this variant's
    /// threads ([`MemoryTrip`]), timed after each timed iteration.
    pub trips: Vec<f64>,
    /// Share of the metered iteration's thread time spent in products.
    pub product_share: f64,
    /// Shares of the metered iteration's thread time in the actor's passes,
    /// the critic, the networks' element-wise passes, the plant and its
    /// Jacobians, and the optimisers (the products and the element-wise
    /// passes lie inside the first two).
    pub phase_shares: PhaseShares,
    /// Share of the metered iteration's wall time outside the parallel
    /// regions.
    pub serial_share: f64,
    /// The metered iteration's products shape by shape, largest first.
    pub shapes: Vec<ShapeTiming>,
    /// The host's share of the machine's processor time over each timed
    /// round, every variant's iteration and floor included (the same for
    /// all variants); `None` where the system does not report it.
    pub steal: Vec<Option<f64>>,
}

/// One product shape's time inside the metered iteration and alone.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeTiming {
    /// The shape.
    pub shape: ProductShape,
    /// Its products in the iteration.
    pub calls: u64,
    /// Seconds they took inside the iteration, summed over threads.
    pub inside: f64,
    /// Seconds they take alone on one thread, timed after the last round's
    /// iteration.
    pub alone: f64,
}

impl ShapeTiming {
    /// Every shape of `tally`, largest share of the floor first, with the
    /// times of one product alone in `alone`.
    fn of(tally: &ProductTally, alone: &BTreeMap<ProductShape, f64>) -> Vec<Self> {
        let mut shapes: Vec<Self> = tally
            .calls
            .iter()
            .map(|(shape, &calls)| {
                let inside = tally.shape_seconds.get(shape).copied().unwrap_or(0.0);
                Self { shape: *shape, calls, inside, alone: alone[shape] * calls as f64 }
            })
            .collect();
        shapes.sort_by(|a, b| b.alone.total_cmp(&a.alone));
        shapes
    }
}

/// Shares of an iteration's thread time by [`Phase`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseShares {
    /// The actor's batched passes, products included.
    pub actor: f64,
    /// The critic's passes and fit, products included.
    pub critic: f64,
    /// The networks' element-wise passes (bias and activation, slopes and
    /// bias sums, the squash, number-type conversions, tape copies), in the
    /// actor's passes and the critic.
    pub elementwise: f64,
    /// The plant's steps and Jacobians, and the adjoint's step.
    pub plant: f64,
    /// Both Adam steps.
    pub optimiser: f64,
}

impl PhaseShares {
    fn of(tally: &PhaseTally, thread_seconds: f64) -> Self {
        let share = |p| tally.seconds(p) / thread_seconds;
        Self {
            actor: share(Phase::Network),
            critic: share(Phase::Critic),
            elementwise: share(Phase::Elementwise),
            plant: share(Phase::Plant),
            optimiser: share(Phase::Optimiser),
        }
    }
}

impl IterationTiming {
    /// The median over rounds of each iteration's time as a multiple of the
    /// floor timed beside it.
    pub fn floor_multiple(&self) -> f64 {
        median_ratio(&self.seconds, &self.floors)
    }

    /// The median over rounds of each iteration's time as a multiple of the
    /// floor of its products on every unit ([`IterationTiming::uncut_floors`]).
    pub fn uncut_floor_multiple(&self) -> f64 {
        median_ratio(&self.seconds, &self.uncut_floors)
    }

    /// The median over rounds of this variant's time over `faster`'s in
    /// the same round: how many times faster `faster` is.
    pub fn speedup_to(&self, faster: &IterationTiming) -> f64 {
        median_ratio(&self.seconds, &faster.seconds)
    }

    /// The lower and upper quartile of the rounds' ratios whose median is
    /// [`IterationTiming::speedup_to`]: how far the host moved the figure
    /// within this one run.
    pub fn speedup_quartiles_to(&self, faster: &IterationTiming) -> (f64, f64) {
        let ratios = round_ratios(&self.seconds, &faster.seconds);
        (quantile(&ratios, 0.25), quantile(&ratios, 0.75))
    }

    /// [`IterationTiming::speedup_to`] over only the rounds in which the
    /// host took at most `limit` of the machine's processor time, and how
    /// many rounds those were; `None` when no round is known to be that
    /// quiet.
    pub fn quiet_speedup_to(&self, faster: &IterationTiming, limit: f64) -> Option<(f64, usize)> {
        let ratios: Vec<f64> = (self.seconds.iter().zip(&faster.seconds))
            .zip(&self.steal)
            .filter(|(_, steal)| steal.is_some_and(|s| s <= limit))
            .map(|((a, b), _)| a / b)
            .collect();
        (!ratios.is_empty()).then(|| (median(&ratios), ratios.len()))
    }

    /// The median over rounds of each iteration's time as a multiple of
    /// its floor and its trip to memory together.
    pub fn floor_and_trip_multiple(&self) -> f64 {
        let ratios: Vec<f64> =
            self.seconds.iter().zip(self.floors.iter().zip(&self.trips)).map(|(s, (f, m))| s / (f + m)).collect();
        median(&ratios)
    }

    /// The median over rounds of each iteration's time as a multiple of
    /// the floor timed with its threads together.
    pub fn together_floor_multiple(&self) -> f64 {
        median_ratio(&self.seconds, &self.together_floors)
    }

    /// The median over rounds of this variant's floor with its threads
    /// together over `faster`'s in the same round: how much faster the
    /// products alone ran on `faster`'s threads.
    pub fn products_speedup_to(&self, faster: &IterationTiming) -> f64 {
        median_ratio(&self.together_floors, &faster.together_floors)
    }

    /// The isolated products' rate, GFLOP/s per thread.
    pub fn product_rate(&self) -> f64 {
        self.flops / (self.floor * self.threads as f64) / 1e9
    }
}

#[cfg(test)]
impl IterationTiming {
    /// An f32 variant's timing of the given rounds, with nothing else
    /// measured: what the report's and the ratios' tests need.
    pub(crate) fn of_rounds(
        threads: usize,
        seconds: Vec<f64>,
        floors: Vec<f64>,
        trips: Vec<f64>,
        steal: Vec<Option<f64>>,
    ) -> Self {
        let shares = PhaseShares { actor: 0.0, critic: 0.0, elementwise: 0.0, plant: 0.0, optimiser: 0.0 };
        Self {
            precision: Precision::F32,
            threads,
            median: median(&seconds),
            floor: median(&floors),
            seconds,
            together_floors: floors.clone(),
            uncut_floors: floors.clone(),
            floors,
            workspace_bytes: 0.0,
            trips,
            flops: 1.0,
            uncut_flops: 1.0,
            product_share: 0.0,
            phase_shares: shares,
            serial_share: 0.0,
            shapes: Vec::new(),
            steal,
        }
    }
}

/// `ccrl-cli bench --training EXPERIMENT [--out DIR]`: measures and writes
/// `training_time.md`, `training_time.csv` and `training_rounds.csv`
/// [default: `results/<name>/`].
pub fn bench_training(path: &Path, out: Option<PathBuf>, plan: &TrainingBenchPlan) -> Result<Vec<IterationTiming>> {
    plan.validate()?;
    let config = ExperimentConfig::load(path).map_err(InputError)?;
    if !matches!(config.algorithm, AlgorithmConfig::Ccac(_)) {
        let name = config.algorithm.name();
        return Err(InputError(anyhow::anyhow!(
            "{}: algorithm: bench --training times CCAC's iteration (Ccac or CcacPi, FWP included); this experiment's is {name}",
            path.display()
        ))
        .into());
    }
    let timings = config.system.commands().map_err(|e| InputError(e.into()))?.bench_training(&config, plan)?;
    let out = out.unwrap_or_else(|| Path::new("results").join(&config.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let md = markdown(&config, plan, &timings);
    std::fs::write(out.join("training_time.md"), &md).with_context(|| format!("cannot write {}", out.display()))?;
    std::fs::write(out.join("training_time.csv"), csv(&timings))
        .with_context(|| format!("cannot write {}", out.display()))?;
    std::fs::write(out.join("training_rounds.csv"), rounds_csv(&timings))
        .with_context(|| format!("cannot write {}", out.display()))?;
    print!("{md}");
    eprintln!("wrote {}", out.join("training_time.md").display());
    Ok(timings)
}

/// [`bench_training`] on plant type `S`.
pub(crate) fn bench_training_on<S: Plant>(
    system: &S,
    config: &ExperimentConfig,
    plan: &TrainingBenchPlan,
) -> Result<Vec<IterationTiming>> {
    let AlgorithmConfig::Ccac(method) = &config.algorithm else {
        anyhow::bail!("bench --training needs a CCAC experiment");
    };
    let mut variants = Vec::with_capacity(plan.precisions.len() * plan.threads.len());
    for (&precision, &threads) in plan.precisions.iter().flat_map(|p| plan.threads.iter().map(move |t| (p, t))) {
        let mut c = method.config().clone();
        c.precision = precision;
        let checked = CcacMethod::check(c, "algorithm").map_err(|e| InputError(e.into()))?;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
        let trainer = checked.trainer(system, &config.initial, config.seed, None).map_err(|e| InputError(e.into()))?;
        let bytes = trainer.workspace_bytes();
        variants.push(Variant {
            precision,
            threads,
            pool,
            trainer,
            bytes,
            seconds: vec![],
            floors: vec![],
            uncut_floors: vec![],
            together: vec![],
            trips: vec![],
        });
    }
    let mut trip = MemoryTrip::new(variants.iter().fold(0.0, |a: f64, v| a.max(v.bytes)))?;
    for round in 0..plan.warmup {
        for v in variants.iter_mut() {
            v.pool.install(|| v.trainer.next_iter())?;
        }
        eprintln!("untimed round {} of {}", round + 1, plan.warmup);
    }
    let metered: Vec<Metered> =
        variants.iter_mut().map(|v| Metered::iteration(&v.pool, &mut v.trainer, v.threads)).collect::<Result<_>>()?;
    let (steal, latest_alone) = timed_rounds(&mut variants, &metered, plan.iterations, &mut trip)?;
    let timings = variants
        .into_iter()
        .zip(metered)
        .map(|(v, m)| IterationTiming {
            shapes: ShapeTiming::of(&m.products, &latest_alone[&(v.precision == Precision::F32)]),
            precision: v.precision,
            threads: v.threads,
            median: median(&v.seconds),
            seconds: v.seconds,
            flops: m.products.flops(),
            uncut_flops: m.products.uncut_tally().flops(),
            floor: median(&v.floors),
            floors: v.floors,
            uncut_floors: v.uncut_floors,
            together_floors: v.together,
            workspace_bytes: v.bytes,
            trips: v.trips,
            product_share: m.products.seconds / m.thread_seconds,
            phase_shares: PhaseShares::of(&m.phases, m.thread_seconds),
            serial_share: m.serial_share,
            steal: steal.clone(),
        })
        .collect();
    Ok(timings)
}

/// Seconds of one product alone, by shape, for each number type (`true`
/// for f32).
type AloneTimes = BTreeMap<bool, BTreeMap<ProductShape, f64>>;

/// One variant's pool and trainer, its stored workspaces' bytes, and what
/// the timed rounds measured of it.
struct Variant<T> {
    precision: Precision,
    threads: usize,
    pool: rayon::ThreadPool,
    trainer: T,
    bytes: f64,
    seconds: Vec<f64>,
    floors: Vec<f64>,
    uncut_floors: Vec<f64>,
    together: Vec<f64>,
    trips: Vec<f64>,
}

/// Runs `iterations` timed rounds: each variant's iteration (a number
/// type's variants back to back), then its floor (from its metered
/// products) alone and with its threads together, and its trip to memory.
/// Returns each round's steal share and the last round's times of one
/// product alone.
fn timed_rounds<T: Trainer + Send>(
    variants: &mut [Variant<T>],
    metered: &[Metered],
    iterations: usize,
    trip: &mut MemoryTrip,
) -> Result<(Vec<Option<f64>>, AloneTimes)> {
    let mut steal = Vec::with_capacity(iterations);
    let mut latest_alone = AloneTimes::new();
    let precisions: Vec<Precision> = variants.iter().map(|v| v.precision).collect();
    for round in 0..iterations {
        let round_start = CpuTimes::now();
        // Variants of one number type have the same products: their
        // shapes are timed once per round (and their trip once per thread
        // count); the last round's times are kept for the per-shape table.
        latest_alone.clear();
        let mut round_times = RoundTimes::default();
        for group in same_precision_runs(&round_order(variants.len(), round), &precisions) {
            // A number type's thread counts run back to back, before the
            // timings beside them, so that the host's speed, which drifts
            // over seconds, is nearly the same in the iterations compared.
            for &k in &group {
                let v = &mut variants[k];
                let start = Instant::now();
                v.pool.install(|| v.trainer.next_iter())?;
                v.seconds.push(start.elapsed().as_secs_f64());
            }
            for &k in &group {
                let v = &mut variants[k];
                let alone = latest_alone.entry(v.precision == Precision::F32).or_default();
                v.time_beside(&metered[k].products, alone, &mut round_times, trip);
            }
        }
        steal.push(round_start.zip(CpuTimes::now()).and_then(|(a, b)| b.steal_share_since(&a)));
        eprintln!("round {} of {}", round + 1, iterations);
    }
    Ok((steal, latest_alone))
}

/// What a round has timed so far that another variant of the same number
/// type and thread count reuses, keyed by (f32, threads).
#[derive(Default)]
struct RoundTimes {
    together: BTreeMap<(bool, usize), BTreeMap<ProductShape, f64>>,
    trips: BTreeMap<(bool, usize), f64>,
}

impl<T> Variant<T> {
    /// After this variant's timed iteration: its floor from `products` at
    /// the times of one product alone in `alone`, the floor with its
    /// threads together, and its trip to memory.
    fn time_beside(
        &mut self,
        products: &ProductTally,
        alone: &mut BTreeMap<ProductShape, f64>,
        round: &mut RoundTimes,
        trip: &mut MemoryTrip,
    ) {
        let key = (self.precision == Precision::F32, self.threads);
        let floor = floor_seconds(products, alone) / self.threads as f64;
        self.floors.push(floor);
        self.uncut_floors.push(floor_seconds(&products.uncut_tally(), alone) / self.threads as f64);
        let together = match self.threads {
            1 => floor,
            _ => together_floor_seconds(products, &self.pool, round.together.entry(key).or_default()),
        };
        self.together.push(together);
        self.trips.push(*round.trips.entry(key).or_insert_with(|| trip.time(self.bytes, &self.pool)));
    }
}

/// One iteration run with the meters on.
struct Metered {
    products: ProductTally,
    phases: PhaseTally,
    thread_seconds: f64,
    serial_share: f64,
}

impl Metered {
    /// Runs `trainer`'s next iteration in `pool` (of `threads`) metered.
    fn iteration(pool: &rayon::ThreadPool, trainer: &mut (impl Trainer + Send), threads: usize) -> Result<Self> {
        product_meter::start();
        phase_meter::start();
        let start = Instant::now();
        let run = pool.install(|| trainer.next_iter());
        let wall = start.elapsed().as_secs_f64();
        let (products, phases) = (product_meter::stop(), phase_meter::stop());
        run?;
        let serial_share = 1.0 - phases.seconds(Phase::Parallel) / wall;
        Ok(Self { products, phases, thread_seconds: wall * threads as f64, serial_share })
    }
}

/// The variants' order in round `round`: forwards, then backwards.
fn round_order(variants: usize, round: usize) -> Vec<usize> {
    let order = 0..variants;
    if round.is_multiple_of(2) {
        order.collect()
    } else {
        order.rev().collect()
    }
}

/// `order` cut where the number type changes: the runs of consecutive
/// variants of one number type (`precisions[k]` is variant `k`'s).
fn same_precision_runs(order: &[usize], precisions: &[Precision]) -> Vec<Vec<usize>> {
    let mut runs: Vec<Vec<usize>> = Vec::new();
    for &k in order {
        match runs.last_mut() {
            Some(run) if precisions[run[0]] == precisions[k] => run.push(k),
            _ => runs.push(vec![k]),
        }
    }
    runs
}

/// Seconds the tallied products take on one thread at the times of one
/// product alone in `alone`; a shape not there yet is timed now.
fn floor_seconds(tally: &ProductTally, alone: &mut BTreeMap<ProductShape, f64>) -> f64 {
    tally.seconds_at(alone, |shape| product_meter::time_per_call(shape, BATCH_SECONDS))
}

/// The median over rounds of `numerators[i] / denominators[i]`.
fn median_ratio(numerators: &[f64], denominators: &[f64]) -> f64 {
    median(&round_ratios(numerators, denominators))
}

/// Each round's `numerators[i] / denominators[i]`.
fn round_ratios(numerators: &[f64], denominators: &[f64]) -> Vec<f64> {
    numerators.iter().zip(denominators).map(|(a, b)| a / b).collect()
}

/// The `q`-quantile of `xs` (`0 <= q <= 1`), interpolated linearly between
/// the sorted values; NaN for no values.
fn quantile(xs: &[f64], q: f64) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let Some(last) = v.len().checked_sub(1) else { return f64::NAN };
    let position = q.clamp(0.0, 1.0) * last as f64;
    let (below, fraction) = (position.floor() as usize, position.fract());
    let above = (below + 1).min(last);
    v[below] + fraction * (v[above] - v[below])
}

/// The middle of `xs`: the mean of the two middle values when their number
/// is even.
pub(crate) fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(seconds: Vec<f64>, floors: Vec<f64>) -> IterationTiming {
        let rounds = seconds.len();
        IterationTiming::of_rounds(1, seconds, floors, vec![0.0; rounds], vec![None; rounds])
    }

    #[test]
    fn quantiles_interpolate_between_the_sorted_values() {
        let xs = [4.0, 1.0, 3.0, 2.0, 5.0];
        assert_eq!(quantile(&xs, 0.0), 1.0);
        assert_eq!(quantile(&xs, 0.25), 2.0);
        assert_eq!(quantile(&xs, 0.5), median(&xs));
        assert_eq!(quantile(&xs, 1.0), 5.0);
        assert_eq!(quantile(&[1.0, 2.0], 0.25), 1.25);
        assert!(quantile(&[], 0.5).is_nan());
        // Rounds 4/2, 3/2, 2/2, 8/2: ratios 2, 1.5, 1, 4.
        let (one, two) = (timing(vec![4.0, 3.0, 2.0, 8.0], vec![1.0; 4]), timing(vec![2.0; 4], vec![1.0; 4]));
        assert_eq!(one.speedup_quartiles_to(&two), (1.375, 2.5));
    }

    #[test]
    fn ratios_pair_each_round_with_its_own_floor() {
        // Per round 1/1, 4/1, 2/4: median ratio 1, while the ratio of the
        // medians would be 2 / 1.
        let t = timing(vec![1.0, 4.0, 2.0], vec![1.0, 1.0, 4.0]);
        assert_eq!(t.floor_multiple(), 1.0);
        assert_eq!(t.median / t.floor, 2.0);
        // Per round 1/1, 4/1, 2/0.5: median 4, the medians' ratio 2 / 1.
        let faster = timing(vec![1.0, 1.0, 0.5], vec![1.0; 3]);
        assert_eq!(t.speedup_to(&faster), 4.0);
        assert_eq!(t.median / faster.median, 2.0);
    }

    #[test]
    fn the_quiet_speedup_keeps_only_rounds_known_to_be_quiet() {
        let mut one = timing(vec![2.0, 2.0, 2.0, 2.0], vec![1.0; 4]);
        one.steal = vec![Some(0.0), Some(0.3), None, Some(0.01)];
        // Per round 2/1, 2/2, 2/1.6, 2/1.25: under 2% are rounds 0 and 3
        // (1.8 being the median of 2 and 1.6), under 50% rounds 0, 1 and 3.
        let two = timing(vec![1.0, 2.0, 1.6, 1.25], vec![1.0; 4]);
        assert_eq!(one.quiet_speedup_to(&two, 0.02), Some((1.8, 2)));
        assert_eq!(one.quiet_speedup_to(&two, 0.5), Some((1.6, 3)));
        one.steal = vec![None; 4];
        assert_eq!(one.quiet_speedup_to(&two, 0.02), None);
    }

    #[test]
    fn the_products_speedup_pairs_each_rounds_floors_with_the_threads_together() {
        // On one thread the floor with the threads together is the floor.
        let one = timing(vec![2.0; 3], vec![1.0, 1.0, 4.0]);
        assert_eq!(one.together_floors, one.floors);
        let mut two = timing(vec![1.0; 3], vec![0.5, 0.5, 2.0]);
        two.together_floors = vec![1.0, 0.5, 1.0];
        // Per round 1/1, 1/0.5, 4/1: median 2, while the ratio of the
        // medians would be 1 / 1.
        assert_eq!(one.products_speedup_to(&two), 2.0);
        // Per round 1/1, 1/0.5, 1/1.
        assert_eq!(two.together_floor_multiple(), 1.0);
        assert_eq!(two.floor_multiple(), 2.0);
    }

    #[test]
    fn every_other_round_runs_the_variants_backwards() {
        assert_eq!(round_order(3, 0), [0, 1, 2]);
        assert_eq!(round_order(3, 1), [2, 1, 0]);
        assert_eq!(round_order(3, 2), [0, 1, 2]);
        assert!(round_order(0, 1).is_empty());
    }

    #[test]
    fn a_number_types_variants_run_together_in_round_order() {
        let precisions = [Precision::F32, Precision::F32, Precision::F64, Precision::F64];
        assert_eq!(same_precision_runs(&round_order(4, 0), &precisions), [vec![0, 1], vec![2, 3]]);
        assert_eq!(same_precision_runs(&round_order(4, 1), &precisions), [vec![3, 2], vec![1, 0]]);
        let mixed = [Precision::F32, Precision::F64, Precision::F32];
        assert_eq!(same_precision_runs(&[0, 1, 2], &mixed), [vec![0], vec![1], vec![2]]);
        assert!(same_precision_runs(&[], &mixed).is_empty());
    }
}
