//! Keeping suggestions apart. A model-based suggestion closer to an observed or a pending point
//! than the arm's own positioning error is the same grasp to the robot: it teaches the model
//! next to nothing (with noise-free observations) or runs one grasp on two robots at once.
//!
//! The rule: two unit-cube points a and b are one point when
//! sum_k ((a_k - b_k) / (r sigma_k))^2 < 1, an ellipsoid of r standard deviations of the input
//! noise sigma (study setting `min_separation` = r, default 0.5: with the paper's sigma = 0.03,
//! 0.015 of the range on each axis). An axis without input noise, and r = 0, keep
//! [`MIN_DISTINCT`] as the radius, so that pending points stay distinct in every study.

/// The smallest radius on any axis: points closer than this are always one point.
pub const MIN_DISTINCT: f64 = 1e-6;

/// The separation rule of one study.
#[derive(Debug, Clone, PartialEq)]
pub struct Separation {
    /// 1 / radius per axis.
    inverse_radius: Vec<f64>,
    /// Whether observed points are kept apart too (r > 0), or only pending ones (replicates).
    observed: bool,
}

impl Separation {
    /// `r` standard deviations of `input_noise` on each axis.
    pub fn new(input_noise: &[f64], r: f64) -> Self {
        Self {
            inverse_radius: input_noise
                .iter()
                .map(|sd| 1.0 / (r * sd).max(MIN_DISTINCT))
                .collect(),
            observed: r > 0.0,
        }
    }

    /// Whether observed points are kept apart from suggestions (false: replicates allowed).
    pub fn keeps_off_observed(&self) -> bool {
        self.observed
    }

    /// The distance between `a` and `b` in units of the separation: below 1 they are one point.
    pub fn scaled_distance(&self, a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .zip(&self.inverse_radius)
            .map(|((p, q), inv)| ((p - q) * inv).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// Whether `a` and `b` are one point under this rule.
    pub fn too_close(&self, a: &[f64], b: &[f64]) -> bool {
        self.scaled_distance(a, b) < 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_radius_follows_the_input_noise() {
        let s = Separation::new(&[0.03, 0.06], 0.5);
        assert!(s.keeps_off_observed());
        assert!(s.too_close(&[0.5, 0.5], &[0.514, 0.5]));
        assert!(!s.too_close(&[0.5, 0.5], &[0.516, 0.5]));
        // The noisier axis has the longer radius.
        assert!(s.too_close(&[0.5, 0.5], &[0.5, 0.529]));
        assert!((s.scaled_distance(&[0.0, 0.0], &[0.015, 0.03]) - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn replicates_and_noise_free_axes_keep_points_distinct() {
        let s = Separation::new(&[0.03, 0.0], 0.0);
        assert!(!s.keeps_off_observed());
        assert!(s.too_close(&[0.5, 0.5], &[0.5, 0.5 + 5e-7]));
        assert!(!s.too_close(&[0.5, 0.5], &[0.5 + 2e-6, 0.5]));
        let t = Separation::new(&[0.03, 0.0], 0.5);
        assert!(!t.too_close(&[0.5, 0.5], &[0.5, 0.5 + 2e-6]));
    }
}
