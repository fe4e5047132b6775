//! The Matérn 5/2 kernel with automatic relevance determination (one length-scale per input).
//!
//! k(x, x') = s2 (1 + r + r^2 / 3) exp(-r),  r = sqrt(5) || (x - x') / l ||
//! (Rasmussen & Williams eq. 4.17; the kernel of the paper, sec. 5).

use faer::{Mat, MatRef};

/// Kernel hyperparameters: length-scales in unit-cube units and the signal variance.
#[derive(Debug, Clone, PartialEq)]
pub struct Matern52 {
    pub length_scales: Vec<f64>,
    pub signal_variance: f64,
}

impl Matern52 {
    /// The kernel as a function of the scaled distance r.
    #[inline]
    pub fn of_distance(&self, r: f64) -> f64 {
        self.signal_variance * (1.0 + r + r * r / 3.0) * (-r).exp()
    }

    /// k(a, b) for two points.
    pub fn value(&self, a: &[f64], b: &[f64]) -> f64 {
        let r2: f64 = a
            .iter()
            .zip(b)
            .zip(&self.length_scales)
            .map(|((x, y), l)| ((x - y) / l).powi(2))
            .sum();
        self.of_distance((5.0 * r2).sqrt())
    }

    /// Rows of `points` (n x d) multiplied by sqrt(5) / l, so that r is a plain Euclidean distance.
    pub fn scale(&self, points: MatRef<'_, f64>) -> Mat<f64> {
        Mat::from_fn(points.nrows(), points.ncols(), |i, k| {
            points[(i, k)] * 5f64.sqrt() / self.length_scales[k]
        })
    }

    /// The cross-covariance between pre-scaled rows of `a` (na x d) and `b` (nb x d): na x nb.
    pub fn cross_scaled(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
        let (na, nb, d) = (a.nrows(), b.nrows(), a.ncols());
        let mut out = Mat::<f64>::zeros(na, nb);
        let mut r2 = vec![0.0; na];
        for j in 0..nb {
            r2.iter_mut().for_each(|v| *v = 0.0);
            for k in 0..d {
                let bk = b[(j, k)];
                let col = a.col(k);
                for (i, v) in r2.iter_mut().enumerate() {
                    let t = col[i] - bk;
                    *v += t * t;
                }
            }
            let out_col = out.col_mut(j);
            for (o, &v) in out_col.iter_mut().zip(&r2) {
                *o = self.of_distance(v.sqrt());
            }
        }
        out
    }
}

/// Squared coordinate differences of every pair of a point set, kept per input dimension, so
/// that the Gram matrix for new length-scales costs d multiply-adds per pair (the slice sampler
/// evaluates hundreds of length-scale settings on the same points).
#[derive(Debug, Clone)]
pub struct PairwiseDifferences {
    n: usize,
    /// For dimension k, the packed strictly-lower triangle: (x_i,k - x_j,k)^2 for j < i.
    per_dim: Vec<Vec<f64>>,
}

impl PairwiseDifferences {
    pub fn new(points: MatRef<'_, f64>) -> Self {
        let n = points.nrows();
        let per_dim = (0..points.ncols())
            .map(|k| {
                let mut v = Vec::with_capacity(n * (n.saturating_sub(1)) / 2);
                for i in 0..n {
                    for j in 0..i {
                        let t = points[(i, k)] - points[(j, k)];
                        v.push(t * t);
                    }
                }
                v
            })
            .collect();
        Self { n, per_dim }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The Gram matrix k(X, X) + diagonal * I (full, both triangles).
    pub fn gram(&self, kernel: &Matern52, diagonal: f64) -> Mat<f64> {
        let n = self.n;
        let inv_l2: Vec<f64> = kernel
            .length_scales
            .iter()
            .map(|l| 5.0 / (l * l))
            .collect();
        let pairs = n * n.saturating_sub(1) / 2;
        let mut r2 = vec![0.0; pairs];
        for (dim, w) in self.per_dim.iter().zip(&inv_l2) {
            for (acc, v) in r2.iter_mut().zip(dim) {
                *acc += v * w;
            }
        }
        let mut gram = Mat::<f64>::zeros(n, n);
        let mut p = 0;
        for i in 0..n {
            for j in 0..i {
                let k = kernel.of_distance(r2[p].sqrt());
                gram[(i, j)] = k;
                gram[(j, i)] = k;
                p += 1;
            }
            gram[(i, i)] = kernel.signal_variance + diagonal;
        }
        gram
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kernel() -> Matern52 {
        Matern52 {
            length_scales: vec![0.3, 0.7],
            signal_variance: 1.7,
        }
    }

    #[test]
    fn matches_the_closed_form() {
        let k = kernel();
        let (a, b) = ([0.1, 0.2], [0.4, 0.9]);
        let r = (5.0f64 * ((0.3f64 / 0.3).powi(2) + (0.7f64 / 0.7).powi(2))).sqrt();
        let expected = 1.7 * (1.0 + r + r * r / 3.0) * (-r).exp();
        assert!((k.value(&a, &b) - expected).abs() < 1e-14);
        assert_eq!(k.value(&a, &a), 1.7);
    }

    #[test]
    fn gram_and_cross_agree_with_pointwise_values() {
        let k = kernel();
        let x = Mat::from_fn(5, 2, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0);
        let gram = PairwiseDifferences::new(x.as_ref()).gram(&k, 0.25);
        let xs = k.scale(x.as_ref());
        let cross = k.cross_scaled(xs.as_ref(), xs.as_ref());
        for i in 0..5 {
            for j in 0..5 {
                let a: Vec<f64> = (0..2).map(|c| x[(i, c)]).collect();
                let b: Vec<f64> = (0..2).map(|c| x[(j, c)]).collect();
                let v = k.value(&a, &b);
                let diag = if i == j { 0.25 } else { 0.0 };
                assert!((gram[(i, j)] - v - diag).abs() < 1e-13);
                assert!((cross[(i, j)] - v).abs() < 1e-13);
            }
        }
    }
}
