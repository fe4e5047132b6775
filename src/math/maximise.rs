//! Maximising a batch-evaluated function over a box: a space-filling global stage followed by
//! compass (pattern) search from the best few points.
//!
//! The reference library spends 500 acquisition evaluations per dimension (DIRECT-L and COBYLA);
//! the global stage here alone spends that many, and the local stage comes on top.

use std::collections::HashMap;

use faer::Mat;
use faer::linalg::solvers::Solve;
use rand::Rng;

use super::design::latin_hypercube;
use super::distance;

/// Effort of [`maximise_unit_cube`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaximiserSettings {
    /// Global-stage evaluations per input dimension.
    pub global_per_dim: usize,
    /// How many of the best global points start a local search.
    pub local_starts: usize,
    /// Local search stops when its step falls below this (unit-cube units), when its quadratic
    /// model says it has converged (see [`compass_search`]) ...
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

/// The first index of the largest of a set of values and that value, computing values only
/// where their upper bounds `bounds` could reach the largest: candidates in order of decreasing
/// bound (ties by index), `exact` asked for `batch` at a time, until the next bound lies below
/// the largest exact value found. A value whose bound is below another's value can neither
/// exceed nor equal it, so the result is that of exact values everywhere (for values that are
/// numbers). A bound that is not a number screens nothing: every value is computed. `exact`
/// may fail, which ends the search.
pub fn screened_argmax<E>(
    bounds: &[f64],
    batch: usize,
    mut exact: impl FnMut(&[usize]) -> Result<Vec<f64>, E>,
) -> Result<Option<(usize, f64)>, E> {
    let screened = !bounds.iter().any(|b| b.is_nan());
    let mut order: Vec<usize> = (0..bounds.len()).collect();
    if screened {
        order.sort_by(|&a, &b| bounds[b].total_cmp(&bounds[a]).then(a.cmp(&b)));
    }
    let mut best: Option<(usize, f64)> = None;
    for chunk in order.chunks(batch.max(1)) {
        let reach: Vec<usize> = chunk
            .iter()
            .copied()
            .take_while(|&i| !screened || best.is_none_or(|(_, v)| bounds[i] >= v))
            .collect();
        if reach.is_empty() {
            break;
        }
        for (i, v) in reach.iter().copied().zip(exact(&reach)?) {
            // The larger value, and of equal ones the first, as `argmax` picks it.
            best = match best {
                Some((b, bv)) if v > bv || (v == bv && i < b) => Some((i, v)),
                Some(_) => best,
                None => Some((i, v)),
            };
        }
        if reach.len() < chunk.len() {
            break;
        }
    }
    Ok(best)
}

/// A start of [`compass_search`].
struct Search {
    x: Vec<f64>,
    value: f64,
    step: f64,
    converged: bool,
}

/// Relative gain below which the quadratic model calls a search converged.
const CONVERGED_GAIN: f64 = 1e-7;

/// What [`compass_search`] does where a stencil's quadratic model is not concave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NonConcaveModel {
    /// No model step: the search moves along an axis or halves its step.
    Skip,
    /// The Levenberg-Marquardt step (-H + lambda I)^-1 g, with the smallest lambda of
    /// 10^-3 max_k |H_kk| 4^j (j = 0, 1, ...) that makes -H + lambda I positive definite. It
    /// climbs a ridge that runs off the axes, where no axis move gains and the stencil's
    /// curvature along the ridge comes out flat or positive.
    Shift,
}

/// How a [`compass_search`] steps and stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompassSettings {
    /// First step, relative to the box.
    pub initial_step: f64,
    /// A start stops when its step falls below this (relative to the box) ...
    pub min_step: f64,
    /// ... or after this many rounds.
    pub max_rounds: usize,
    pub non_concave: NonConcaveModel,
}

