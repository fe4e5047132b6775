//! Gaussian-process regression with a Matérn 5/2 kernel (paper eq. 1, one hyperparameter sample).
//!
//! With K = k(X, X) + sigma_n^2 I = L L^T and alpha = K^-1 y:
//! mu(x) = k(x, X) alpha, sigma^2(x) = k(x, x) - || L^-1 k(X, x) ||^2,
//! log p(y | X) = -y^T alpha / 2 - sum_i log L_ii - n log(2 pi) / 2.
//! Outputs are expected standardised by the caller. With a prior mean m (see [`PriorMean`]),
//! the GP models y - m(X) and predicts m(x) + k(x, X) alpha.
//!
//! Predictions run [`LANES`] points at a time, vectorised across the points: the cross-kernel
//! block, the mean and the forward substitution L v = k(X, x) are all loops over the points of
//! the block, in one function compiled for the widest vector unit the CPU has.

use std::cell::RefCell;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, MatRef, Par};
use rayon::prelude::*;

use super::kernel::{Matern52, PairwiseDifferences, matern_profile, matern_profile_single};
use super::prior_mean::PriorMean;
use super::simd::{Isa, multiversion};

/// Relative jitters tried in turn when the Gram matrix is not numerically positive definite
/// (duplicate points with tiny observation noise): each is multiplied by the signal variance.
const JITTERS: [f64; 5] = [0.0, 1e-10, 1e-8, 1e-6, 1e-4];

/// The smallest accepted Cholesky pivot, relative to the signal variance.
const MIN_PIVOT: f64 = 1e-12;

/// The relative (and, times s2, absolute) widening of a variance bound. The exact variance's
/// rounding error grows with n and K's condition number (at most about 1e6 for L here, by
/// [`MIN_PIVOT`]): at n = 1000, about 1e-7 s2.
const VARIANCE_BOUND_MARGIN: f64 = 1e-6;

/// The smallest largest weight |s2 alpha_j| at which upper bounds hold (see
/// [`GaussianProcess::upper_bounds_hold`]): 1e-6 times the profile's floor of 1e-31 is 1e-37,
/// above single precision's smallest normal number (1.2e-38). Standardised outputs give
/// weights of order one.
const MIN_BOUNDED_WEIGHT: f64 = 1e-6;

/// Points predicted together (the width of the vectorised loops; a short last block is padded,
/// so callers that split long predictions keep to multiples of it).
pub const LANES: usize = 32;

/// Points one parallel prediction task takes: eight blocks of [`LANES`] (about 0.15 ms at
/// n = 160), so that tasks cost little to schedule and blocks are the same as in one pass.
const TASK_POINTS: usize = 8 * LANES;

/// What a prediction computes besides the means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Spread {
    /// Nothing: the variances are returned as zeros.
    None,
    /// The posterior variances.
    Variance,
    /// Upper bounds of the means and the variances, in single precision and without the
    /// forward substitution (see [`GaussianProcess::predict_upper_bounds`]).
    Bounds,
}

/// One value per point of a block, aligned to a cache line (64 bytes, also the width of an
/// AVX-512 register) so that no vector load or store splits a cache line.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Lanes([f64; LANES]);

impl Lanes {
    const ZERO: Lanes = Lanes([0.0; LANES]);
}

/// A GP conditioned on data for one set of hyperparameters.
#[derive(Debug, Clone)]
pub struct GaussianProcess {
    kernel: Matern52,
    /// Training inputs scaled by sqrt(5) / l (see [`Matern52::scale_factors`]), row-major n x d.
    x_scaled: Vec<f64>,
    /// The rows of the Cholesky factor L, packed: row i holds L_i0 ..= L_ii.
    chol_rows: Vec<f64>,
    alpha: Vec<f64>,
    log_likelihood: f64,
    prior_mean: PriorMean,
}

/// The Gram matrix could not be factorised even with the largest jitter.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the kernel matrix is not positive definite")]
pub struct NotPositiveDefinite;

/// The memory a thread's likelihood evaluations reuse: the Gram matrix (factorised in place)
/// and faer's scratch space. A fresh n x n matrix per evaluation cost a memset and, above the
/// allocator's mmap threshold (n > 128), page faults: about 7 % of a MAP suggestion at n = 160.
/// Each thread that fits keeps one, of its last n (8 MB at 1000 observations, the most a study
/// holds): the rayon pool's threads for good, a blocking thread until it exits.
///
/// It remembers which factorisation it holds, so that fitting a GP where the same thread has
/// just evaluated its likelihood (a chain's last state, see
/// [`super::hyperparameters::advance_chains`]) factorises nothing again: the same inputs, the
/// same bits.
struct Workspace {
    gram: Mat<f64>,
    scratch: MemBuffer,
    holds: Option<FactorKey>,
}

/// What a factorisation depends on: the point set and the bits of the kernel and the noise.
#[derive(Debug, PartialEq)]
struct FactorKey {
    points: u64,
    bits: Vec<u64>,
}

impl FactorKey {
    fn new(diffs: &PairwiseDifferences, kernel: &Matern52, noise_variance: f64) -> Self {
        let values = kernel
            .length_scales
            .iter()
            .chain([&kernel.signal_variance, &noise_variance]);
        Self {
            points: diffs.id(),
            bits: values.map(|v| v.to_bits()).collect(),
        }
    }
}

