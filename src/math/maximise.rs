//! Maximising a batch-evaluated function over a box: a space-filling global stage followed by
//! compass (pattern) search from the best few points.
//!
//! The reference library spends 500 acquisition evaluations per dimension (DIRECT-L and COBYLA);
//! the global stage here alone spends that many, and the local stage comes on top.

use faer::Mat;
use rand::Rng;

use super::design::latin_hypercube;

/// Effort of [`maximise_unit_cube`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaximiserSettings {
    /// Global-stage evaluations per input dimension.
    pub global_per_dim: usize,
    /// How many of the best global points start a local search.
    pub local_starts: usize,
    /// Local search stops when its step falls below this (unit-cube units) ...
    pub min_step: f64,
    /// ... or after this many rounds.
    pub max_rounds: usize,
}

impl Default for MaximiserSettings {
    fn default() -> Self {
        Self {
            global_per_dim: 500,
            local_starts: 3,
            min_step: 1e-4,
            max_rounds: 30,
        }
    }
}

/// Rows of `points` as a matrix.
pub fn to_matrix(points: &[Vec<f64>], dims: usize) -> Mat<f64> {
    Mat::from_fn(points.len(), dims, |i, k| points[i][k])
}

/// Batched compass search, maximising. Every round evaluates the 2d axis neighbours of every
/// still-active start in one call of `f`; a start moves to its best neighbour when that improves,
/// otherwise halves its step. Coordinates are clamped to `[lower, upper]`.
/// Returns each start's final point and value.
pub fn compass_search(
    f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
    starts: Vec<(Vec<f64>, f64)>,
    lower: &[f64],
    upper: &[f64],
    initial_step: f64,
    min_step: f64,
    max_rounds: usize,
) -> Vec<(Vec<f64>, f64)> {
    let d = lower.len();
    let mut state: Vec<(Vec<f64>, f64, f64)> = starts
        .into_iter()
        .map(|(x, v)| (x, v, initial_step))
        .collect();
    for _ in 0..max_rounds {
        let active: Vec<usize> = (0..state.len())
            .filter(|&i| state[i].2 >= min_step)
            .collect();
        if active.is_empty() {
            break;
        }
        let mut candidates = Vec::with_capacity(active.len() * 2 * d);
        for &i in &active {
            let (x, _, step) = &state[i];
            for k in 0..d {
                for sign in [1.0, -1.0] {
                    let mut c = x.clone();
                    let width = upper[k] - lower[k];
                    c[k] = (c[k] + sign * step * width).clamp(lower[k], upper[k]);
                    candidates.push(c);
                }
            }
        }
        let values = f(&candidates);
        for (slot, &i) in active.iter().enumerate() {
            let group = &values[slot * 2 * d..(slot + 1) * 2 * d];
            let (best, &value) =
                group
                    .iter()
                    .enumerate()
                    .fold((0, &f64::NEG_INFINITY), |acc, (j, v)| {
                        if *v > *acc.1 { (j, v) } else { acc }
                    });
            let s = &mut state[i];
            if value > s.1 {
                s.0 = candidates[slot * 2 * d + best].clone();
                s.1 = value;
            } else {
                s.2 *= 0.5;
            }
        }
    }
    state.into_iter().map(|(x, v, _)| (x, v)).collect()
}

/// Candidate points of a global stage and their values.
#[derive(Debug, Clone, Default)]
pub struct GlobalStage {
    pub points: Vec<Vec<f64>>,
    pub values: Vec<f64>,
}

impl GlobalStage {
    /// Adds `points`, evaluated by `f` in one batch.
    pub fn extend(&mut self, points: Vec<Vec<f64>>, f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>) {
        if points.is_empty() {
            return;
        }
        self.values.extend(f(&points));
        self.points.extend(points);
    }
}

/// Maximises `f` over [0, 1]^dims. `f` maps a batch of points (rows) to values. `extra` points
/// (for example the incumbents) join a Latin hypercube of `global_per_dim * dims` points in the
/// global stage. Returns the best point and value.
pub fn maximise_unit_cube<R: Rng>(
    f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
    dims: usize,
    settings: &MaximiserSettings,
    extra: &[Vec<f64>],
    rng: &mut R,
) -> (Vec<f64>, f64) {
    let mut global = latin_hypercube(settings.global_per_dim * dims, dims, rng);
    global.extend(extra.iter().cloned());
    let mut stage = GlobalStage::default();
    stage.extend(global, f);
    refine(f, stage, dims, settings)
}

