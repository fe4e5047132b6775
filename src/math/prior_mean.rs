//! The GP's prior mean on the unit cube: zero (the paper's), or a bowl that falls towards the
//! box's faces, m(x) = -depth * (1/d) sum_k (2 x_k - 1)^2 on standardised outputs: 0 at the
//! centre, -depth / d at the centre of a face, -depth at a corner (the quadratic prior mean of
//! Snoek et al. 2015, "Scalable Bayesian optimization using deep neural networks", there to stop
//! the search living on the boundary; here with its centre and curvature fixed).
//!
//! Away from the data a GP reverts to its prior mean. With a zero mean, every point far from
//! the observations looks alike, and the ones farthest from all of them lie on the faces and
//! corners, where EI's maximiser then goes; the bowl says instead that the box was drawn
//! around the good region, so far from the data the interior is worth more than the faces.
//! Near observations the data decide, wherever they are.

use faer::MatRef;

/// A prior mean function of unit-cube points (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorMean {
    depth: f64,
}

impl PriorMean {
    /// The zero mean: the GP of the paper.
    pub const ZERO: Self = Self { depth: 0.0 };

    /// The bowl falling by `depth` (standardised units) from the centre to a corner; depth 0 is
    /// [`Self::ZERO`].
    pub fn bowl(depth: f64) -> Self {
        Self { depth }
    }

    pub fn is_zero(&self) -> bool {
        self.depth == 0.0
    }

    /// m(x) at a point given by its coordinates.
    pub fn at(&self, x: impl ExactSizeIterator<Item = f64>) -> f64 {
        if self.is_zero() {
            return 0.0;
        }
        let dims = x.len() as f64;
        let spread: f64 = x.map(|c| (2.0 * c - 1.0).powi(2)).sum();
        -self.depth * spread / dims
    }

    /// Adds m to `values` at a block of points given axis by axis (`axes[k][c]` is coordinate k
    /// of point c): per point the arithmetic of [`Self::at`], so its bits, in loops over the
    /// points that vectorise.
    pub fn add_to_block<'a, const L: usize>(
        &self,
        axes: impl ExactSizeIterator<Item = &'a [f64; L]>,
        values: &mut [f64; L],
    ) {
        if self.is_zero() {
            return;
        }
        let dims = axes.len() as f64;
        let mut spread = [0.0; L];
        for axis in axes {
            for (s, c) in spread.iter_mut().zip(axis) {
                *s += (2.0 * c - 1.0).powi(2);
            }
        }
        for (v, s) in values.iter_mut().zip(spread) {
            *v += -self.depth * s / dims;
        }
    }

    /// m at row `i` of `points`.
    pub fn at_row(&self, points: MatRef<'_, f64>, i: usize) -> f64 {
        self.at((0..points.ncols()).map(|k| points[(i, k)]))
    }

    /// y_i - m(x_i) for the rows x_i of `x`: what a zero-mean GP models.
    pub fn residuals(&self, x: MatRef<'_, f64>, y: &[f64]) -> Vec<f64> {
        assert_eq!(x.nrows(), y.len(), "one output per input row");
        y.iter()
            .enumerate()
            .map(|(i, v)| v - self.at_row(x, i))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn the_bowl_is_zero_at_the_centre_and_falls_by_its_depth_to_a_corner() {
        let bowl = PriorMean::bowl(1.5);
        let at = |x: &[f64]| bowl.at(x.iter().copied());
        assert_eq!(at(&[0.5, 0.5, 0.5]), 0.0);
        assert!(
            (at(&[0.0, 0.5, 0.5]) + 0.5).abs() < 1e-15,
            "a face's centre: -depth / d"
        );
        assert!(
            (at(&[1.0, 0.0, 1.0]) + 1.5).abs() < 1e-15,
            "a corner: -depth"
        );
        assert!(
            at(&[-0.05, 0.5, 0.5]) < at(&[0.0, 0.5, 0.5]),
            "it keeps falling outside"
        );
        assert_eq!(PriorMean::ZERO.at([0.0, 1.0].into_iter()), 0.0);
    }

    #[test]
    fn a_block_gets_the_bits_of_point_by_point() {
        let bowl = PriorMean::bowl(1.3);
        let axes: Vec<[f64; 8]> = (0..3)
            .map(|k| std::array::from_fn(|c| ((c * 7 + k * 3) % 11) as f64 / 9.0 - 0.1))
            .collect();
        let mut block: [f64; 8] = std::array::from_fn(|c| c as f64 * 0.37 - 1.0);
        let before = block;
        bowl.add_to_block(axes.iter(), &mut block);
        for c in 0..8 {
            let point = axes.iter().map(|axis| axis[c]);
            assert_eq!(block[c].to_bits(), (before[c] + bowl.at(point)).to_bits());
        }
    }

    #[test]
    fn residuals_subtract_the_mean_at_each_row() {
        let x = Mat::from_fn(2, 2, |i, k| [[0.5, 0.5], [0.0, 1.0]][i][k]);
        let r = PriorMean::bowl(2.0).residuals(x.as_ref(), &[0.25, -1.0]);
        assert_eq!(r, vec![0.25, 1.0]);
    }
}