/// The quadratic model of `f` around a point from its stencil values, in units of the step s:
/// gradient g_k = (f(x + s e_k) - f(x - s e_k)) / 2, Hessian diagonal
/// H_kk = f(x + s e_k) + f(x - s e_k) - 2 f(x), off the diagonal
/// H_ij = f(x + s e_i + s e_j) - f(x + s e_i) - f(x + s e_j) + f(x). Where -H is positive
/// definite, returns the Newton step -H^-1 g and its predicted gain g^T (-H)^-1 g / 2;
/// elsewhere, when asked for, the shifted step of [`NonConcaveModel::Shift`] and its
/// g^T (-H + lambda I)^-1 g / 2.
fn newton_step(
    f0: f64,
    axes: &[f64],
    pairs: &[f64],
    d: usize,
    non_concave: NonConcaveModel,
) -> Option<(Vec<f64>, f64)> {
    let mut neg_hessian = Mat::<f64>::zeros(d, d);
    let mut p = 0;
    for i in 0..d {
        neg_hessian[(i, i)] = 2.0 * f0 - axes[2 * i] - axes[2 * i + 1];
        for j in 0..i {
            let h = pairs[p] - axes[2 * i] - axes[2 * j] + f0;
            neg_hessian[(i, j)] = -h;
            neg_hessian[(j, i)] = -h;
            p += 1;
        }
    }
    let gradient = Mat::from_fn(d, 1, |k, _| 0.5 * (axes[2 * k] - axes[2 * k + 1]));
    let step = match neg_hessian.llt(faer::Side::Lower) {
        Ok(factor) => factor.solve(&gradient),
        Err(_) if non_concave == NonConcaveModel::Shift => {
            let scale = (0..d)
                .map(|k| neg_hessian[(k, k)].abs())
                .fold(0.0, f64::max);
            let mut lambda = 1e-3 * scale.max(f64::MIN_POSITIVE);
            let factor = loop {
                let shifted = Mat::from_fn(d, d, |i, j| {
                    neg_hessian[(i, j)] + if i == j { lambda } else { 0.0 }
                });
                match shifted.llt(faer::Side::Lower) {
                    Ok(factor) => break factor,
                    Err(_) if lambda.is_finite() => lambda *= 4.0,
                    Err(_) => return None,
                }
            };
            factor.solve(&gradient)
        }
        Err(_) => return None,
    };
    let gain = 0.5 * (0..d).map(|k| gradient[(k, 0)] * step[(k, 0)]).sum::<f64>();
    Some(((0..d).map(|k| step[(k, 0)]).collect(), gain))
}

/// Batched compass search with a Newton step, maximising. Every round evaluates, in one call of
/// `f`, the stencil of every active start: its 2d axis neighbours x +- s e_k and, when they all lie
/// inside the box and none is `excluded`, the d (d - 1) / 2 points x + s e_i + s e_j, which
/// complete a quadratic model (see [`newton_step`]); an excluded point is worth minus infinity to
/// `f`, which leaves no model, so the pairs that would complete one are not asked for. Where the
/// model is concave (or shifted, see [`NonConcaveModel`]), a second call evaluates its vertex (the
/// model step, shortened to at most s on every axis). A start moves to the best of these points
/// when it improves on f(x), otherwise it halves its step. It stops when its step falls below
/// `min_step`; when, without a move to a neighbour, the model's vertex lies within s / 2 of x on
/// every axis and the predicted gain is below [`CONVERGED_GAIN`] |f(x)|; or when it comes within
/// `min_step` (per axis, relative to the box) of a point another start holds at least as well.
/// Coordinates are clamped to `[lower, upper]`; a start whose stencil leaves the box is moved by
/// compass steps alone. Returns each start's final point and value.
///
/// `f` must give a point the same value in any batch: each point is evaluated once per search
/// (see [`Memo`]).
pub fn compass_search(
    f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
    excluded: &impl Fn(&[f64]) -> bool,
    starts: Vec<(Vec<f64>, f64)>,
    lower: &[f64],
    upper: &[f64],
    settings: &CompassSettings,
) -> Vec<(Vec<f64>, f64)> {
    let CompassSettings {
        initial_step,
        min_step,
        max_rounds,
        non_concave,
    } = *settings;
    let d = lower.len();
    let mut memo = Memo::new(f);
    let mut state: Vec<Search> = starts
        .into_iter()
        .map(|(x, value)| Search {
            x,
            value,
            step: initial_step,
            converged: false,
        })
        .collect();
    let offset = |x: &[f64], step: f64, moves: &[(usize, f64)]| {
        let mut c = x.to_vec();
        for &(k, t) in moves {
            c[k] += t * step * (upper[k] - lower[k]);
        }
        c
    };
    let inside = |x: &[f64]| (0..d).all(|k| (lower[k]..=upper[k]).contains(&x[k]));
    let clamp = |mut x: Vec<f64>| {
        for ((c, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
            *c = c.clamp(*lo, *hi);
        }
        x
    };
    for _ in 0..max_rounds {
        let active: Vec<usize> = (0..state.len())
            .filter(|&i| !state[i].converged && state[i].step >= min_step)
            .collect();
        if active.is_empty() {
            break;
        }
        // Every start's stencil in one batch: its 2d axis points, then (when modelled) its pairs.
        let mut stencil = Vec::new();
        let mut ranges = Vec::with_capacity(active.len());
        for &i in &active {
            let s = &state[i];
            let begin = stencil.len();
            let axes: Vec<Vec<f64>> = (0..d)
                .flat_map(|k| [1.0, -1.0].map(|sign| offset(&s.x, s.step, &[(k, sign)])))
                .collect();
            // Inside the box, clamping leaves the axis points as they are.
            let modelled = axes.iter().all(|a| inside(a) && !excluded(a));
            stencil.extend(axes.into_iter().map(clamp));
            if modelled {
                for a in 0..d {
                    for b in 0..a {
                        stencil.push(offset(&s.x, s.step, &[(a, 1.0), (b, 1.0)]));
                    }
                }
            }
            ranges.push((begin, modelled));
        }
        let values = memo.values(&stencil);

        let mut vertices = Vec::new();
        let mut models = Vec::with_capacity(active.len());
        for (slot, &i) in active.iter().enumerate() {
            let s = &state[i];
            let (begin, modelled) = ranges[slot];
            let end = begin + 2 * d + d * (d - 1) / 2;
            // Excluded points (minus infinity) leave no model.
            let model = (modelled && values[begin..end].iter().all(|v| v.is_finite()))
                .then(|| {
                    let (axes, pairs) = values[begin..end].split_at(2 * d);
                    newton_step(s.value, axes, pairs, d, non_concave)
                })
                .flatten();
            models.push(model.map(|(step, gain)| {
                let longest = step.iter().fold(0.0f64, |m, t| m.max(t.abs()));
                let shorten = 1.0 / longest.max(1.0);
                let moves: Vec<(usize, f64)> =
                    step.iter().map(|t| t * shorten).enumerate().collect();
                vertices.push(clamp(offset(&s.x, s.step, &moves)));
                let converged = longest <= 0.5 && gain <= CONVERGED_GAIN * s.value.abs();
                (vertices.len() - 1, converged)
            }));
        }
        let vertex_values = memo.values(&vertices);

        for (slot, &i) in active.iter().enumerate() {
            let begin = ranges[slot].0;
            let (best, value) = values[begin..begin + 2 * d].iter().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |acc, (j, v)| {
                    if *v > acc.1 { (j, *v) } else { acc }
                },
            );
            let s = &mut state[i];
            let vertex = models[slot].map(|(at, converged)| (at, vertex_values[at], converged));
            let converged = vertex.is_some_and(|(_, _, converged)| converged);
            match vertex {
                Some((at, v, _)) if v > value.max(s.value) => {
                    s.x = vertices[at].clone();
                    s.value = v;
                    s.converged = converged;
                }
                _ if value > s.value => {
                    s.x = stencil[begin + best].clone();
                    s.value = value;
                }
                _ => {
                    s.step *= 0.5;
                    s.converged = converged;
                }
            }
        }
        // A start that reached a point another start holds (at least as well) adds nothing.
        for i in 0..state.len() {
            let duplicate = (0..i).any(|j| {
                let close = (0..d).all(|k| {
                    (state[j].x[k] - state[i].x[k]).abs() < min_step * (upper[k] - lower[k])
                });
                close && state[j].value >= state[i].value
            });
            if duplicate {
                state[i].converged = true;
            }
        }
    }
    state.into_iter().map(|s| (s.x, s.value)).collect()
}

