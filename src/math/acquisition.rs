//! Expected improvement, the unscented transform's sigma points, and their combination.

use faer::{Mat, MatRef};

use super::normal;
use super::simd::{Isa, multiversion};

/// EI for maximisation of a Gaussian prediction N(mean, sd^2) over `incumbent` (paper eq. 3):
/// (mean - y*) Phi(z) + sd phi(z), z = (mean - y*) / sd; max(0, mean - y*) when sd = 0.
/// Branch-free, so that [`expected_improvements`] vectorises.
#[inline(always)]
pub fn expected_improvement(mean: f64, sd: f64, incumbent: f64) -> f64 {
    let gap = mean - incumbent;
    let positive = sd > 0.0;
    let sd_or_one = if positive { sd } else { 1.0 };
    let z = gap / sd_or_one;
    let ei = gap.mul_add(normal::cdf(z), sd_or_one * normal::pdf(z));
    if positive { ei.max(0.0) } else { gap.max(0.0) }
}

/// EI at many predictions: entry j is [`expected_improvement`] of `means[j]` and
/// `sqrt(variances[j])`, computed on the widest vector unit (same bits on every one).
pub fn expected_improvements(means: &[f64], variances: &[f64], incumbent: f64) -> Vec<f64> {
    let mut out = vec![0.0; means.len()];
    expected_improvements_on(Isa::widest(), means, variances, incumbent, &mut out);
    out
}

#[inline(always)]
fn expected_improvements_into(means: &[f64], variances: &[f64], incumbent: f64, out: &mut [f64]) {
    assert_eq!(means.len(), variances.len(), "one variance per mean");
    for ((o, mean), variance) in out.iter_mut().zip(means).zip(variances) {
        *o = expected_improvement(*mean, variance.sqrt(), incumbent);
    }
}

multiversion! {
    /// [`expected_improvements_into`] on an instruction set.
    fn expected_improvements_on(
        means: &[f64],
        variances: &[f64],
        incumbent: f64,
        out: &mut [f64],
    ) => expected_improvements_into;
}

/// The 2d + 1 sigma points of the unscented transform for input noise N(0, diag(sd^2)),
/// as offsets from the mean, with their weights (paper eq. 5-6):
/// x0 = x, x(+-i) = x +- (sqrt((d + k) Sigma))_i, w0 = k / (d + k), w(+-i) = 1 / (2 (d + k)).
/// For a diagonal Sigma the matrix square root's i-th column is sqrt(d + k) sd_i e_i.
///
/// Unclipped sigma points (the method authors' code) may leave the unit cube, where the GP
/// extrapolates (towards the data mean, with growing variance) and no observation can ever
/// resolve the model; [`SigmaPoints::clipped`] clamps every sigma point into the cube, onto the
/// face it crossed (another reimplementation's choice), so that UEI at the boundary is made of
/// values that observations at the boundary can change.
#[derive(Debug, Clone, PartialEq)]
pub struct SigmaPoints {
    offsets: Vec<Vec<f64>>,
    weights: Vec<f64>,
    clipped: bool,
}

impl SigmaPoints {
    /// Unclipped sigma points.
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
        Self {
            offsets,
            weights,
            clipped: false,
        }
    }

    /// The same sigma points, clamped into the unit cube.
    pub fn clipped(self) -> Self {
        Self {
            clipped: true,
            ..self
        }
    }

    /// Whether sigma points are clamped into the unit cube.
    pub fn is_clipped(&self) -> bool {
        self.clipped
    }

    /// Coordinate `value` of a sigma point, clamped into [0, 1] when clipped.
    #[inline]
    pub fn place(&self, value: f64) -> f64 {
        if self.clipped {
            value.clamp(0.0, 1.0)
        } else {
            value
        }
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
            self.place(points[(r / s, c)] + self.offsets[r % s][c])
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

    /// Every instruction set gives the portable loop's bits, over both tails, z = 0 and sd = 0.
    #[test]
    fn every_code_path_gives_the_same_expected_improvements() {
        let means: Vec<f64> = (0..203).map(|i| (i as f64 - 101.0) * 0.37).collect();
        let variances: Vec<f64> = (0..203).map(|i| ((i * 7) % 11) as f64 * 0.09).collect();
        let mut portable = vec![0.0; means.len()];
        expected_improvements_into(&means, &variances, 0.5, &mut portable);
        assert!(portable.iter().all(|v| v.is_finite() && *v >= 0.0));
        for isa in Isa::available() {
            let mut path = vec![0.0; means.len()];
            expected_improvements_on(isa, &means, &variances, 0.5, &mut path);
            assert_eq!(path, portable, "{isa:?}");
        }
        assert_eq!(expected_improvements(&[2.0], &[0.0], 1.5), [0.5]);
    }

    #[test]
    fn clipped_sigma_points_stay_in_the_cube() {
        let sd = [0.03, 0.05];
        let x = Mat::from_fn(2, 2, |r, c| [[0.01, 0.5], [0.99, 1.0]][r][c]);
        let free = SigmaPoints::new(&sd, 1.0).expand(x.as_ref());
        let clipped = SigmaPoints::new(&sd, 1.0).clipped().expand(x.as_ref());
        assert!((0..free.nrows()).any(|r| (0..2).any(|c| !(0.0..=1.0).contains(&free[(r, c)]))));
        for r in 0..free.nrows() {
            for c in 0..2 {
                assert_eq!(clipped[(r, c)], free[(r, c)].clamp(0.0, 1.0));
            }
        }
    }
}
