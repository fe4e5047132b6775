//! Latin hypercube initial designs (McKay et al. 1979): each of the p strata of every axis holds
//! exactly one point, at a uniformly random position inside it.

use rand::seq::SliceRandom;
use rand::{Rng, RngExt};

/// `points` points in [0, 1]^`dims`.
pub fn latin_hypercube<R: Rng>(points: usize, dims: usize, rng: &mut R) -> Vec<Vec<f64>> {
    let mut design = vec![vec![0.0; dims]; points];
    let mut strata: Vec<usize> = (0..points).collect();
    for k in 0..dims {
        strata.shuffle(rng);
        for (p, &s) in design.iter_mut().zip(&strata) {
            p[k] = (s as f64 + rng.random::<f64>()) / points as f64;
        }
    }
    design
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    #[test]
    fn one_point_per_stratum_on_every_axis() {
        let d = latin_hypercube(20, 3, &mut StdRng::seed_from_u64(3));
        assert_eq!(d.len(), 20);
        for k in 0..3 {
            let mut seen = [false; 20];
            for p in &d {
                assert!((0.0..1.0).contains(&p[k]));
                seen[(p[k] * 20.0) as usize] = true;
            }
            assert!(seen.iter().all(|&s| s));
        }
        assert_eq!(d, latin_hypercube(20, 3, &mut StdRng::seed_from_u64(3)));
    }
}