/// The local stage: compass search from the best distinct points of `stage`.
pub fn refine(
    f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
    stage: GlobalStage,
    dims: usize,
    settings: &MaximiserSettings,
) -> (Vec<f64>, f64) {
    let GlobalStage { points, values } = stage;
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| values[b].total_cmp(&values[a]).then(a.cmp(&b)));
    // Distinct starts: skip points closer than the global spacing to a chosen one.
    let spacing = (points.len().max(1) as f64).powf(-1.0 / dims as f64);
    let mut starts: Vec<(Vec<f64>, f64)> = Vec::new();
    for &i in &order {
        if starts.len() == settings.local_starts {
            break;
        }
        let far = starts.iter().all(|(s, _)| {
            s.iter()
                .zip(&points[i])
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
                > spacing
        });
        if far {
            starts.push((points[i].clone(), values[i]));
        }
    }
    let lower = vec![0.0; dims];
    let upper = vec![1.0; dims];
    let refined = compass_search(
        f,
        starts,
        &lower,
        &upper,
        spacing / 2.0,
        settings.min_step,
        settings.max_rounds,
    );
    refined
        .into_iter()
        .fold((Vec::new(), f64::NEG_INFINITY), |best, (x, v)| {
            if v > best.1 { (x, v) } else { best }
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::acquisition::SigmaPoints;
    use crate::math::gp::GaussianProcess;
    use crate::math::kernel::Matern52;
    use crate::math::mixture::Mixture;
    use crate::math::seeded_rng;

    /// A two-particle mixture on a wiggly function, sampled sparsely so EI is multi-modal.
    fn mixture(dims: usize) -> (Mixture, f64) {
        let n = 6 * dims;
        let mut rng = seeded_rng(&[42, dims as u64]);
        let x = to_matrix(&latin_hypercube(n, dims, &mut rng), dims);
        let y: Vec<f64> = (0..n)
            .map(|i| {
                (0..dims)
                    .map(|k| (7.0 * x[(i, k)]).sin() * (3.0 * x[(i, k)] + 1.0))
                    .sum()
            })
            .collect();
        let particles = [0.12, 0.25]
            .iter()
            .map(|&l| {
                let kernel = Matern52 {
                    length_scales: vec![l; dims],
                    signal_variance: 1.5,
                };
                GaussianProcess::fit(x.as_ref(), &y, kernel, 1e-6).unwrap()
            })
            .collect();
        let best = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (Mixture::new(particles), best)
    }

    fn grid(dims: usize, per_axis: usize) -> Vec<Vec<f64>> {
        (0..per_axis.pow(dims as u32))
            .map(|mut i| {
                (0..dims)
                    .map(|_| {
                        let c = i % per_axis;
                        i /= per_axis;
                        c as f64 / (per_axis - 1) as f64
                    })
                    .collect()
            })
            .collect()
    }

    fn check(dims: usize, per_axis: usize, unscented: bool) {
        let (mix, best) = mixture(dims);
        let sigma = SigmaPoints::new(&vec![0.03; dims], 1.0);
        let mut f = |pts: &[Vec<f64>]| {
            let m = to_matrix(pts, dims);
            if unscented {
                mix.unscented_expected_improvement(m.as_ref(), &sigma, best)
            } else {
                mix.expected_improvement(m.as_ref(), best)
            }
        };
        let dense = grid(dims, per_axis);
        let grid_max = f(&dense).into_iter().fold(f64::NEG_INFINITY, f64::max);
        assert!(grid_max > 0.0);
        for seed in 0..5 {
            let mut rng = seeded_rng(&[seed]);
            let (x, v) =
                maximise_unit_cube(&mut f, dims, &MaximiserSettings::default(), &[], &mut rng);
            assert!(x.iter().all(|c| (0.0..=1.0).contains(c)));
            assert!((v - f(&[x])[0]).abs() <= 1e-12 * v.abs());
            assert!(
                v >= grid_max * (1.0 - 1e-3),
                "dims {dims} seed {seed}: maximiser {v} < dense grid {grid_max}"
            );
        }
    }

    /// The engine's UEI global stage: the sigma lattice topped up with a Latin hypercube.
    #[test]
    fn the_lattice_stage_finds_the_dense_grid_maximum_of_uei() {
        for dims in [1, 2] {
            let (mix, best) = mixture(dims);
            let sigma = SigmaPoints::new(&vec![0.03; dims], 1.0);
            let mut f = |pts: &[Vec<f64>]| {
                mix.unscented_expected_improvement(to_matrix(pts, dims).as_ref(), &sigma, best)
            };
            let grid_max = f(&grid(dims, if dims == 1 { 20_001 } else { 201 }))
                .into_iter()
                .fold(f64::NEG_INFINITY, f64::max);
            for seed in 0..5 {
                let mut rng = seeded_rng(&[seed]);
                let budget = 500 * dims;
                let mut stage = crate::math::lattice::unscented_lattice_stage(
                    &mix,
                    &sigma,
                    best,
                    budget * sigma.len(),
                    &mut rng,
                )
                .expect("the lattice fits");
                let top_up =
                    latin_hypercube(budget.saturating_sub(stage.points.len()), dims, &mut rng);
                stage.extend(top_up, &mut f);
                let (x, v) = refine(&mut f, stage, dims, &MaximiserSettings::default());
                assert!((v - f(&[x])[0]).abs() <= 1e-12 * v.abs());
                assert!(
                    v >= grid_max * (1.0 - 1e-3),
                    "dims {dims} seed {seed}: {v} < {grid_max}"
                );
            }
        }
    }

    #[test]
    fn finds_the_dense_grid_maximum_of_ei_in_1d() {
        check(1, 100_001, false);
    }

    #[test]
    fn finds_the_dense_grid_maximum_of_uei_in_1d() {
        check(1, 20_001, true);
    }

    #[test]
    fn finds_the_dense_grid_maximum_of_ei_in_2d() {
        check(2, 301, false);
    }

    #[test]
    fn finds_the_dense_grid_maximum_of_uei_in_2d() {
        check(2, 201, true);
    }
}
