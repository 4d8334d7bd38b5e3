//! The time a run's stored workspaces take to go out to memory and come
//! back, measured on their own: the part of a training iteration that its
//! product floor leaves out.
//!
//! In the stored form every chunk's forward pass writes its tapes and
//! trajectories, and the reverse pass reads them back only after all
//! chunks have run forward, long after they have left the caches. So each
//! iteration sends about the workspaces' bytes to memory and back however
//! its arithmetic is arranged. This module times that trip alone, the way
//! the iteration makes it: written in 64 KB pieces with streaming stores
//! ([`copy_streaming`]), read back piece by piece in reverse order.

use anyhow::{Context, Result};
use ccrl_core::stream_copy::copy_streaming;
use rayon::prelude::*;
use std::time::Instant;

/// One piece of the trip, about one step's hidden layer of a 256-row
/// chunk in `f32`.
const PIECE: usize = 16 * 1024;

/// A buffer the size of some workspaces, and a piece of values to fill it
/// with.
pub struct MemoryTrip {
    buffer: Vec<f32>,
    piece: Vec<f32>,
}

impl MemoryTrip {
    /// Room for a trip of up to `bytes`; fails with the size when the
    /// machine cannot give it.
    pub fn new(bytes: f64) -> Result<Self> {
        let values = (bytes.max(0.0) / std::mem::size_of::<f32>() as f64).ceil() as usize;
        let mut buffer = Vec::new();
        buffer.try_reserve_exact(values).with_context(|| {
            format!("bench --training: cannot allocate {:.0} MB to time the trip to memory", bytes / 1e6)
        })?;
        buffer.resize(values, 0.0);
        let piece = (0..PIECE).map(|i| (i % 251) as f32).collect();
        Ok(Self { buffer, piece })
    }

    /// Seconds to write the first `bytes` of the buffer past the caches
    /// and read them back in reverse piece order, the bytes shared out
    /// among `pool`'s threads in contiguous parts (as the chunks are).
    pub fn time(&mut self, bytes: f64, pool: &rayon::ThreadPool) -> f64 {
        let values = ((bytes.max(0.0) / std::mem::size_of::<f32>() as f64).ceil() as usize).min(self.buffer.len());
        let part = values.div_ceil(pool.current_num_threads()).div_ceil(PIECE).max(1) * PIECE;
        let (out, piece) = (&mut self.buffer[..values], &self.piece);
        let start = Instant::now();
        pool.install(|| out.par_chunks_mut(part).for_each(|part| round_trip(part, piece)));
        start.elapsed().as_secs_f64()
    }
}

/// Writes `out` from `piece` with streaming stores, a piece at a time,
/// then reads it back from its last piece to its first.
fn round_trip(out: &mut [f32], piece: &[f32]) {
    for dst in out.chunks_mut(PIECE) {
        copy_streaming(dst, &piece[..dst.len()]);
    }
    let total: f32 = out.chunks(PIECE).rev().map(piece_sum).sum();
    std::hint::black_box(total);
}

/// A piece's sum over sixteen lanes, so that the read is not held up by
/// one chain of additions.
fn piece_sum(piece: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 16];
    let mut whole = piece.chunks_exact(16);
    for values in whole.by_ref() {
        lanes.iter_mut().zip(values).for_each(|(l, v)| *l += v);
    }
    lanes.iter().sum::<f32>() + whole.remainder().iter().sum::<f32>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trip_writes_what_it_reads_back() {
        let mut trip = MemoryTrip::new(3.0 * PIECE as f64 * 4.0 + 40.0).unwrap();
        assert_eq!(trip.buffer.len(), 3 * PIECE + 10);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        assert!(trip.time(1e12, &pool) > 0.0, "a trip longer than the buffer is cut to it");
        // Two parts (two pieces, then one piece and ten values): every
        // piece, the short last one included, holds the source's values.
        for piece in trip.buffer.chunks(PIECE) {
            assert_eq!(piece, &trip.piece[..piece.len()]);
        }
    }

    #[test]
    fn the_piece_sum_adds_every_value() {
        let values: Vec<f32> = (0..37).map(|i| i as f32).collect();
        assert_eq!(piece_sum(&values), (0..37).sum::<i32>() as f32);
    }

    #[test]
    fn a_trip_too_large_for_the_machine_is_an_error_not_an_abort() {
        let err = MemoryTrip::new(1e19).err().expect("no machine has 10 EB");
        assert!(format!("{err:#}").contains("cannot allocate"), "{err:#}");
    }
}
