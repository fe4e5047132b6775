//! The predictive distribution marginalised over hyperparameter samples: an equally weighted
//! mixture of m Gaussian processes (paper eq. 1), and the acquisition functions over it.

use faer::MatRef;
use rayon::prelude::*;

use super::acquisition::{SigmaPoints, expected_improvements};
use super::gp::GaussianProcess;

/// Equally weighted GP particles sharing one data set.
#[derive(Debug, Clone)]
pub struct Mixture {
    particles: Vec<GaussianProcess>,
}

/// Per-particle means and variances at a batch of points: `[particle][point]`.
struct ParticlePredictions {
    means: Vec<Vec<f64>>,
    variances: Vec<Vec<f64>>,
}

impl Mixture {
    /// The mixture of `particles`; none without a particle.
    pub fn new(particles: Vec<GaussianProcess>) -> Option<Self> {
        (!particles.is_empty()).then_some(Self { particles })
    }

    /// The bytes its GPs hold.
    pub fn heap_bytes(&self) -> usize {
        self.particles.iter().map(GaussianProcess::heap_bytes).sum()
    }

    pub fn particles(&self) -> &[GaussianProcess] {
        &self.particles
    }

    /// Every particle's prediction, particles in parallel (each result depends only on its
    /// particle, so the outcome is the same on any number of threads).
    fn predict_particles(&self, points: MatRef<'_, f64>) -> ParticlePredictions {
        let (means, variances) = self
            .particles
            .par_iter()
            .map(|gp| gp.predict(points))
            .unzip();
        ParticlePredictions { means, variances }
    }

    /// Mixture mean and variance: E[mu_i] and E[sigma_i^2 + mu_i^2] - E[mu_i]^2.
    pub fn predict(&self, points: MatRef<'_, f64>) -> (Vec<f64>, Vec<f64>) {
        let p = self.predict_particles(points);
        let m = self.particles.len() as f64;
        (0..points.nrows())
            .map(|j| {
                let mean = p.means.iter().map(|mu| mu[j]).sum::<f64>() / m;
                let second = p
                    .means
                    .iter()
                    .zip(&p.variances)
                    .map(|(mu, var)| var[j] + mu[j] * mu[j])
                    .sum::<f64>()
                    / m;
                (mean, (second - mean * mean).max(0.0))
            })
            .unzip()
    }

    /// The average over the particles of `value` (one entry per point): each particle's values
    /// are computed in its own parallel task, the average runs in particle order.
    fn average(
        &self,
        points: usize,
        value: impl Fn(&GaussianProcess) -> Vec<f64> + Sync + Send,
    ) -> Vec<f64> {
        let per_particle: Vec<Vec<f64>> = self.particles.par_iter().map(value).collect();
        let m = self.particles.len() as f64;
        (0..points)
            .map(|j| per_particle.iter().map(|v| v[j]).sum::<f64>() / m)
            .collect()
    }

    /// The mixture mean alone (no variances computed).
    pub fn mean(&self, points: MatRef<'_, f64>) -> Vec<f64> {
        self.average(points.nrows(), |gp| gp.predict_mean(points))
    }

    /// EI over the mixture: the average of the particles' closed-form EIs (paper eq. 3).
    pub fn expected_improvement(&self, points: MatRef<'_, f64>, incumbent: f64) -> Vec<f64> {
        self.average(points.nrows(), |gp| {
            let (mu, var) = gp.predict(points);
            expected_improvements(&mu, &var, incumbent)
        })
    }

    /// Upper bounds of [`Self::expected_improvement`] at a fraction of its cost: EI is
    /// increasing in the predictive mean and standard deviation, so each particle's EI at its
    /// bounds (see [`GaussianProcess::predict_upper_bounds`]) bounds its EI, and the average
    /// over the particles, summed in the same order, keeps the bound.
    pub fn expected_improvement_bound(&self, points: MatRef<'_, f64>, incumbent: f64) -> Vec<f64> {
        self.average(points.nrows(), |gp| {
            let (mu, bound) = gp.predict_upper_bounds(points);
            expected_improvements(&mu, &bound, incumbent)
        })
    }

    /// UEI(x) = sum_i w_i EI(x(i)) over the sigma points of x (paper eq. 7).
    pub fn unscented_expected_improvement(
        &self,
        points: MatRef<'_, f64>,
        sigma: &SigmaPoints,
        incumbent: f64,
    ) -> Vec<f64> {
        let expanded = sigma.expand(points);
        sigma.combine(&self.expected_improvement(expanded.as_ref(), incumbent))
    }

    /// The unscented outcome u(x) = sum_i w_i mean(x(i)), the mixture mean averaged over the
    /// sigma points (paper eq. 8, with the mean taken over all particles).
    pub fn unscented_mean(&self, points: MatRef<'_, f64>, sigma: &SigmaPoints) -> Vec<f64> {
        let expanded = sigma.expand(points);
        sigma.combine(&self.mean(expanded.as_ref()))
    }

    /// Whether every particle's upper bounds hold (see
    /// [`GaussianProcess::upper_bounds_hold`]): where not, screens compute exact values.
    pub fn upper_bounds_hold(&self) -> bool {
        self.particles
            .iter()
            .all(GaussianProcess::upper_bounds_hold)
    }

    /// Upper bounds of [`Self::unscented_mean`] at about half its cost: each particle's mean
    /// bound (see [`GaussianProcess::predict_upper_bounds`]), averaged over the particles and
    /// combined over the sigma points as the exact means are. Rounding to nearest is monotone,
    /// so sums and products with the sigma points' weights, which are nonnegative
    /// (`sigma_point_k` >= 0), keep the bound in floating point.
    pub fn unscented_mean_bound(&self, points: MatRef<'_, f64>, sigma: &SigmaPoints) -> Vec<f64> {
        debug_assert!(sigma.weights().iter().all(|w| *w >= 0.0));
        let expanded = sigma.expand(points);
        sigma.combine(&self.average(expanded.nrows(), |gp| {
            gp.predict_upper_bounds(expanded.as_ref()).0
        }))
    }
}
