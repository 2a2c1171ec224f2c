//! Seeding for generated data: every sample draws from its own generator,
//! derived from `(seed, stream, index)`, so a dataset is identical whatever the
//! number of threads or the order in which samples are made.
use rand::rngs::StdRng;
use rand::SeedableRng;

/// Named streams, so that changing how one part of a sample is drawn (say the
/// background) leaves every other part of every sample unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    Scene = 1,
    Pose = 2,
    Background = 3,
    Occluder = 4,
    Subset = 5,
    Augment = 6,
    Render = 7,
    /// Which dataset of a training mixture each draw takes from.
    Mixture = 8,
    /// Shard orders and shuffle buffers of streamed training data.
    Shuffle = 9,
}

/// SplitMix64's increment (2^64 / golden ratio): the generator's k-th output from
/// state `s` is `splitmix64(s + k * GOLDEN_GAMMA)`.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's finaliser: a bijective 64-bit mix with good avalanche.
pub const fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(GOLDEN_GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The 64-bit key of `(seed, stream, index)`.
pub fn key(seed: u64, stream: Stream, index: u64) -> u64 {
    splitmix64(splitmix64(splitmix64(seed) ^ stream as u64) ^ index)
}

/// A generator for one sample's stream.
pub fn sample_rng(seed: u64, stream: Stream, index: u64) -> StdRng {
    StdRng::seed_from_u64(key(seed, stream, index))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_and_indices_give_distinct_reproducible_draws() {
        let a: u64 = sample_rng(7, Stream::Pose, 3).random();
        let b: u64 = sample_rng(7, Stream::Pose, 3).random();
        let c: u64 = sample_rng(7, Stream::Pose, 4).random();
        let d: u64 = sample_rng(7, Stream::Scene, 3).random();
        let e: u64 = sample_rng(8, Stream::Pose, 3).random();
        assert_eq!(a, b);
        assert!(a != c && a != d && a != e && c != d);
    }
}