impl Workspace {
    fn new(n: usize) -> Self {
        Self {
            gram: Mat::zeros(n, n),
            scratch: MemBuffer::new(cholesky_in_place_scratch::<f64>(
                n,
                Par::Seq,
                Default::default(),
            )),
            holds: None,
        }
    }
}

thread_local! {
    static WORKSPACE: RefCell<Option<Workspace>> = const { RefCell::new(None) };
}

/// Factorises K = k(X, X) + noise_variance I in place in `work.gram` (its lower triangle
/// becomes L), adding the smallest jitter of [`JITTERS`] that works; a failed attempt
/// overwrites the matrix, so each retry builds it afresh. Nothing to do when `work` already
/// holds this factorisation. Single-threaded: callers parallelise across particles, and
/// faer's threads would only add overhead at these sizes.
fn factor(
    work: &mut Workspace,
    diffs: &PairwiseDifferences,
    kernel: &Matern52,
    noise_variance: f64,
) -> Result<(), NotPositiveDefinite> {
    let key = FactorKey::new(diffs, kernel, noise_variance);
    if work.holds.as_ref() == Some(&key) {
        return Ok(());
    }
    work.holds = None;
    let n = diffs.len();
    let signal_variance = kernel.signal_variance;
    for jitter in JITTERS {
        let gram = &mut work.gram;
        diffs.gram_into(kernel, noise_variance, gram);
        for i in 0..n {
            gram[(i, i)] += jitter * signal_variance;
        }
        let done = cholesky_in_place(
            gram.as_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut work.scratch),
            Default::default(),
        );
        // A pivot L_ii^2 is the variance left at point i given the points before it; below
        // MIN_PIVOT * s2 it is rounding noise (a duplicate point without noise), not information.
        let well_conditioned = (0..n).all(|i| gram[(i, i)].powi(2) >= MIN_PIVOT * signal_variance);
        if done.is_ok() && well_conditioned {
            work.holds = Some(key);
            return Ok(());
        }
    }
    Err(NotPositiveDefinite)
}

/// Solves L L^T a = y.
fn cholesky_solve(chol: MatRef<'_, f64>, y: &[f64]) -> Vec<f64> {
    let mut rhs = Mat::from_fn(y.len(), 1, |i, _| y[i]);
    solve_lower_triangular_in_place(chol, rhs.as_mut(), Par::Seq);
    solve_upper_triangular_in_place(chol.transpose(), rhs.as_mut(), Par::Seq);
    (0..y.len()).map(|i| rhs[(i, 0)]).collect()
}

