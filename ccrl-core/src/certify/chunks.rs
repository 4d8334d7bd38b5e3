//! Fixed chunks of independent trajectories, simulated in parallel and
//! returned in chunk order, so that reductions over them give the same bits
//! on any number of threads.

use super::closed_loop::ClosedLoop;
use super::CertifySettings;
use crate::policy::Policy;
use crate::rng::{stream, Purpose, StreamRng};
use crate::System;
use rayon::prelude::*;

/// The buffers one chunk works in.
pub struct ChunkWork<'a, S: System, P: Policy> {
    /// The chunk's stream `(seed, Certify, key, chunk)`.
    pub rng: StreamRng,
    /// The closed loop.
    pub sim: ClosedLoop<'a, S, P>,
    /// A start state.
    pub start: Vec<f64>,
    /// A noise sequence, `horizon * q` values.
    pub noise: Vec<f64>,
}

/// Runs `work(buffers, rows)` on chunks `first..` of `chunk` trajectories
/// covering `size` in all, in parallel; results in chunk order.
#[allow(clippy::too_many_arguments)]
pub fn map_chunks<S, P, T, F>(
    system: &S,
    policy: &P,
    settings: &CertifySettings,
    key: u64,
    first: u64,
    size: u64,
    chunk: u64,
    work: F,
) -> Vec<T>
where
    S: System,
    P: Policy,
    T: Send,
    F: Fn(&mut ChunkWork<'_, S, P>, u64) -> T + Sync,
{
    (0..size.div_ceil(chunk))
        .into_par_iter()
        .map(|c| {
            let mut buffers = ChunkWork {
                rng: stream(settings.seed, Purpose::Certify, key, first + c),
                sim: ClosedLoop::new(system, policy, settings.horizon),
                start: vec![0.0; system.state_dim()],
                noise: vec![0.0; settings.horizon * system.noise_dim()],
            };
            work(&mut buffers, chunk.min(size - c * chunk))
        })
        .collect()
}