/// A search's evaluations of `f`, kept by the bits of the point: successive stencils share
/// points (after a move along axis i, the new stencil's x + s e_j is the old x + s e_i + s e_j,
/// the same floating-point sums), about 15 % of a UBO search's points on the grasp problem.
/// A point's value is computed once, and is the bits a second evaluation would give.
struct Memo<'f, F> {
    f: &'f mut F,
    known: HashMap<Vec<u64>, f64>,
}

impl<'f, F: FnMut(&[Vec<f64>]) -> Vec<f64>> Memo<'f, F> {
    fn new(f: &'f mut F) -> Self {
        Self {
            f,
            known: HashMap::new(),
        }
    }

    /// f at `points`, calling `f` (once, in one batch) only for the points not seen before.
    fn values(&mut self, points: &[Vec<f64>]) -> Vec<f64> {
        let keys: Vec<Vec<u64>> = points
            .iter()
            .map(|p| p.iter().map(|c| c.to_bits()).collect())
            .collect();
        let mut fresh: Vec<Vec<f64>> = Vec::new();
        let mut fresh_keys: Vec<&Vec<u64>> = Vec::new();
        for (p, k) in points.iter().zip(&keys) {
            if !self.known.contains_key(k) && !fresh_keys.contains(&k) {
                fresh.push(p.clone());
                fresh_keys.push(k);
            }
        }
        if !fresh.is_empty() {
            let values = (self.f)(&fresh);
            self.known
                .extend(fresh_keys.into_iter().cloned().zip(values));
        }
        keys.iter().map(|k| self.known[k]).collect()
    }
}

/// Candidate points of a global stage (stored row after row) and their values, each exact or,
/// where computing it exactly costs more (see [`crate::math::lattice`]), an upper bound of it
/// until [`GlobalStage::settle`] settles the ones that matter.
#[derive(Debug, Clone)]
pub struct GlobalStage {
    dims: usize,
    coords: Vec<f64>,
    values: Vec<f64>,
    exact: Vec<bool>,
}

