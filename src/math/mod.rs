//! The numerical core: kernels, Gaussian processes, hyperparameter sampling, acquisition
//! functions and their maximiser. Pure and synchronous: no I/O, no clocks, no global state;
//! randomness comes from explicitly seeded generators.

pub mod acquisition;
pub mod design;
pub mod gp;
pub mod hyperparameters;
pub mod kernel;
pub mod lattice;
pub mod maximise;
pub mod mixture;
pub mod normal;
pub mod prior_mean;
pub mod simd;
pub mod slice;

use rand::SeedableRng;
use rand::rngs::StdRng;

/// One seed from a list of integers (study seed, stream tag, counters), mixed by SplitMix64 so
/// that neighbouring inputs give unrelated streams.
pub fn mix_seed(parts: &[u64]) -> u64 {
    parts
        .iter()
        .fold(0x9E37_79B9_7F4A_7C15, |h, &p| splitmix64(h ^ p))
}

/// A generator seeded by [`mix_seed`] of `parts`.
pub fn seeded_rng(parts: &[u64]) -> StdRng {
    StdRng::seed_from_u64(mix_seed(parts))
}

/// The Euclidean distance between two points.
pub fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
