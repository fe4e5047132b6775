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
use rand::rngs::{ChaCha12Rng, StdRng};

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

/// [`seeded_rng`]'s stream from a generator whose position can be read and set: ChaCha12 is
/// the algorithm behind `StdRng` (rand 0.10), seeded the same way, so the words are the same.
pub fn seeded_stream(parts: &[u64]) -> ChaCha12Rng {
    ChaCha12Rng::seed_from_u64(mix_seed(parts))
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

#[cfg(test)]
mod tests {
    use rand::{Rng, RngExt};

    use super::*;

    /// The resumable stream gives `seeded_rng`'s words, and set to a position it read before,
    /// the words from there.
    #[test]
    fn the_resumable_stream_is_the_seeded_generators_and_resumes_where_it_was() {
        let mut rng = seeded_rng(&[5, 6]);
        let mut stream = seeded_stream(&[5, 6]);
        let mut words = Vec::new();
        for i in 0..100 {
            let (a, b) = if i % 3 == 0 {
                (u64::from(rng.next_u32()), u64::from(stream.next_u32()))
            } else {
                (rng.next_u64(), stream.next_u64())
            };
            assert_eq!(a, b, "word {i}");
            let position = stream.get_word_pos();
            let value: f64 = stream.random();
            assert_eq!(value.to_bits(), rng.random::<f64>().to_bits());
            words.push((position, value));
        }
        let mut resumed = seeded_stream(&[5, 6]);
        for (position, value) in words.into_iter().rev() {
            resumed.set_word_pos(position);
            assert_eq!(resumed.random::<f64>().to_bits(), value.to_bits());
        }
    }
}
