//! Expected improvement, the unscented transform's sigma points, and their combination.

use faer::{Mat, MatRef};

use super::normal;

/// EI for maximisation of a Gaussian prediction N(mean, sd^2) over `incumbent` (paper eq. 3):
/// (mean - y*) Phi(z) + sd phi(z), z = (mean - y*) / sd; max(0, mean - y*) when sd = 0.
pub fn expected_improvement(mean: f64, sd: f64, incumbent: f64) -> f64 {
    let gap = mean - incumbent;
    if sd <= 0.0 {
        return gap.max(0.0);
    }
    let z = gap / sd;
    (gap * normal::cdf(z) + sd * normal::pdf(z)).max(0.0)
}

/// The 2d + 1 sigma points of the unscented transform for input noise N(0, diag(sd^2)),
/// as offsets from the mean, with their weights (paper eq. 5-6):
/// x0 = x, x(+-i) = x +- (sqrt((d + k) Sigma))_i, w0 = k / (d + k), w(+-i) = 1 / (2 (d + k)).
/// For a diagonal Sigma the matrix square root's i-th column is sqrt(d + k) sd_i e_i.
///
/// Sigma points are not clipped to the unit cube: the input noise really does move the hand past
/// the search bounds, and the GP extrapolates there (towards the data mean, with growing
/// variance). This follows the method authors' code; clipping would pile the noise's mass onto
/// the boundary and make boundary points look safer than they are.
#[derive(Debug, Clone, PartialEq)]
pub struct SigmaPoints {
    offsets: Vec<Vec<f64>>,
    weights: Vec<f64>,
}

impl SigmaPoints {
    pub fn new(noise_sd: &[f64], k: f64) -> Self {
        let d = noise_sd.len();
        let scale = (d as f64 + k).sqrt();
        let mut offsets = vec![vec![0.0; d]];
        let mut weights = vec![k / (d as f64 + k)];
        for sign in [1.0, -1.0] {
            for (i, sd) in noise_sd.iter().enumerate() {
                let mut o = vec![0.0; d];
                o[i] = sign * scale * sd;
                offsets.push(o);
                weights.push(1.0 / (2.0 * (d as f64 + k)));
            }
        }
        Self { offsets, weights }
    }

    pub fn len(&self) -> usize {
        self.weights.len()
    }

    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }

    pub fn offsets(&self) -> &[Vec<f64>] {
        &self.offsets
    }

    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The sigma points of every row of `points`: row `p * len() + s` is sigma point `s` of `p`.
    pub fn expand(&self, points: MatRef<'_, f64>) -> Mat<f64> {
        let s = self.len();
        Mat::from_fn(points.nrows() * s, points.ncols(), |r, c| {
            points[(r / s, c)] + self.offsets[r % s][c]
        })
    }

    /// Weighted sums over each consecutive group of `len()` values (the inverse of [`Self::expand`]).
    pub fn combine(&self, values: &[f64]) -> Vec<f64> {
        values
            .chunks_exact(self.len())
            .map(|g| g.iter().zip(&self.weights).map(|(v, w)| v * w).sum())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_points_match_the_noise_moments() {
        let sd = [0.03, 0.05, 0.01];
        for k in [0.0, 1.0, 2.5] {
            let sp = SigmaPoints::new(&sd, k);
            assert_eq!(sp.len(), 2 * sd.len() + 1);
            let total: f64 = sp.weights().iter().sum();
            assert!((total - 1.0).abs() < 1e-14);
            let x = Mat::from_fn(1, 3, |_, c| [0.2, 0.5, 0.9][c]);
            let pts = sp.expand(x.as_ref());
            for c in 0..3 {
                let mean: f64 = (0..sp.len()).map(|r| sp.weights()[r] * pts[(r, c)]).sum();
                assert!((mean - x[(0, c)]).abs() < 1e-14);
            }
            for a in 0..3 {
                for b in 0..3 {
                    let cov: f64 = (0..sp.len())
                        .map(|r| {
                            sp.weights()[r] * (pts[(r, a)] - x[(0, a)]) * (pts[(r, b)] - x[(0, b)])
                        })
                        .sum();
                    let expected = if a == b { sd[a] * sd[a] } else { 0.0 };
                    assert!((cov - expected).abs() < 1e-15, "k={k} cov[{a}{b}]={cov}");
                }
            }
        }
    }

    #[test]
    fn ei_equals_a_numerical_integral_of_the_improvement() {
        for &(mean, sd, best) in &[
            (0.3, 0.2, 0.5),
            (1.0, 0.5, 0.2),
            (-2.0, 0.1, -1.5),
            (0.0, 1.0, 0.0),
        ] {
            // Integrate max(0, y - best) N(y; mean, sd) over mean +- 12 sd by Simpson's rule.
            let (a, b, n) = (mean - 12.0 * sd, mean + 12.0 * sd, 20_000);
            let h = (b - a) / n as f64;
            let g = |y: f64| (y - best).max(0.0) * normal::pdf((y - mean) / sd) / sd;
            let mut sum = g(a) + g(b);
            for i in 1..n {
                let w = if i % 2 == 1 { 4.0 } else { 2.0 };
                sum += w * g(a + i as f64 * h);
            }
            let numeric = sum * h / 3.0;
            let closed = expected_improvement(mean, sd, best);
            assert!(
                (closed - numeric).abs() < 1e-8 * (1.0 + numeric),
                "{closed} vs {numeric}"
            );
        }
        assert_eq!(expected_improvement(2.0, 0.0, 1.5), 0.5);
    }
}
