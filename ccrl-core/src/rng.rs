//! Deterministic random streams.
//!
//! Every random draw in ccrl comes from a stream named by a key
//! `(seed, purpose, iteration, chunk)`. A chunk of trajectories therefore
//! sees the same noise however the chunks are spread over threads, which is
//! what makes results depend on the seed alone.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator behind every stream: portable and reproducible across
/// platforms and releases of ccrl's dependencies.
pub type StreamRng = ChaCha8Rng;

/// What a stream is used for; distinct purposes never share draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum Purpose {
    /// Network weight initialisation.
    Init = 1,
    /// Training rollouts.
    Train = 2,
    /// Monte Carlo estimation of the safe probability after training.
    EvalSafety = 3,
    /// Long rollouts for the discounted reward after training.
    EvalReward = 4,
    /// Exploration noise of stochastic policies.
    Explore = 5,
    /// Anything else a caller needs (tests, examples).
    Other = 6,
    /// Rare-event certification of a trained controller
    /// ([`crate::certify`]); its own purpose so certifying changes nothing else.
    Certify = 7,
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator for stream `(seed, purpose, iteration, chunk)`.
pub fn stream(seed: u64, purpose: Purpose, iteration: u64, chunk: u64) -> StreamRng {
    let words = [seed, purpose as u64, iteration, chunk];
    let mut key = [0u8; 32];
    let mut h = 0u64;
    for (i, w) in words.iter().enumerate() {
        h = splitmix(h ^ splitmix(*w ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407)));
        key[i * 8..i * 8 + 8].copy_from_slice(&h.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_by_every_key_part() {
        let mut base = stream(1, Purpose::Train, 2, 3);
        let x = base.next_u64();
        for mut other in [
            stream(2, Purpose::Train, 2, 3),
            stream(1, Purpose::EvalSafety, 2, 3),
            stream(1, Purpose::Train, 3, 3),
            stream(1, Purpose::Train, 2, 4),
        ] {
            assert_ne!(x, other.next_u64());
        }
        assert_eq!(x, stream(1, Purpose::Train, 2, 3).next_u64());
    }
}