impl GlobalStage {
    /// An empty stage for `dims`-dimensional points.
    pub fn new(dims: usize) -> Self {
        Self::from_rows(dims, Vec::new(), Vec::new())
    }

    /// A stage from the points' coordinates, row after row, and their exact values.
    pub fn from_rows(dims: usize, coords: Vec<f64>, values: Vec<f64>) -> Self {
        let exact = vec![true; values.len()];
        Self::from_bounds(dims, coords, values, exact)
    }

    /// A stage whose value `i` is exact where `exact[i]` holds and an upper bound elsewhere.
    pub fn from_bounds(dims: usize, coords: Vec<f64>, values: Vec<f64>, exact: Vec<bool>) -> Self {
        assert_eq!(coords.len(), values.len() * dims, "one value per point");
        assert_eq!(exact.len(), values.len(), "one flag per value");
        Self {
            dims,
            coords,
            values,
            exact,
        }
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Point `i`.
    pub fn point(&self, i: usize) -> &[f64] {
        &self.coords[i * self.dims..(i + 1) * self.dims]
    }

    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The distance below which two starts count as one: the stage's spacing, len^(-1/d).
    fn spacing(&self) -> f64 {
        (self.len().max(1) as f64).powf(-1.0 / self.dims as f64)
    }

    /// The first `k` of `indices` (all, if fewer) in the stage's ranking: best value first, ties
    /// to the earlier point. A selection, then a sort of the selected: the ranking of the
    /// whole stage is needed only as far as its first few.
    fn best(&self, mut indices: Vec<usize>, k: usize) -> Vec<usize> {
        let values = &self.values;
        let rank = |a: &usize, b: &usize| values[*b].total_cmp(&values[*a]).then(a.cmp(b));
        if k < indices.len() {
            indices.select_nth_unstable_by(k, rank);
            indices.truncate(k);
        }
        indices.sort_unstable_by(rank);
        indices
    }

    /// The local stage's starts, as indices: at most `count` points, best value first (ties to
    /// the earlier point), each not `excluded` and farther than [`Self::spacing`] from the
    /// ones chosen before it.
    fn starts(&self, count: usize, excluded: &impl Fn(&[f64]) -> bool) -> Vec<usize> {
        let spacing = self.spacing();
        let mut ranked = (16 * count).max(64);
        loop {
            let complete = ranked >= self.len();
            let mut starts: Vec<usize> = Vec::new();
            for i in self.best((0..self.len()).collect(), ranked) {
                if starts.len() == count {
                    break;
                }
                let x = self.point(i);
                let far = starts.iter().all(|&s| distance(self.point(s), x) > spacing);
                if far && !excluded(x) {
                    starts.push(i);
                }
            }
            if complete || starts.len() == count {
                return starts;
            }
            ranked *= 8;
        }
    }

    /// The points whose values are still bounds but might be among the `count` starts: those
    /// not excluded whose bound reaches the last start's value (every one, while fewer than
    /// `count` starts are found). When there are any, the next best bounds join them up to
    /// `at_least` points in all (settling more than needed changes nothing but saves rounds).
    /// Empty once the starts are settled.
    fn unsettled(
        &self,
        count: usize,
        excluded: &impl Fn(&[f64]) -> bool,
        at_least: usize,
    ) -> Vec<usize> {
        let starts = self.starts(count, excluded);
        let threshold = match starts.last() {
            Some(&last) if starts.len() == count => self.values[last],
            _ => f64::NEG_INFINITY,
        };
        let open = |i: &usize| !excluded(self.point(*i));
        let (mut unsettled, below): (Vec<usize>, Vec<usize>) = (0..self.len())
            .filter(|&i| !self.exact[i])
            .partition(|&i| self.values[i] >= threshold);
        unsettled.retain(open);
        let more = at_least.saturating_sub(unsettled.len());
        if !unsettled.is_empty() && more > 0 {
            let mut extra = self.best(below, more);
            extra.retain(open);
            unsettled.extend(extra);
        }
        unsettled
    }

    /// Replaces bounds by exact values (`exact(stage, indices)` computes them, in order) until the
    /// starts of [`refine`] are the ones exact values everywhere would give. It ends when every
    /// bound left lies below the last start's value: the value it bounds does too, so it ranks
    /// below that start, and every point ranked above it is exact. Excluded points never
    /// start, whatever their values. Each round settles at least twice as many points as the
    /// one before (from 16), so that a few rounds do.
    pub fn settle(
        &mut self,
        count: usize,
        excluded: &impl Fn(&[f64]) -> bool,
        mut exact: impl FnMut(&GlobalStage, &[usize]) -> Vec<f64>,
    ) {
        let mut batch = 16;
        loop {
            let unsettled = self.unsettled(count, excluded, batch);
            if unsettled.is_empty() {
                return;
            }
            let values = exact(self, &unsettled);
            for (i, v) in unsettled.iter().zip(values) {
                self.values[*i] = v;
                self.exact[*i] = true;
            }
            batch = 2 * batch.max(unsettled.len());
        }
    }

    /// The point that lies farthest, by `distance`, from the nearest of `others` (the first
    /// point when there are no others).
    pub fn farthest_from(
        &self,
        others: &[Vec<f64>],
        distance: impl Fn(&[f64], &[f64]) -> f64,
    ) -> Vec<f64> {
        let nearest = |x: &[f64]| {
            others
                .iter()
                .map(|o| distance(o, x))
                .fold(f64::INFINITY, f64::min)
        };
        let best = (0..self.len()).map(|i| (i, nearest(self.point(i)))).fold(
            (0, f64::NEG_INFINITY),
            |best, (i, d)| {
                if d > best.1 { (i, d) } else { best }
            },
        );
        self.point(best.0).to_vec()
    }

    /// Adds `points`, evaluated by `f` in one batch.
    pub fn extend(&mut self, points: Vec<Vec<f64>>, f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>) {
        self.push(points, f, true);
    }

    /// Adds `points` with upper bounds of their values from `bound` (one batch).
    pub fn extend_with_bounds(
        &mut self,
        points: Vec<Vec<f64>>,
        bound: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
    ) {
        self.push(points, bound, false);
    }

    fn push(
        &mut self,
        points: Vec<Vec<f64>>,
        f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
        exact: bool,
    ) {
        if points.is_empty() {
            return;
        }
        self.values.extend(f(&points));
        self.exact.resize(self.values.len(), exact);
        self.coords.extend(points.into_iter().flatten());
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
    let mut stage = GlobalStage::new(dims);
    stage.extend(global, f);
    refine(f, &stage, dims, settings, &|_| false).expect("a global stage has a start")
}

/// The local stage: compass search from the best distinct points of `stage` for which
/// `excluded` does not hold (`f` is expected to give excluded points minus infinity, so that
/// no search moves onto one). A stage with bounds must be settled first (see
/// [`GlobalStage::settle`]). None when every point of the stage is excluded.
pub fn refine(
    f: &mut impl FnMut(&[Vec<f64>]) -> Vec<f64>,
    stage: &GlobalStage,
    dims: usize,
    settings: &MaximiserSettings,
    excluded: &impl Fn(&[f64]) -> bool,
) -> Option<(Vec<f64>, f64)> {
    debug_assert!(
        stage
            .unsettled(settings.local_starts, excluded, 0)
            .is_empty(),
        "a stage with bounds is settled before the local stage"
    );
    let starts: Vec<(Vec<f64>, f64)> = stage
        .starts(settings.local_starts, excluded)
        .into_iter()
        .map(|i| (stage.point(i).to_vec(), stage.values[i]))
        .collect();
    if starts.is_empty() {
        return None;
    }
    let lower = vec![0.0; dims];
    let upper = vec![1.0; dims];
    // The acquisition keeps Skip: the paper experiment's figures (docs/experiment) come from
    // it, and Shift measured no faster here (docs/benchmarks.md, "The MAP search on its ridge").
    let compass = CompassSettings {
        initial_step: stage.spacing() / 2.0,
        min_step: settings.min_step,
        max_rounds: settings.max_rounds,
        non_concave: NonConcaveModel::Skip,
    };
    // The best refined start, the first of equals; a point even if every value is minus
    // infinity (as when a stop cut the stage short).
    compass_search(f, excluded, starts, &lower, &upper, &compass)
        .into_iter()
        .reduce(|best, (x, v)| {
            if v > best.1 || best.1.is_nan() {
                (x, v)
            } else {
                best
            }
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
    use rand::RngExt;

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
        (Mixture::new(particles).expect("two particles"), best)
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

    /// The engine's UEI global stage: the sigma lattice, screened by bounds and settled, topped
    /// up with a Latin hypercube. It finds the dense grid's maximum, and its suggestion is the
    /// bits of the same stage computed exactly everywhere, with and without excluded points.
    #[test]
    fn the_lattice_stage_finds_the_dense_grid_maximum_of_uei() {
        use crate::math::lattice::{ScreenedLattice, SigmaLattice};
        for dims in [1, 2] {
            let (mix, best) = mixture(dims);
            let sigma = SigmaPoints::new(&vec![0.03; dims], 1.0);
            let grid_max = mix
                .unscented_expected_improvement(
                    to_matrix(&grid(dims, if dims == 1 { 20_001 } else { 201 }), dims).as_ref(),
                    &sigma,
                    best,
                )
                .into_iter()
                .fold(f64::NEG_INFINITY, f64::max);
            let settings = MaximiserSettings::default();
            let budget = 500 * dims;
            for seed in 0..5 {
                // Without exclusions, then away from the exact stage's best node.
                let mut keep_off: Option<Vec<f64>> = None;
                for excluding in [false, true] {
                    let excluded = |x: &[f64]| {
                        keep_off
                            .as_ref()
                            .is_some_and(|p| excluding && distance(p, x) < 0.1)
                    };
                    let mut f = |pts: &[Vec<f64>]| {
                        let mut v = mix.unscented_expected_improvement(
                            to_matrix(pts, dims).as_ref(),
                            &sigma,
                            best,
                        );
                        for (v, x) in v.iter_mut().zip(pts) {
                            if excluded(x) {
                                *v = f64::NEG_INFINITY;
                            }
                        }
                        v
                    };
                    let evaluations = budget * sigma.len();
                    let mut rng = seeded_rng(&[seed]);
                    let lattice = SigmaLattice::new(&sigma, evaluations, &mut rng).unwrap();
                    let points = lattice.evaluation_points(&sigma);
                    let ei = mix.expected_improvement(points.as_ref(), best);
                    let mut exact = lattice.unscented(&sigma, &ei, &vec![true; ei.len()]);
                    let top_up =
                        latin_hypercube(budget.saturating_sub(exact.len()), dims, &mut rng);
                    exact.extend(top_up, &mut f);

                    let mut rng = seeded_rng(&[seed]);
                    let mut screened =
                        ScreenedLattice::new(&mix, &sigma, best, evaluations, &mut rng).unwrap();
                    let mut stage = screened.stage();
                    let top_up =
                        latin_hypercube(budget.saturating_sub(stage.len()), dims, &mut rng);
                    stage.extend(top_up, &mut f);
                    stage.settle(settings.local_starts, &excluded, |_, nodes| {
                        screened.exact(nodes)
                    });

                    let (x, v) =
                        refine(&mut f, &stage, dims, &settings, &excluded).expect("a start");
                    let (exact_x, exact_v) =
                        refine(&mut f, &exact, dims, &settings, &excluded).expect("a start");
                    assert_eq!((&x, v.to_bits()), (&exact_x, exact_v.to_bits()));
                    if excluding {
                        assert!(!excluded(&x));
                    } else {
                        assert!((v - f(std::slice::from_ref(&x))[0]).abs() <= 1e-12 * v.abs());
                        assert!(
                            v >= grid_max * (1.0 - 1e-3),
                            "dims {dims} seed {seed}: {v} < {grid_max}"
                        );
                        keep_off = Some(exact.point(exact.starts(1, &|_| false)[0]).to_vec());
                    }
                }
            }
        }
    }

    /// Settling a stage of bounds gives the starts, and their values, of the exact stage, asks
    /// for exact values only where bounds could reach a start, and respects exclusions.
    #[test]
    fn settling_a_stage_of_bounds_gives_the_exact_starts() {
        use rand::RngExt;
        let count = 3;
        let mut asked_in_all = 0;
        for seed in 0..40 {
            let mut rng = seeded_rng(&[7, seed]);
            let n = 400;
            let coords: Vec<f64> = (0..2 * n).map(|_| rng.random::<f64>()).collect();
            let truth: Vec<f64> = (0..n).map(|_| rng.random::<f64>().powi(4)).collect();
            // A few values exact, the rest bounds above them by up to 0.3.
            let exact_flags: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < 0.1).collect();
            let bounds: Vec<f64> = truth
                .iter()
                .zip(&exact_flags)
                .map(|(t, e)| {
                    if *e {
                        *t
                    } else {
                        t + 0.3 * rng.random::<f64>()
                    }
                })
                .collect();
            let centre = [rng.random::<f64>(), rng.random::<f64>()];
            let excluded = |x: &[f64]| distance(x, &centre) < 0.25;
            let exact = GlobalStage::from_rows(2, coords.clone(), truth.clone());
            let mut stage = GlobalStage::from_bounds(2, coords, bounds, exact_flags);
            let mut asked = 0;
            stage.settle(count, &excluded, |_, indices| {
                asked += indices.len();
                indices.iter().map(|&i| truth[i]).collect()
            });
            let starts = stage.starts(count, &excluded);
            assert_eq!(starts, exact.starts(count, &excluded), "seed {seed}");
            assert_eq!(starts.len(), count);
            for &i in &starts {
                assert_eq!(stage.values()[i].to_bits(), truth[i].to_bits());
                assert!(!excluded(stage.point(i)));
            }
            assert!(stage.unsettled(count, &excluded, 0).is_empty());
            asked_in_all += asked;
        }
        assert!(
            asked_in_all < 40 * 400 / 2,
            "{asked_in_all} of 16,000 settled"
        );
    }

    /// The screened argmax picks what argmax over exact values picks (the first of equals),
    /// computing fewer of them, whatever the slack of the bounds; a NaN bound computes all.
    #[test]
    fn screened_argmax_is_the_exact_argmax() {
        let mut rng = seeded_rng(&[5]);
        for case in 0..200 {
            let n = 1 + case % 40;
            // Coarse values, so that ties occur.
            let values: Vec<f64> = (0..n)
                .map(|_| (rng.random::<f64>() * 6.0).floor())
                .collect();
            let slack = if case % 3 == 0 { 0.0 } else { 2.0 };
            let bounds: Vec<f64> = values
                .iter()
                .map(|v| v + slack * rng.random::<f64>())
                .collect();
            let mut computed = 0;
            let found = screened_argmax(&bounds, 1 + case % 5, |rows: &[usize]| {
                computed += rows.len();
                Ok::<_, ()>(rows.iter().map(|&i| values[i]).collect())
            })
            .unwrap();
            let first = (0..n).fold(0, |b, i| if values[i] > values[b] { i } else { b });
            assert_eq!(
                found,
                Some((first, values[first])),
                "case {case}: {values:?}"
            );
            // Exact bounds: the first batch, then only the other maxima.
            let maxima = values.iter().filter(|v| **v == values[first]).count();
            if slack == 0.0 {
                assert!(
                    computed <= 1 + case % 5 + maxima,
                    "case {case}: {computed} computed"
                );
            }
        }
        let values = [1.0, 3.0, 2.0, 0.0];
        let screen = |bounds: &[f64]| {
            let mut computed = 0;
            let found = screened_argmax(bounds, 1, |rows: &[usize]| {
                computed += rows.len();
                Ok::<_, ()>(rows.iter().map(|&i| values[i]).collect())
            });
            (found, computed)
        };
        let one = screen(&[1.5, 3.5, 2.5, 0.5]);
        assert_eq!(one, (Ok(Some((1, 3.0))), 1), "one value computed");
        let all = screen(&[1.5, f64::NAN, 2.5, 0.5]);
        assert_eq!(all, (Ok(Some((1, 3.0))), 4), "a NaN bound screens nothing");
        assert_eq!(
            screened_argmax(&[1.0], 1, |_: &[usize]| Err("stopped")),
            Err("stopped")
        );
    }

    /// Where every value is minus infinity (a stop cut the stage short), the local stage still
    /// returns a point of the cube, one of its starts, not an empty one.
    #[test]
    fn refine_returns_a_start_when_every_value_is_minus_infinity() {
        let mut f = |batch: &[Vec<f64>]| vec![f64::NEG_INFINITY; batch.len()];
        let mut stage = GlobalStage::new(2);
        stage.extend(latin_hypercube(20, 2, &mut seeded_rng(&[3])), &mut f);
        let settings = MaximiserSettings::default();
        let (x, v) = refine(&mut f, &stage, 2, &settings, &|_| false).unwrap();
        assert_eq!(v, f64::NEG_INFINITY);
        assert!(
            (0..stage.len()).any(|i| stage.point(i) == x.as_slice()),
            "{x:?} is not a start"
        );
    }

    /// A narrow diagonal ridge, which plain compass search climbs in many short axis moves.
    #[test]
    fn compass_search_climbs_a_diagonal_ridge() {
        let peak = [0.62, 0.55];
        let ridge = |x: &[f64]| {
            let (u, v) = (x[0] - peak[0], x[1] - peak[1]);
            1.0 - 200.0 * (u - v).powi(2) - 2.0 * (u + v).powi(2)
        };
        let mut evaluations = 0;
        let mut f = |pts: &[Vec<f64>]| {
            evaluations += pts.len();
            pts.iter().map(|p| ridge(p)).collect::<Vec<f64>>()
        };
        let starts = vec![
            (vec![0.2, 0.1], ridge(&[0.2, 0.1])),
            (vec![0.9, 0.8], ridge(&[0.9, 0.8])),
        ];
        let settings = CompassSettings {
            initial_step: 0.05,
            min_step: 1e-6,
            max_rounds: 200,
            non_concave: NonConcaveModel::Skip,
        };
        let found = compass_search(&mut f, &|_| false, starts, &[0.0; 2], &[1.0; 2], &settings);
        for (x, v) in &found {
            assert!(1.0 - v < 1e-6, "value {v} at {x:?}");
            assert!(distance(x, &peak) < 1e-3, "{x:?}");
        }
        assert!(evaluations < 400, "{evaluations} evaluations");
    }

    /// A diagonal ridge that rises, convex along its crest, to the corner (1, 1): no axis move
    /// of the first steps gains and the stencil's model is not concave, so a search that skips
    /// such models halves its step down to a crawl; the shifted model climbs the crest.
    #[test]
    fn a_shifted_model_climbs_a_ridge_that_no_axis_move_climbs() {
        let ridge = |x: &[f64]| -100.0 * (x[0] - x[1]).powi(2) + 0.5 * (x[0] + x[1]).powi(2);
        let climb = |non_concave| {
            let mut evaluations = 0;
            let mut f = |pts: &[Vec<f64>]| {
                evaluations += pts.len();
                pts.iter().map(|p| ridge(p)).collect::<Vec<f64>>()
            };
            let start = vec![0.3, 0.3];
            let settings = CompassSettings {
                initial_step: 0.05,
                min_step: 1e-4,
                max_rounds: 100,
                non_concave,
            };
            let found = compass_search(
                &mut f,
                &|_| false,
                vec![(start.clone(), ridge(&start))],
                &[0.0; 2],
                &[1.0; 2],
                &settings,
            );
            (found[0].0.clone(), evaluations)
        };
        let (shifted, evaluations) = climb(NonConcaveModel::Shift);
        assert!(distance(&shifted, &[1.0, 1.0]) < 1e-3, "{shifted:?}");
        assert!(evaluations < 100, "{evaluations} evaluations");
        let (skipped, _) = climb(NonConcaveModel::Skip);
        assert!(distance(&skipped, &[1.0, 1.0]) > 0.1, "{skipped:?}");
    }

    /// No point reaches `f` twice in one search (successive stencils share points), and the
    /// search still climbs: a slope that moves the start along axis 0 many times, where each
    /// new stencil's x + s e_1 is the previous round's pair point.
    #[test]
    fn compass_search_evaluates_each_point_once() {
        let slope = |x: &[f64]| 3.0 * x[0] + 0.2 * x[1] - 4.0 * (x[1] - 0.4).powi(2);
        let mut seen = std::collections::HashSet::new();
        let mut repeats = 0;
        let mut f = |pts: &[Vec<f64>]| {
            for p in pts {
                let bits: Vec<u64> = p.iter().map(|c| c.to_bits()).collect();
                repeats += usize::from(!seen.insert(bits));
            }
            pts.iter().map(|p| slope(p)).collect::<Vec<f64>>()
        };
        let start = vec![0.1, 0.4];
        let starts = vec![(start.clone(), slope(&start))];
        let settings = CompassSettings {
            initial_step: 0.0625,
            min_step: 1e-4,
            max_rounds: 60,
            non_concave: NonConcaveModel::Skip,
        };
        let found = compass_search(&mut f, &|_| false, starts, &[0.0; 2], &[1.0; 2], &settings);
        assert_eq!(repeats, 0, "points evaluated again");
        assert!(found[0].0[0] > 0.99, "{:?}", found[0]);
    }

    /// A search that climbs into an excluded disc (worth minus infinity) crawls along its
    /// edge; told which points are excluded, it asks for no pair point of a stencil whose
    /// axis points reach into the disc, and ends where it ended without being told.
    #[test]
    fn excluded_axis_points_spare_the_pairs_and_change_nothing() {
        let centre = [0.62, 0.55];
        let inside_disc = |x: &[f64]| distance(x, &centre) < 0.1;
        let climb = |x: &[f64]| -(x[0] - centre[0]).powi(2) - 2.0 * (x[1] - centre[1]).powi(2);
        let search = |told: bool| {
            let mut evaluations = 0;
            let mut f = |pts: &[Vec<f64>]| {
                evaluations += pts.len();
                pts.iter()
                    .map(|p| {
                        if inside_disc(p) {
                            f64::NEG_INFINITY
                        } else {
                            climb(p)
                        }
                    })
                    .collect::<Vec<f64>>()
            };
            let starts: Vec<(Vec<f64>, f64)> = [[0.2, 0.3], [0.9, 0.9]]
                .into_iter()
                .map(|x| (x.to_vec(), climb(&x)))
                .collect();
            let settings = CompassSettings {
                initial_step: 0.05,
                min_step: 1e-4,
                max_rounds: 30,
                non_concave: NonConcaveModel::Skip,
            };
            let found = if told {
                compass_search(
                    &mut f,
                    &inside_disc,
                    starts,
                    &[0.0; 2],
                    &[1.0; 2],
                    &settings,
                )
            } else {
                compass_search(&mut f, &|_| false, starts, &[0.0; 2], &[1.0; 2], &settings)
            };
            (found, evaluations)
        };
        let (told, told_evaluations) = search(true);
        let (untold, untold_evaluations) = search(false);
        let bits = |found: &[(Vec<f64>, f64)]| -> Vec<Vec<u64>> {
            found
                .iter()
                .map(|(x, v)| x.iter().chain([v]).map(|c| c.to_bits()).collect())
                .collect()
        };
        assert_eq!(bits(&told), bits(&untold));
        for (x, _) in &told {
            assert!(
                !inside_disc(x) && distance(x, &centre) < 0.11,
                "{x:?} at the edge"
            );
        }
        assert!(
            told_evaluations < untold_evaluations,
            "{told_evaluations} against {untold_evaluations}"
        );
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
