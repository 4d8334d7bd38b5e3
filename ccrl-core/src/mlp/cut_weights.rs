//! The weights of a lean tape's passes cut to the live units, kept from
//! one batch to the next while the live units stay the same.
//!
//! On the car-following task the live units of a hidden layer repeat from
//! one step to the next in 70-88% of the steps, and a rollout runs the
//! same weights over all of its steps. Cutting a 64 x 64 layer to its
//! live rows moves a few thousand weights one by one, so gathering the
//! block again for the same units costs as much as several of the
//! element-wise passes. A block can be kept only while the weights it was
//! cut from stay the same, which nothing in a `&[T]` can show cheaply:
//! so the cache keeps blocks only for a scratch whose owner says whenever
//! its weights change ([`CutWeights::new_weights`]); any other scratch
//! cuts every block afresh.

use super::live_units::{gather, LiveUnits};

/// Which pass cuts a layer's weights: the forward pass cuts only the rows
/// (the live units below), the reverse pass the rows and the columns.
#[derive(Debug, Clone, Copy)]
pub(super) enum Pass {
    /// The forward pass.
    Forward,
    /// The reverse pass.
    Reverse,
}

/// One layer's block for one pass, and the units it was cut to.
#[derive(Debug, Clone, Default)]
struct CutBlock<T> {
    /// Whether `block` holds the cut of the current weights to `units`.
    valid: bool,
    /// The live rows and columns (`None`: all) the block was cut to.
    units: (Option<Vec<usize>>, Option<Vec<usize>>),
    block: Vec<T>,
}

impl<T> CutBlock<T> {
    /// Whether the block was cut to these units.
    fn holds(&self, rows: Option<&LiveUnits>, cols: Option<&LiveUnits>) -> bool {
        let same = |kept: &Option<Vec<usize>>, asked: Option<&LiveUnits>| match (kept, asked) {
            (None, None) => true,
            (Some(kept), Some(asked)) => kept.as_slice() == asked.units(),
            _ => false,
        };
        self.valid && same(&self.units.0, rows) && same(&self.units.1, cols)
    }

    /// Records the units a block was just cut to.
    fn remember(&mut self, rows: Option<&LiveUnits>, cols: Option<&LiveUnits>) {
        let keep = |kept: &mut Option<Vec<usize>>, asked: Option<&LiveUnits>| match asked {
            None => *kept = None,
            Some(units) => {
                let kept = kept.get_or_insert_with(Vec::new);
                kept.clear();
                kept.extend_from_slice(units.units());
            }
        };
        keep(&mut self.units.0, rows);
        keep(&mut self.units.1, cols);
        self.valid = true;
    }
}

/// The cut blocks of every layer and pass of one scratch.
#[derive(Debug, Clone, Default)]
pub(super) struct CutWeights<T> {
    /// Whether the scratch's owner says whenever its weights change
    /// ([`CutWeights::new_weights`]): only then are blocks kept from one
    /// batch to the next.
    trusted: bool,
    /// Two per layer: the forward pass's, then the reverse pass's.
    blocks: Vec<CutBlock<T>>,
}

impl<T> CutWeights<T> {
    /// Drops every block, the weights having changed; from then on,
    /// blocks are kept from batch to batch until the next call. For an
    /// owner that calls it whenever its weights change.
    pub(super) fn new_weights(&mut self) {
        self.forget();
        self.trusted = true;
    }

    /// Starts a pass: an untrusted scratch cuts every block afresh.
    pub(super) fn start_pass(&mut self) {
        if !self.trusted {
            self.forget();
        }
    }

    fn forget(&mut self) {
        self.blocks.iter_mut().for_each(|b| b.valid = false);
    }
}

impl<T: Copy + Default> CutWeights<T> {
    /// Room for the blocks of `layers` layers of at most `largest` weights.
    pub(super) fn new(layers: usize, largest: usize) -> Self {
        let block = || CutBlock { valid: false, units: (None, None), block: vec![T::default(); largest] };
        Self { trusted: false, blocks: (0..2 * layers).map(|_| block()).collect() }
    }

    /// Layer `l`'s weights (`weights`, `height` rows, column-major) on the
    /// rows and columns `units` for `pass`, cut now or kept from the last
    /// batch cut to the same units.
    pub(super) fn cut(
        &mut self,
        (l, pass): (usize, Pass),
        (weights, height): (&[T], usize),
        (rows, cols): (Option<&LiveUnits>, Option<&LiveUnits>),
    ) -> &[T] {
        let slot = &mut self.blocks[2 * l + matches!(pass, Pass::Reverse) as usize];
        let len = rows.map_or(height, LiveUnits::len) * cols.map_or(weights.len() / height, LiveUnits::len);
        if !slot.holds(rows, cols) {
            gather(&mut slot.block, (weights, height), rows, cols);
            slot.remember(rows, cols);
        }
        &slot.block[..len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3 x 2 layer's weights, column-major, every entry `base + k`.
    fn weights(base: f64) -> Vec<f64> {
        (0..6).map(|k| base + k as f64).collect()
    }

    fn units(width: usize, live: &[bool]) -> LiveUnits {
        let mut units = LiveUnits::with_width(width);
        units.set_from_flags(live);
        units
    }

    #[test]
    fn an_untold_scratch_cuts_every_pass_afresh() {
        let mut cuts = CutWeights::<f64>::new(1, 6);
        let rows = units(3, &[true, false, true]);
        cuts.start_pass();
        assert_eq!(cuts.cut((0, Pass::Forward), (&weights(0.0), 3), (Some(&rows), None)), &[0.0, 2.0, 3.0, 5.0]);
        cuts.start_pass();
        assert_eq!(cuts.cut((0, Pass::Forward), (&weights(10.0), 3), (Some(&rows), None)), &[10.0, 12.0, 13.0, 15.0]);
    }

    #[test]
    fn a_told_scratch_keeps_a_block_while_the_units_and_weights_stay() {
        let mut cuts = CutWeights::<f64>::new(1, 6);
        let (rows, cols) = (units(3, &[true, false, true]), units(2, &[false, true]));
        cuts.new_weights();
        cuts.start_pass();
        assert_eq!(cuts.cut((0, Pass::Reverse), (&weights(0.0), 3), (Some(&rows), Some(&cols))), &[3.0, 5.0]);
        // Weights changed without telling the scratch: the kept block
        // shows it was not cut again.
        cuts.start_pass();
        assert_eq!(cuts.cut((0, Pass::Reverse), (&weights(10.0), 3), (Some(&rows), Some(&cols))), &[3.0, 5.0]);
        // Other units, or the other pass, are cut afresh.
        let fewer = units(3, &[true, false, false]);
        assert_eq!(cuts.cut((0, Pass::Reverse), (&weights(10.0), 3), (Some(&fewer), Some(&cols))), &[13.0]);
        assert_eq!(cuts.cut((0, Pass::Forward), (&weights(10.0), 3), (Some(&rows), None)), &[10.0, 12.0, 13.0, 15.0]);
        // Told of new weights, it cuts them.
        cuts.new_weights();
        assert_eq!(cuts.cut((0, Pass::Reverse), (&weights(20.0), 3), (Some(&fewer), Some(&cols))), &[23.0]);
    }
}