/// Conditions on the data and hands `then` the Cholesky factor L (lower triangle; the upper
/// one holds no meaning), alpha and the log marginal likelihood. L lives in this thread's
/// [`Workspace`] and is overwritten by the next fit on the thread.
fn condition<R>(
    diffs: &PairwiseDifferences,
    y: &[f64],
    kernel: &Matern52,
    noise_variance: f64,
    then: impl FnOnce(MatRef<'_, f64>, Vec<f64>, f64) -> R,
) -> Result<R, NotPositiveDefinite> {
    let n = y.len();
    WORKSPACE.with_borrow_mut(|slot| {
        let work = match slot {
            Some(w) if w.gram.nrows() == n => w,
            _ => slot.insert(Workspace::new(n)),
        };
        factor(work, diffs, kernel, noise_variance)?;
        let chol = work.gram.as_ref();
        let alpha = cholesky_solve(chol, y);
        let fit: f64 = y.iter().zip(&alpha).map(|(a, b)| a * b).sum();
        let log_det: f64 = (0..n).map(|i| chol[(i, i)].ln()).sum();
        let ll = -0.5 * fit - log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        Ok(then(chol, alpha, ll))
    })
}

/// log p(y | X, kernel); minus infinity where the Gram matrix cannot be factorised.
pub fn log_marginal_likelihood(
    diffs: &PairwiseDifferences,
    y: &[f64],
    kernel: &Matern52,
    noise_variance: f64,
) -> f64 {
    condition(diffs, y, kernel, noise_variance, |_, _, ll| ll).unwrap_or(f64::NEG_INFINITY)
}

impl GaussianProcess {
    /// Conditions a zero-mean GP on rows of `x` (n x d) and outputs `y`.
    pub fn fit(
        x: MatRef<'_, f64>,
        y: &[f64],
        kernel: Matern52,
        noise_variance: f64,
    ) -> Result<Self, NotPositiveDefinite> {
        let diffs = PairwiseDifferences::new(x);
        Self::fit_with(&diffs, x, y, kernel, noise_variance, PriorMean::ZERO)
    }

    /// Conditions the GP with `prior_mean` on rows of `x` and outputs `y`, reusing precomputed
    /// pairwise differences of `x`. Its likelihood is that of the residuals y - m(X).
    pub fn fit_with(
        diffs: &PairwiseDifferences,
        x: MatRef<'_, f64>,
        y: &[f64],
        kernel: Matern52,
        noise_variance: f64,
        prior_mean: PriorMean,
    ) -> Result<Self, NotPositiveDefinite> {
        let residuals = prior_mean.residuals(x, y);
        let (chol_rows, alpha, log_likelihood) = condition(
            diffs,
            &residuals,
            &kernel,
            noise_variance,
            |chol, alpha, ll| {
                let rows = (0..residuals.len())
                    .flat_map(|i| (0..=i).map(move |j| (i, j)))
                    .map(|(i, j)| chol[(i, j)])
                    .collect::<Vec<f64>>();
                (rows, alpha, ll)
            },
        )?;
        let factors = kernel.scale_factors();
        let x_scaled = (0..x.nrows())
            .flat_map(|i| (0..x.ncols()).map(move |k| (i, k)))
            .map(|(i, k)| x[(i, k)] * factors[k])
            .collect();
        Ok(Self {
            x_scaled,
            kernel,
            chol_rows,
            alpha,
            log_likelihood,
            prior_mean,
        })
    }

    pub fn kernel(&self) -> &Matern52 {
        &self.kernel
    }

    /// The bytes its arrays hold (the packed factor, n (n + 1) / 2 numbers, dominates).
    pub fn heap_bytes(&self) -> usize {
        (self.x_scaled.len() + self.chol_rows.len() + self.alpha.len()) * size_of::<f64>()
    }

    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// Posterior means and variances of the latent function at the rows of `points`,
    /// written into `means` and `variances` (one entry per row).
    pub fn predict_into(&self, points: MatRef<'_, f64>, means: &mut [f64], variances: &mut [f64]) {
        self.predict_blocks(points, means, Some((variances, Spread::Variance)));
    }

    /// Upper bounds of the posterior means and variances, at a fraction of their cost: the
    /// screen of the global stage, whose survivors get exact values.
    /// - The kernel values are single precision ([`matern_profile_single`], r^2 still in double
    ///   precision), with a bound e_j of each one's error; the mean's bound adds
    ///   sum_j |alpha_j| s2 e_j, widened by 1 % (the single-precision sum of the bounds rounds
    ///   by at most n 2^-24 of itself, and the double-precision sums by far less than e_j).
    /// - Conditioning on fewer points never leaves less variance, so the variance given the one
    ///   training point j with the largest k(x, x_j), s2 - k(x, x_j)^2 / K_jj (K_jj = L_00^2,
    ///   the same for every j), bounds the variance given all of them; it is taken with the
    ///   lower bound of that kernel value and widened by [`VARIANCE_BOUND_MARGIN`] of itself and
    ///   of s2, far more than the rounding of the exact variance.
    pub fn predict_upper_bounds(&self, points: MatRef<'_, f64>) -> (Vec<f64>, Vec<f64>) {
        let mut means = vec![0.0; points.nrows()];
        let mut bounds = vec![0.0; points.nrows()];
        self.predict_blocks(points, &mut means, Some((&mut bounds, Spread::Bounds)));
        (means, bounds)
    }

    /// Whether [`Self::predict_upper_bounds`] holds. Its error terms are summed in single
    /// precision, each with a floor of 1e-31 times its weight |s2 alpha_j| (the profile's
    /// cut-off); with the largest weight at least [`MIN_BOUNDED_WEIGHT`] that floor alone is a
    /// normal single-precision number larger than every term that could underflow, so the
    /// bound holds. Below it (outputs of subnormal size, which standardisation keeps as they are
    /// when they are all alike) the screens must compute exact values instead.
    pub fn upper_bounds_hold(&self) -> bool {
        let s2 = self.kernel.signal_variance;
        let largest = self.alpha.iter().fold(0.0f64, |m, a| m.max((a * s2).abs()));
        largest >= MIN_BOUNDED_WEIGHT
    }

    /// Posterior means alone: m(x) + k(x, X) alpha, without the O(n^2) variance term.
    pub fn predict_mean(&self, points: MatRef<'_, f64>) -> Vec<f64> {
        let mut means = vec![0.0; points.nrows()];
        self.predict_blocks(points, &mut means, None);
        means
    }

    /// Predicts every row of `points`: batches of more than [`TASK_POINTS`] rows are split
    /// into tasks of that many, run in parallel (a lone GP, as in MAP mode, then uses every
    /// thread; a point's prediction does not depend on the task or block it is in).
    fn predict_blocks(
        &self,
        points: MatRef<'_, f64>,
        means: &mut [f64],
        variances: Option<(&mut [f64], Spread)>,
    ) {
        if points.nrows() <= TASK_POINTS {
            return self.predict_rows(points, 0, means, variances);
        }
        match variances {
            Some((variances, spread)) => means
                .par_chunks_mut(TASK_POINTS)
                .zip(variances.par_chunks_mut(TASK_POINTS))
                .enumerate()
                .for_each(|(task, (mu, var))| {
                    self.predict_rows(points, task * TASK_POINTS, mu, Some((var, spread)))
                }),
            None => means
                .par_chunks_mut(TASK_POINTS)
                .enumerate()
                .for_each(|(task, mu)| self.predict_rows(points, task * TASK_POINTS, mu, None)),
        }
    }

    /// Predicts rows `first .. first + means.len()` of `points`, [`LANES`] at a time.
    fn predict_rows(
        &self,
        points: MatRef<'_, f64>,
        first: usize,
        means: &mut [f64],
        mut variances: Option<(&mut [f64], Spread)>,
    ) {
        let (m, d) = (means.len(), points.ncols());
        let spread = variances
            .as_ref()
            .map_or(Spread::None, |(_, spread)| *spread);
        let mut raw = vec![Lanes::ZERO; d];
        let mut block = vec![Lanes::ZERO; d];
        let n = self.alpha.len();
        // Per training point: k and then v for exact values, single-precision r^2 for bounds.
        let (mut work, mut squares, weights) = match spread {
            Spread::Bounds => (Vec::new(), vec![[0.0f32; LANES]; n], self.kernel_weights()),
            _ => (vec![Lanes::ZERO; n], Vec::new(), Vec::new()),
        };
        let isa = Isa::widest();
        let factors = self.kernel.scale_factors();
        for start in (0..m).step_by(LANES) {
            let len = LANES.min(m - start);
            // A short last block repeats its last point.
            for (k, coords) in raw.iter_mut().enumerate() {
                for (c, v) in coords.0.iter_mut().enumerate() {
                    *v = points[(first + start + c.min(len - 1), k)];
                }
            }
            for ((scaled, coords), factor) in block.iter_mut().zip(&raw).zip(&factors) {
                for (s, v) in scaled.0.iter_mut().zip(&coords.0) {
                    *s = v * factor;
                }
            }
            let (mut mu, var) = if spread == Spread::Bounds {
                bound_block_on(isa, self, &block, &weights, &mut squares)
            } else {
                predict_block_on(isa, self, &block, &mut work, spread)
            };
            self.prior_mean
                .add_to_block(raw.iter().map(|coords| &coords.0), &mut mu);
            means[start..start + len].copy_from_slice(&mu[..len]);
            if let Some((v, _)) = variances.as_mut() {
                v[start..start + len].copy_from_slice(&var[..len]);
            }
        }
    }

    /// The weights of the unit kernel profiles in the mean, s2 alpha_j (for
    /// [`bound_block`]).
    fn kernel_weights(&self) -> Vec<f64> {
        let s2 = self.kernel.signal_variance;
        self.alpha.iter().map(|a| a * s2).collect()
    }

    /// Posterior means and variances at the rows of `points`.
    pub fn predict(&self, points: MatRef<'_, f64>) -> (Vec<f64>, Vec<f64>) {
        let mut means = vec![0.0; points.nrows()];
        let mut variances = vec![0.0; points.nrows()];
        self.predict_into(points, &mut means, &mut variances);
        (means, variances)
    }
}

/// Means and variances at a block of points given by their scaled coordinates
/// (`block[k].0[c]` is coordinate k of point c): k_c = k(X, x_c), mu_c = k_c . alpha, then
/// v_c = L^-1 k_c by forward substitution and sigma_c^2 = s2 - |v_c|^2 (floored at 1e-12 s2).
/// `work` (one row per training point) holds k and then v. Without a variance (`spread`) the
/// substitution is skipped and the variances are returned as zeros (bounds are
/// [`bound_block`]'s).
///
/// The pair step of the substitution runs over the block's points in chunks of `CHUNK`, so that
/// its 2 x `CHUNK` accumulators stay in registers (see [`predict_block_on`]); each point's sums
/// run in the same order whatever the chunk, so every chunk width gives the same bits.
#[inline(always)]
fn predict_block<const CHUNK: usize>(
    gp: &GaussianProcess,
    block: &[Lanes],
    work: &mut [Lanes],
    spread: Spread,
) -> ([f64; LANES], [f64; LANES]) {
    let d = block.len();
    let s2 = gp.kernel.signal_variance;
    for (row, x) in work.iter_mut().zip(gp.x_scaled.chunks_exact(d)) {
        row.0 = squared_distances(x, block);
    }
    for row in work.iter_mut() {
        matern_profile(&mut row.0, s2);
    }

    let mut mean = [0.0; LANES];
    for (row, a) in work.iter().zip(&gp.alpha) {
        for (m, k) in mean.iter_mut().zip(&row.0) {
            *m = a.mul_add(*k, *m);
        }
    }

    match spread {
        Spread::None | Spread::Bounds => return (mean, [0.0; LANES]),
        Spread::Variance => {}
    }
    // Rows of L are solved in pairs: both rows' sums over the rows solved before them read each
    // solved row once (eight independent chains of multiply-adds instead of four), and each
    // row's sum still runs in column order, as one row at a time would.
    let n = gp.alpha.len();
    let l_row = |i: usize| &gp.chol_rows[i * (i + 1) / 2..][..i + 1];
    let mut explained = [0.0; LANES];
    let mut i = 0;
    while i < n {
        let (solved, current) = work.split_at_mut(i);
        if i + 1 < n {
            let (first, second) = current.split_at_mut(1);
            let (mut a0, mut a1) = (first[0].0, second[0].0);
            for chunk in (0..LANES).step_by(CHUNK) {
                let lanes = chunk..chunk + CHUNK;
                let mut c0: [f64; CHUNK] = a0[lanes.clone()].try_into().expect("a whole chunk");
                let mut c1: [f64; CHUNK] = a1[lanes.clone()].try_into().expect("a whole chunk");
                for ((l0, l1), v) in l_row(i).iter().zip(l_row(i + 1)).zip(solved.iter()) {
                    for ((x0, x1), vc) in c0.iter_mut().zip(c1.iter_mut()).zip(&v.0[lanes.clone()])
                    {
                        *x0 = (-l0).mul_add(*vc, *x0);
                        *x1 = (-l1).mul_add(*vc, *x1);
                    }
                }
                a0[lanes.clone()].copy_from_slice(&c0);
                a1[lanes].copy_from_slice(&c1);
            }
            solve_row(&mut first[0].0, &a0, l_row(i)[i], &mut explained);
            eliminate(&mut a1, &l_row(i + 1)[i..=i], first);
            solve_row(&mut second[0].0, &a1, l_row(i + 1)[i + 1], &mut explained);
            i += 2;
        } else {
            let mut a0 = current[0].0;
            eliminate(&mut a0, l_row(i), solved);
            solve_row(&mut current[0].0, &a0, l_row(i)[i], &mut explained);
            i += 1;
        }
    }
    // Loops over the lanes rather than array maps, which are calls the compiler need not
    // inline into this instruction set's code.
    let mut variance = [0.0; LANES];
    for (v, e) in variance.iter_mut().zip(&explained) {
        *v = (s2 - e).max(1e-12 * s2);
    }
    (mean, variance)
}

/// r^2 = sum_k (x_k - b_k)^2 between one scaled training point `x` and every point of a block
/// of scaled coordinates, summed axis by axis (the same bits for exact values and bounds).
#[inline(always)]
fn squared_distances(x: &[f64], block: &[Lanes]) -> [f64; LANES] {
    let mut r2 = [0.0; LANES];
    for (xk, coords) in x.iter().zip(block) {
        for (acc, b) in r2.iter_mut().zip(&coords.0) {
            let t = xk - b;
            *acc += t * t;
        }
    }
    r2
}

/// Upper bounds of the means (without the prior mean) and of the variances at a block of
/// points given by their scaled coordinates, as [`GaussianProcess::predict_upper_bounds`]
/// states them; `weights` are s2 alpha_j and `squares` (one row per training point) takes the
/// squared distances. Per training point: r^2 in double precision ([`squared_distances`], as
/// for exact values), the unit profile and its error bound in single precision, the mean's
/// sum in double precision.
///
/// In two passes: r^2 to every training point first, then the profiles and the sums. In one
/// pass, each training point's chain from the coordinates through r^2, the square root and
/// the exponential to the sums was longer than the out-of-order window could overlap with the
/// next point's (llvm-mca, Zen 3): the two passes give the same bits a quarter faster on the
/// AMD EPYC (1.3-1.5 against 1.8-1.9 ns per pair of points, one thread).
#[inline(always)]
fn bound_block(
    gp: &GaussianProcess,
    block: &[Lanes],
    weights: &[f64],
    squares: &mut [[f32; LANES]],
) -> ([f64; LANES], [f64; LANES]) {
    let d = block.len();
    let s2 = gp.kernel.signal_variance;
    for (row, x) in squares.iter_mut().zip(gp.x_scaled.chunks_exact(d)) {
        for (s, v) in row.iter_mut().zip(&squared_distances(x, block)) {
            *s = *v as f32;
        }
    }
    let mut mean = [0.0f64; LANES];
    let mut slack = [0.0f32; LANES];
    let mut nearest = [0.0f32; LANES];
    for (row, &weight) in squares.iter().zip(weights) {
        // Separate loops, so that each vectorises at its own width: the single-precision
        // ones at twice the double-precision lanes (one loop for all three sums was about
        // 10 % slower).
        let mut profile = [0.0f32; LANES];
        let mut error = [0.0f32; LANES];
        for ((p, e), r2) in profile.iter_mut().zip(&mut error).zip(row) {
            (*p, *e) = matern_profile_single(*r2);
        }
        for (m, p) in mean.iter_mut().zip(&profile) {
            *m = weight.mul_add(*p as f64, *m);
        }
        let size = weight.abs() as f32;
        for ((s, n), (p, e)) in slack
            .iter_mut()
            .zip(&mut nearest)
            .zip(profile.iter().zip(&error))
        {
            *s = size.mul_add(*e, *s);
            // p - 2 e rounds to at most p - e, a lower bound of the unit kernel value.
            let low = 2.0f32.mul_add(-e, *p);
            *n = if low > *n { low } else { *n };
        }
    }
    let diagonal = gp.chol_rows[0] * gp.chol_rows[0];
    let mut variance = [0.0; LANES];
    for c in 0..LANES {
        mean[c] = (slack[c] as f64).mul_add(1.01, mean[c]);
        let k = s2 * nearest[c].max(0.0) as f64;
        let single = s2 - k * k / diagonal;
        variance[c] = single.mul_add(1.0 + VARIANCE_BOUND_MARGIN, VARIANCE_BOUND_MARGIN * s2);
    }
    (mean, variance)
}

multiversion! {
    /// [`bound_block`] on an instruction set.
    fn bound_block_on(
        gp: &GaussianProcess,
        block: &[Lanes],
        weights: &[f64],
        squares: &mut [[f32; LANES]],
    ) -> ([f64; LANES], [f64; LANES]) => bound_block;
}

/// acc -= sum_j l_j v_j over the solved rows v_j (j in order, as far as both reach).
#[inline(always)]
fn eliminate(acc: &mut [f64; LANES], l: &[f64], solved: &[Lanes]) {
    for (l, v) in l.iter().zip(solved) {
        for (a, vc) in acc.iter_mut().zip(&v.0) {
            *a = (-l).mul_add(*vc, *a);
        }
    }
}

/// Row i of v = L^-1 k from its remaining sum: v_i = acc / L_ii, and |v|^2 += v_i^2.
#[inline(always)]
fn solve_row(out: &mut [f64; LANES], acc: &[f64; LANES], pivot: f64, explained: &mut [f64; LANES]) {
    let inverse_pivot = 1.0 / pivot;
    for ((o, a), e) in out.iter_mut().zip(acc).zip(explained.iter_mut()) {
        let v = a * inverse_pivot;
        *o = v;
        *e = v.mul_add(v, *e);
    }
}

/// [`predict_block`] on an instruction set, in the widest chunk of points whose accumulators
/// fit its register file: the pair step keeps 2 x `CHUNK` values live, which at 32 points are 8
/// of AVX-512's 32 vector registers but all 16 of AVX2's (the compiler then spilled four of
/// them to the stack and back on every solved row). AVX2 and the portable path take 16 points.
fn predict_block_on(
    isa: Isa,
    gp: &GaussianProcess,
    block: &[Lanes],
    work: &mut [Lanes],
    spread: Spread,
) -> ([f64; LANES], [f64; LANES]) {
    if isa == Isa::Avx512 {
        predict_block_in_chunks_of_32(isa, gp, block, work, spread)
    } else {
        predict_block_in_chunks_of_16(isa, gp, block, work, spread)
    }
}

multiversion! {
    /// [`predict_block`] with chunks of 32 points (AVX-512: 4 registers per row).
    fn predict_block_in_chunks_of_32(
        gp: &GaussianProcess,
        block: &[Lanes],
        work: &mut [Lanes],
        spread: Spread,
    ) -> ([f64; LANES], [f64; LANES]) => predict_block::<32>;
}

multiversion! {
    /// [`predict_block`] with chunks of 16 points (AVX2: 4 registers per row).
    fn predict_block_in_chunks_of_16(
        gp: &GaussianProcess,
        block: &[Lanes],
        work: &mut [Lanes],
        spread: Spread,
    ) -> ([f64; LANES], [f64; LANES]) => predict_block::<16>;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three points in 1-D with known kernel values: the posterior is computed by hand with an
    /// explicit 3 x 3 inverse (Cramer's rule) and compared.
    #[test]
    fn three_point_posterior_matches_the_closed_form() {
        let kernel = Matern52 {
            length_scales: vec![0.5],
            signal_variance: 2.0,
        };
        let xs = [0.1, 0.4, 0.8];
        let ys = [0.3, -0.5, 1.2];
        let noise = 0.01;
        let x = Mat::from_fn(3, 1, |i, _| xs[i]);
        let gp = GaussianProcess::fit(x.as_ref(), &ys, kernel.clone(), noise).unwrap();

        let k = |a: f64, b: f64| kernel.value(&[a], &[b]);
        let m: Vec<Vec<f64>> = (0..3)
            .map(|i| {
                (0..3)
                    .map(|j| k(xs[i], xs[j]) + if i == j { noise } else { 0.0 })
                    .collect()
            })
            .collect();
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        let cof = |r: usize, c: usize| {
            let rows: Vec<usize> = (0..3).filter(|&i| i != r).collect();
            let cols: Vec<usize> = (0..3).filter(|&j| j != c).collect();
            let minor = m[rows[0]][cols[0]] * m[rows[1]][cols[1]]
                - m[rows[0]][cols[1]] * m[rows[1]][cols[0]];
            if (r + c).is_multiple_of(2) {
                minor
            } else {
                -minor
            }
        };
        let inv: Vec<Vec<f64>> = (0..3)
            .map(|i| (0..3).map(|j| cof(j, i) / det).collect())
            .collect();

        let at = 0.55;
        let kv: Vec<f64> = xs.iter().map(|&xi| k(at, xi)).collect();
        let weights: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| inv[i][j] * ys[j]).sum())
            .collect();
        let mean: f64 = (0..3).map(|i| kv[i] * weights[i]).sum();
        let quad: f64 = (0..3)
            .map(|i| (0..3).map(|j| kv[i] * inv[i][j] * kv[j]).sum::<f64>())
            .sum();
        let var = 2.0 - quad;
        let ll = -0.5 * (0..3).map(|i| ys[i] * weights[i]).sum::<f64>()
            - 0.5 * det.ln()
            - 1.5 * (2.0 * std::f64::consts::PI).ln();

        let (mu, s2) = gp.predict(Mat::from_fn(1, 1, |_, _| at).as_ref());
        assert!((mu[0] - mean).abs() < 1e-12, "{} vs {mean}", mu[0]);
        assert!((s2[0] - var).abs() < 1e-12, "{} vs {var}", s2[0]);
        assert!((gp.log_likelihood() - ll).abs() < 1e-10);
    }

    /// The vectorised paths (AVX-512, AVX2 + FMA, where the CPU has them), in either chunk
    /// width, give the bits of the portable one.
    #[test]
    fn every_code_path_gives_the_same_bits() {
        let kernel = Matern52 {
            length_scales: vec![0.3, 0.6, 0.4],
            signal_variance: 1.3,
        };
        let x = Mat::from_fn(45, 3, |i, j| ((i * 13 + j * 7) % 29) as f64 / 29.0);
        let y: Vec<f64> = (0..45).map(|i| (i as f64 * 0.7).sin()).collect();
        let gp = GaussianProcess::fit(x.as_ref(), &y, kernel.clone(), 1e-8).unwrap();
        let factors = kernel.scale_factors();
        let block: Vec<Lanes> = (0..3)
            .map(|k| {
                Lanes(std::array::from_fn(|c| {
                    ((c * 5 + k) % 17) as f64 / 17.0 * factors[k]
                }))
            })
            .collect();
        let mut work = vec![Lanes::ZERO; 45];
        for spread in [Spread::None, Spread::Variance] {
            let portable = predict_block::<LANES>(&gp, &block, &mut work, spread);
            for isa in Isa::available() {
                let chunks_of_32 =
                    predict_block_in_chunks_of_32(isa, &gp, &block, &mut work, spread);
                let chunks_of_16 =
                    predict_block_in_chunks_of_16(isa, &gp, &block, &mut work, spread);
                assert_eq!(chunks_of_32, portable, "{isa:?}, {spread:?}, chunks of 32");
                assert_eq!(chunks_of_16, portable, "{isa:?}, {spread:?}, chunks of 16");
            }
        }
        let weights = gp.kernel_weights();
        let mut squares = vec![[0.0f32; LANES]; 45];
        let portable = bound_block(&gp, &block, &weights, &mut squares);
        for isa in Isa::available() {
            assert_eq!(
                bound_block_on(isa, &gp, &block, &weights, &mut squares),
                portable,
                "{isa:?}, bounds"
            );
        }
    }

    /// The upper bounds lie above the means and variances, and not far above: the means by
    /// little more than single precision's rounding, the variances near the data (where one
    /// training point explains most of the variance) by little more than the margins. Length
    /// scales from long to the shortest the sampler allows (0.005, where most kernel values
    /// fall below the single-precision profile's cut-off).
    #[test]
    fn upper_bounds_bound_the_means_and_variances() {
        let x = Mat::from_fn(60, 3, |i, j| ((i * 13 + j * 7) % 31) as f64 / 31.0);
        let y: Vec<f64> = (0..60).map(|i| (i as f64 * 0.9).cos()).collect();
        for length_scales in [vec![0.2, 0.3, 0.25], vec![0.005, 0.01, 0.02], vec![3.0; 3]] {
            let kernel = Matern52 {
                length_scales,
                signal_variance: 1.7,
            };
            for noise in [1e-8, 1e-2] {
                let gp = GaussianProcess::fit(x.as_ref(), &y, kernel.clone(), noise).unwrap();
                let p = Mat::from_fn(700, 3, |i, j| ((i * 37 + j * 17) % 101) as f64 / 100.0);
                let (mu, var) = gp.predict(p.as_ref());
                let (bound_mu, bound) = gp.predict_upper_bounds(p.as_ref());
                let scale: f64 = gp.kernel_weights().iter().map(|w| w.abs()).sum();
                for (m, b) in mu.iter().zip(&bound_mu) {
                    assert!(b >= m && b - m <= 1e-5 * scale, "{b} against {m}");
                }
                for (v, b) in var.iter().zip(&bound) {
                    assert!(b >= v && *b <= 1.7 * (1.0 + 2e-6), "{b} against {v}");
                }
                let (_, at_data) = gp.predict_upper_bounds(x.as_ref());
                assert!(at_data.iter().all(|b| *b < noise + 1e-5), "{at_data:?}");
            }
        }
    }

    #[test]
    fn a_prior_mean_is_interpolated_at_the_data_and_reverted_to_far_from_it() {
        let x = Mat::from_fn(3, 2, |i, k| [[0.3, 0.4], [0.5, 0.5], [0.6, 0.7]][i][k]);
        let y = [0.2, -0.1, 0.4];
        let kernel = Matern52 {
            length_scales: vec![0.05, 0.05],
            signal_variance: 1.0,
        };
        let diffs = PairwiseDifferences::new(x.as_ref());
        let bowl = PriorMean::bowl(2.0);
        let gp =
            GaussianProcess::fit_with(&diffs, x.as_ref(), &y, kernel.clone(), 1e-10, bowl).unwrap();
        let (at_data, _) = gp.predict(x.as_ref());
        for (m, v) in at_data.iter().zip(&y) {
            assert!((m - v).abs() < 1e-6, "{m} against {v}");
        }
        let far = Mat::from_fn(2, 2, |i, k| [[0.0, 0.0], [1.0, 0.5]][i][k]);
        let (means, _) = gp.predict(far.as_ref());
        assert!((means[0] + 2.0).abs() < 1e-4, "a corner: {}", means[0]);
        assert!(
            (means[1] + 1.0).abs() < 1e-6,
            "a face's centre: {}",
            means[1]
        );
        let zero = PriorMean::ZERO;
        let zero =
            GaussianProcess::fit_with(&diffs, x.as_ref(), &y, kernel.clone(), 1e-10, zero).unwrap();
        let plain = GaussianProcess::fit(x.as_ref(), &y, kernel, 1e-10).unwrap();
        let bits = |gp: &GaussianProcess| {
            let (m, v) = gp.predict(far.as_ref());
            m.iter().chain(&v).map(|f| f.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(bits(&zero), bits(&plain), "the zero mean is the plain GP");
        assert!(
            gp.log_likelihood() != zero.log_likelihood(),
            "the residuals' likelihood"
        );
    }

    /// A fit on a thread whose last likelihood evaluation factorised the same Gram matrix (a
    /// chain's last state) reuses that factorisation, with the bits of a fresh fit; a fit after
    /// another kernel's or another point set's factorisation is not mistaken for it. The data
    /// hold a duplicate point without noise, so the factorisation needs a jitter.
    #[test]
    fn a_fit_reusing_the_last_factorisation_has_the_bits_of_a_fresh_one() {
        let x = Mat::from_fn(30, 2, |i, j| ((i % 29) * (3 + 4 * j) % 29) as f64 / 29.0);
        assert!((0..2).all(|j| x[(0, j)] == x[(29, j)]), "a duplicate point");
        let moved = Mat::from_fn(30, 2, |i, j| (x[(i, j)] + 0.01 * i as f64).fract());
        let y: Vec<f64> = (0..30).map(|i| (i as f64 * 0.7).sin()).collect();
        let kernel = Matern52 {
            length_scales: vec![0.3, 0.2],
            signal_variance: 1.2,
        };
        let other = Matern52 {
            length_scales: vec![0.3, 0.21],
            ..kernel.clone()
        };
        let diffs = PairwiseDifferences::new(x.as_ref());
        let fit = || {
            let gp = GaussianProcess::fit_with(
                &diffs,
                x.as_ref(),
                &y,
                kernel.clone(),
                0.0,
                PriorMean::ZERO,
            )
            .unwrap();
            let numbers = gp.chol_rows.iter().chain(&gp.alpha);
            let mut bits: Vec<u64> = numbers.map(|v| v.to_bits()).collect();
            bits.push(gp.log_likelihood.to_bits());
            bits
        };
        let likelihood = |diffs: &PairwiseDifferences, kernel: &Matern52| {
            assert!(log_marginal_likelihood(diffs, &y, kernel, 0.0).is_finite());
        };
        likelihood(&diffs, &other);
        let fresh = fit();
        likelihood(&diffs, &kernel);
        assert_eq!(fit(), fresh, "the factorisation reused");
        likelihood(&diffs, &other);
        assert_eq!(fit(), fresh, "after another kernel's");
        likelihood(&PairwiseDifferences::new(moved.as_ref()), &kernel);
        assert_eq!(fit(), fresh, "after another point set's");
    }

    #[test]
    fn duplicate_points_are_safe() {
        let kernel = Matern52 {
            length_scales: vec![0.2, 0.2],
            signal_variance: 1.0,
        };
        let x = Mat::from_fn(4, 2, |i, j| if i < 3 { 0.5 } else { 0.1 * j as f64 });
        let y = [1.0, 1.0, 1.0, -1.0];
        let gp = GaussianProcess::fit(x.as_ref(), &y, kernel, 0.0).unwrap();
        let (mu, var) = gp.predict(x.as_ref());
        assert!(mu.iter().chain(&var).all(|v| v.is_finite()));
        assert!((mu[0] - 1.0).abs() < 1e-3, "{mu:?} {var:?}");
    }

    #[test]
    fn batched_prediction_equals_one_at_a_time() {
        let kernel = Matern52 {
            length_scales: vec![0.3, 0.6, 0.4],
            signal_variance: 1.3,
        };
        let x = Mat::from_fn(20, 3, |i, j| ((i * 13 + j * 7) % 17) as f64 / 17.0);
        let y: Vec<f64> = (0..20).map(|i| (i as f64 * 0.7).sin()).collect();
        let gp = GaussianProcess::fit(x.as_ref(), &y, kernel, 1e-6).unwrap();
        let p = Mat::from_fn(600, 3, |i, j| ((i * 31 + j * 11) % 97) as f64 / 97.0);
        let (mu, var) = gp.predict(p.as_ref());
        assert_eq!(gp.predict_mean(p.as_ref()), mu);
        for i in [0, 31, 32, 255, 256, 599] {
            let (m1, v1) = gp.predict(p.subrows(i, 1));
            assert_eq!(mu[i], m1[0]);
            assert!((var[i] - v1[0]).abs() < 1e-14);
        }
    }
}
