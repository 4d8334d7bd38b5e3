//! The units of a ReLU layer that a batch leaves alive, and the gathers
//! that cut a layer's matrices down to them.
//!
//! On a batch of a few hundred rows, a ReLU network leaves many of its
//! hidden units at zero on every row: on the car-following task about 40%
//! of each hidden layer of the actor, from the first iteration to the last.
//! Such a unit adds `0 w` to every sum its values enter, in the next
//! layer's product forward and in the weight gradient and the cotangent
//! below on the way back (where the ReLU's gate has set its cotangent to
//! `+0` too). Leaving those terms out changes no bit: faer's product forms
//! each entry as one chain of multiply-adds from `+0`, a chain from `+0`
//! never holds `-0`, and adding `+-0` to anything but `-0` gives it back.
//! So the lean tape's passes ([`super::lean`]) run every product on the
//! live units alone, and keep only those units on the tape. This holds
//! while the weights and cotangents are finite; where they are not, the
//! dense product's `0 inf = NaN` is lost, and training stops on the
//! non-finite gradient either way.

/// The live units of one hidden layer on the last batch: those with a
/// value other than `+0` on some row, in increasing order.
#[derive(Debug, Clone, Default)]
pub(crate) struct LiveUnits {
    width: usize,
    units: Vec<usize>,
}

impl LiveUnits {
    /// Room for a layer of `width` units, all of them live.
    pub(crate) fn with_width(width: usize) -> Self {
        Self { width, units: (0..width).collect() }
    }

    /// How many units are live.
    pub(crate) fn len(&self) -> usize {
        self.units.len()
    }

    /// Whether every unit of the layer is live.
    pub(crate) fn all(&self) -> bool {
        self.units.len() == self.width
    }

    /// The live units, in increasing order.
    pub(crate) fn units(&self) -> &[usize] {
        &self.units
    }

    /// The live units from `positive[j]`, whether unit `j` kept a
    /// positive value on some row ([`bias_relu_columns_marking`]); a ReLU
    /// writes `+0` for every other value.
    ///
    /// [`bias_relu_columns_marking`]: crate::elementwise::bias_relu_columns_marking
    pub(crate) fn set_from_flags(&mut self, positive: &[bool]) {
        self.units.clear();
        self.units.extend(positive[..self.width].iter().enumerate().filter(|(_, p)| **p).map(|(j, _)| j));
    }

    /// Counts every unit as live, whatever
    /// [`LiveUnits::set_from_flags`] found.
    pub(crate) fn keep_all(&mut self) {
        self.units.clear();
        self.units.extend(0..self.width);
    }

    /// Moves the live columns of `layer` (`rows` rows), in order, to its
    /// front: afterwards `layer[..rows * self.len()]` holds them side by
    /// side.
    pub(crate) fn move_to_front<T: Copy>(&self, layer: &mut [T], rows: usize) {
        for (slot, &unit) in self.units.iter().enumerate() {
            if slot != unit {
                layer.copy_within(unit * rows..(unit + 1) * rows, slot * rows);
            }
        }
    }
}

/// The rows `rows` (all when `None`) and columns `cols` (all when `None`)
/// of the column-major `src` (`height` rows), written column-major into
/// the front of `dst`; returns the part of `dst` written.
pub(crate) fn gather<'d, T: Copy>(
    dst: &'d mut [T],
    (src, height): (&[T], usize),
    rows: Option<&LiveUnits>,
    cols: Option<&LiveUnits>,
) -> &'d mut [T] {
    let width = src.len() / height;
    let row_count = rows.map_or(height, LiveUnits::len);
    let col_count = cols.map_or(width, LiveUnits::len);
    let dst = &mut dst[..row_count * col_count];
    for (c, out) in dst.chunks_exact_mut(row_count.max(1)).enumerate().take(col_count) {
        let j = cols.map_or(c, |u| u.units[c]);
        let column = &src[j * height..(j + 1) * height];
        match rows {
            None => out.copy_from_slice(column),
            Some(units) => out.iter_mut().zip(&units.units).for_each(|(o, &i)| *o = column[i]),
        }
    }
    dst
}

/// Writes the column-major block `block` back where [`gather`] took it
/// from in `dst` (`height` rows).
pub(crate) fn scatter<T: Copy>(
    (dst, height): (&mut [T], usize),
    block: &[T],
    rows: Option<&LiveUnits>,
    cols: Option<&LiveUnits>,
) {
    let width = dst.len() / height;
    let row_count = rows.map_or(height, LiveUnits::len);
    let col_count = cols.map_or(width, LiveUnits::len);
    for (c, part) in block.chunks_exact(row_count.max(1)).enumerate().take(col_count) {
        let j = cols.map_or(c, |u| u.units[c]);
        let column = &mut dst[j * height..(j + 1) * height];
        match rows {
            None => column.copy_from_slice(part),
            Some(units) => part.iter().zip(&units.units).for_each(|(&p, &i)| column[i] = p),
        }
    }
}

/// `Some(units)` when some of them are dead, `None` (take all) otherwise:
/// a layer whose units all live needs no gather.
pub(crate) fn partial(units: &LiveUnits) -> Option<&LiveUnits> {
    (!units.all()).then_some(units)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_columns_move_to_the_front_in_order() {
        let rows = 3;
        // Columns 0 and 3 are dead; column 2 is live on its last row only.
        let mut layer = vec![0.0f32, 0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 7.0, 8.0, 9.0];
        let mut live = LiveUnits::with_width(5);
        live.set_from_flags(&[false, true, true, false, true]);
        live.move_to_front(&mut layer, rows);
        assert_eq!(live.units(), &[1, 2, 4]);
        assert!(!live.all());
        assert_eq!(&layer[..9], &[1.0, 0.0, 2.0, 0.0, 0.0, 5.0, 7.0, 8.0, 9.0]);
    }

    #[test]
    fn a_gathered_block_scatters_back_where_it_came_from() {
        let (height, width) = (4, 3);
        let src: Vec<f64> = (0..height * width).map(|k| k as f64 + 1.0).collect();
        let mut rows = LiveUnits::with_width(height);
        rows.set_from_flags(&[true, false, true, true]);
        let mut cols = LiveUnits::with_width(width);
        cols.set_from_flags(&[true, false, true]);
        let mut block = vec![0.0; height * width];
        let got = gather(&mut block, (&src, height), Some(&rows), Some(&cols)).to_vec();
        // Rows 0, 2, 3 of columns 0 and 2.
        assert_eq!(got, vec![1.0, 3.0, 4.0, 9.0, 11.0, 12.0]);
        let mut dst = vec![0.0; height * width];
        scatter((&mut dst, height), &got, Some(&rows), Some(&cols));
        assert_eq!(dst, vec![1.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0, 9.0, 0.0, 11.0, 12.0]);
    }
}
