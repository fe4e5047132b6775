//! The posterior over kernel hyperparameters and the samplers that draw from it.
//!
//! theta = (log l_1, ..., log l_d, log s2) for the Matérn 5/2 ARD kernel on standardised outputs.
//! Priors (independent): log l_k ~ N(1, 10^2), the reference library's, nearly flat over the
//! allowed range, so that the data decide between smooth and narrow features; log s2 ~ N(0, 1.5^2)
//! around the standardised output variance. Hard bounds keep the sampler away from numerically
//! meaningless values: l in [0.005, 20], s2 in [1e-3, 1e3]. (The reference library fixes s2 by
//! hand and does not standardise outputs; standardising and sampling s2 removes the hand-tuning.)

use rayon::prelude::*;

use super::gp::log_marginal_likelihood;
use super::kernel::{Matern52, PairwiseDifferences};
use super::maximise::{CompassSettings, NonConcaveModel, compass_search};
use super::slice;
use super::{seeded_rng, seeded_stream};

/// Independent Gaussian priors on the log hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    pub log_length_mean: f64,
    pub log_length_sd: f64,
    pub log_signal_mean: f64,
    pub log_signal_sd: f64,
}

impl Prior {
    /// The prior's centre, theta = (mean log l, ..., mean log s2) for `dims` inputs: where
    /// the chains and a cold MAP search start. (Not the GP's prior mean function, which is
    /// [`super::prior_mean::PriorMean`].)
    pub fn centre(&self, dims: usize) -> Vec<f64> {
        let mut theta = vec![self.log_length_mean; dims];
        theta.push(self.log_signal_mean);
        theta
    }
}

impl Default for Prior {
    fn default() -> Self {
        Self {
            log_length_mean: 1.0,
            log_length_sd: 10.0,
            log_signal_mean: 0.0,
            log_signal_sd: 1.5,
        }
    }
}

const LOG_LENGTH_BOUNDS: (f64, f64) = (-5.298_317_366_548_036, 2.995_732_273_553_991); // ln 0.005, ln 20
const LOG_SIGNAL_BOUNDS: (f64, f64) = (-6.907_755_278_982_137, 6.907_755_278_982_137); // ln 1e-3, ln 1e3

/// The kernel that `theta` stands for.
pub fn kernel_of(theta: &[f64]) -> Matern52 {
    let (logs, signal) = theta.split_at(theta.len() - 1);
    Matern52 {
        length_scales: logs.iter().map(|v| v.exp()).collect(),
        signal_variance: signal[0].exp(),
    }
}

/// log p(theta | X, y) up to a constant: log marginal likelihood plus log prior.
pub struct Posterior<'a> {
    pub diffs: &'a PairwiseDifferences,
    pub y: &'a [f64],
    pub noise_variance: f64,
    pub prior: Prior,
}

impl Posterior<'_> {
    pub fn bounds(&self, dims: usize) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![LOG_LENGTH_BOUNDS.0; dims];
        let mut hi = vec![LOG_LENGTH_BOUNDS.1; dims];
        lo.push(LOG_SIGNAL_BOUNDS.0);
        hi.push(LOG_SIGNAL_BOUNDS.1);
        (lo, hi)
    }

    pub fn log_density(&self, theta: &[f64]) -> f64 {
        let (logs, signal) = theta.split_at(theta.len() - 1);
        let in_bounds = logs
            .iter()
            .all(|v| (LOG_LENGTH_BOUNDS.0..=LOG_LENGTH_BOUNDS.1).contains(v))
            && (LOG_SIGNAL_BOUNDS.0..=LOG_SIGNAL_BOUNDS.1).contains(&signal[0]);
        if !in_bounds {
            return f64::NEG_INFINITY;
        }
        let p = &self.prior;
        let log_prior = -0.5
            * logs
                .iter()
                .map(|v| ((v - p.log_length_mean) / p.log_length_sd).powi(2))
                .sum::<f64>()
            - 0.5 * ((signal[0] - p.log_signal_mean) / p.log_signal_sd).powi(2);
        log_prior
            + log_marginal_likelihood(self.diffs, self.y, &kernel_of(theta), self.noise_variance)
    }
}

/// Slice-sampler tuning: the initial bracket width of each coordinate (log units) and the
/// stepping-out limit.
#[derive(Debug, Clone, PartialEq)]
pub struct SliceSettings {
    pub widths: Vec<f64>,
    pub max_steps: usize,
}

impl SliceSettings {
    /// The default bracket, [`DEFAULT_SLICE_WIDTH`] on each of `coordinates`.
    pub fn uniform(coordinates: usize) -> Self {
        Self::with_widths(vec![DEFAULT_SLICE_WIDTH; coordinates])
    }

    /// These bracket widths, with the default stepping-out limit.
    pub fn with_widths(widths: Vec<f64>) -> Self {
        Self {
            widths,
            max_steps: 10,
        }
    }

    /// Widths fitted to a population of chains: [`SLICE_WIDTHS_PER_SD`] times each
    /// coordinate's standard deviation across `thetas`, at most the coordinate's allowed range
    /// (`lo`, `hi`); the default where that is below [`MIN_SLICE_WIDTH`] or there are fewer
    /// than [`MIN_CHAINS_TO_FIT`] chains, whose spread says nothing of the posterior's (one
    /// chain, or chains that have not moved from their common start). Neal (2003, sec. 4.1)
    /// asks for a width of about the slice's typical size; the default, fit for the prior, is 5
    /// to 10 times that once a few dozen observations narrow the posterior, and shrinking the
    /// bracket back then took most of a coordinate update's likelihood evaluations (6.25 at
    /// n = 160 on the engine benchmark's data, 4.8 with these widths). Fitted at a burn-in and
    /// kept until the next (see the engine's schedule), so that each sweep between them is one
    /// fixed slice-sampling kernel, which leaves the posterior invariant; the widths depend on
    /// the chains' states where they were fitted, as a sampler adapted in its warm-up and
    /// then frozen does.
    pub fn fitted(thetas: &[Vec<f64>], lo: &[f64], hi: &[f64]) -> Self {
        if thetas.len() < MIN_CHAINS_TO_FIT {
            return Self::uniform(lo.len());
        }
        let m = thetas.len() as f64;
        let widths = (0..lo.len())
            .map(|k| {
                let mean = thetas.iter().map(|t| t[k]).sum::<f64>() / m;
                let variance = thetas.iter().map(|t| (t[k] - mean).powi(2)).sum::<f64>() / m;
                let width = SLICE_WIDTHS_PER_SD * variance.sqrt();
                if width >= MIN_SLICE_WIDTH {
                    width.min(hi[k] - lo[k])
                } else {
                    DEFAULT_SLICE_WIDTH
                }
            })
            .collect();
        Self::with_widths(widths)
    }
}

/// The initial bracket width before any burn-in (log units): about the prior's scale within
/// the bounds.
pub const DEFAULT_SLICE_WIDTH: f64 = 1.5;

/// Fitted bracket widths per standard deviation of the chains (see [`SliceSettings::fitted`]).
/// The chains' spread is a coordinate's marginal spread, wider than the conditional one a
/// coordinate update sees where coordinates correlate (length-scales with the signal
/// variance). Likelihood evaluations per fit of 10 chains at n = 160, for 1, 1.5, 2 and 3: 190,
/// 194, 203, 216 on the engine benchmark's Hartmann-3 data, 211-222, 195-202, 193-195,
/// 189-190 on two grasp studies (3-D UBO on the mug and the glass); 260 with the default.
pub const SLICE_WIDTHS_PER_SD: f64 = 2.0;

/// The narrowest fitted bracket (log units). Chains bunched closer than this have not spread
/// (they start from one point: with no burn-in, the prior's centre), and a bracket this narrow
/// would step out to a tenth of a log unit at most: the default is kept instead.
pub const MIN_SLICE_WIDTH: f64 = 0.01;

/// The fewest chains whose spread is taken for the posterior's (one chain has none; the
/// engine's default is 10).
pub const MIN_CHAINS_TO_FIT: usize = 4;

/// A long computation stopped early because `stop` said so (checked between its sweeps).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interrupted;

/// Never asks a computation to stop.
pub fn never() -> bool {
    false
}

/// One chain of an advance by several sweeps: its state, the sweeps it still owes, and how far
/// its random stream has been read. A stopped advance leaves its chains part-way, and advancing
/// them again on the same data and seed continues each stream where it stopped, so that a fit
/// stopped any number of times ends on the bits of one that never was. (Serialisable: the
/// engine stores part-way chains with the study.)
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Chain {
    pub theta: Vec<f64>,
    pub sweeps_left: usize,
    /// 32-bit words already read from the chain's stream (see [`advance_chains`]).
    pub stream_position: u64,
}

impl Chain {
    /// A chain at `theta` that owes `sweeps` sweeps on a stream read from its start.
    pub fn new(theta: Vec<f64>, sweeps: usize) -> Self {
        Self {
            theta,
            sweeps_left: sweeps,
            stream_position: 0,
        }
    }
}

/// Runs the sweeps each chain owes, chains in parallel, and hands each chain's final state to
/// `then` in the chain's own task, returning what it gave, chain by chain. Chain `i` draws from
/// its own random stream, derived from `seed` and `i` and read from its `stream_position`, so
/// the result does not depend on scheduling, nor on how often the advance was stopped and
/// resumed. A GP fitted by `then` at the final state of a chain that swept in this call
/// factorises nothing: a sweep's last likelihood evaluation is at its final state (unless a
/// shrinkage collapsed), and it left that factorisation on the thread (see `gp::Workspace`).
/// `stop` is asked before every sweep; once it says so, each chain keeps the sweeps it
/// completed (state, sweeps left, stream position) and the result is [`Interrupted`].
pub fn advance_chains<T: Send>(
    posterior: &Posterior<'_>,
    chains: &mut [Chain],
    settings: &SliceSettings,
    seed: u64,
    stop: &(dyn Fn() -> bool + Sync),
    then: impl Fn(&[f64]) -> T + Sync,
) -> Result<Vec<T>, Interrupted> {
    let finished: Vec<Option<T>> = chains
        .par_iter_mut()
        .enumerate()
        .map(|(i, chain)| {
            let log_density = |t: &[f64]| posterior.log_density(t);
            if chain.sweeps_left > 0 && !stop() {
                let mut rng = seeded_stream(&[seed, i as u64]);
                rng.set_word_pos(u128::from(chain.stream_position));
                let mut logp = log_density(&chain.theta);
                loop {
                    logp = slice::sweep(
                        &mut chain.theta,
                        logp,
                        &log_density,
                        &settings.widths,
                        settings.max_steps,
                        &mut rng,
                    );
                    chain.sweeps_left -= 1;
                    if chain.sweeps_left == 0 || stop() {
                        break;
                    }
                }
                chain.stream_position = u64::try_from(rng.get_word_pos())
                    .expect("a chain reads fewer than 2^64 words (2^58 sweeps at the least)");
            }
            (chain.sweeps_left == 0).then(|| then(&chain.theta))
        })
        .collect();
    finished
        .into_iter()
        .collect::<Option<_>>()
        .ok_or(Interrupted)
}

/// How a MAP search starts: slice-sampling sweeps that explore, then the first step of the
/// compass search that refines the best state visited. Compass steps are fractions of each
/// coordinate's allowed range (see [`compass_search`]): 8.29 log units for a length-scale,
/// 13.8 for the signal variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapSearch {
    pub sweeps: usize,
    pub initial_step: f64,
}

impl MapSearch {
    /// From the prior's centre: 30 sweeps explore, the compass starts at half of each range.
    pub const COLD: MapSearch = MapSearch {
        sweeps: 30,
        initial_step: 0.5,
    };
    /// From the previous mode (one observation fewer, so the new mode is near it): no sweep,
    /// the compass works at steps of 0.0075 and 0.00375 of the ranges (0.062 and 0.031 log
    /// units for a length-scale; the next halving falls below `MAP_MIN_STEP`). Measured on the
    /// engine benchmark's data (Hartmann-3, n = 40, 80, 160): the one sweep and the wider
    /// first steps of before (0.1, 0.05, ...) took most of the search's time at n = 160 (the
    /// sweep's evaluations run one after another; a search from 0.03 ends on the same points
    /// as one from 0.0075), and the modes found lie within 1e-3 of the old log densities at
    /// n = 40 and 80 and 0.03 above them at n = 160.
    pub const WARM: MapSearch = MapSearch {
        sweeps: 0,
        initial_step: 0.0075,
    };
}

/// The MAP's compass search stops below this step of each coordinate's range (0.025 log
/// units, 2.5 %, for a length-scale; 0.041 for the signal variance). Refining further gains
/// less than 1e-3 in log density (`a_warm_map_is_refined_to_a_thousandth_of_a_nat`), nothing
/// an acquisition can tell apart.
const MAP_MIN_STEP: f64 = 3e-3;

/// The posterior mode: a short slice-sampling run from `start` explores (see [`MapSearch`]),
/// the best state visited is refined by compass search. `stop` is asked between sweeps and
/// rounds (see [`advance_chains`]).
pub fn maximum_a_posteriori(
    posterior: &Posterior<'_>,
    start: &[f64],
    search: MapSearch,
    seed: u64,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<f64>, Interrupted> {
    let mut rng = seeded_rng(&[seed, u64::MAX]);
    let settings = SliceSettings::uniform(start.len());
    let log_density = |t: &[f64]| posterior.log_density(t);
    let mut theta = start.to_vec();
    let mut logp = log_density(&theta);
    let mut best = (theta.clone(), logp);
    for _ in 0..search.sweeps {
        if stop() {
            return Err(Interrupted);
        }
        logp = slice::sweep(
            &mut theta,
            logp,
            &log_density,
            &settings.widths,
            settings.max_steps,
            &mut rng,
        );
        if logp > best.1 {
            best = (theta.clone(), logp);
        }
    }
    let (lo, hi) = posterior.bounds(start.len() - 1);
    // Once stopped, every point is worthless: the search ends in a few cheap rounds.
    let mut batch = |points: &[Vec<f64>]| -> Vec<f64> {
        if stop() {
            return vec![f64::NEG_INFINITY; points.len()];
        }
        points
            .par_iter()
            .map(|t| posterior.log_density(t))
            .collect()
    };
    // Shift: the log posterior has ridges off the axes (length-scales and signal variance
    // growing together), along which a plain compass search only halves its step.
    let compass = CompassSettings {
        initial_step: search.initial_step,
        min_step: MAP_MIN_STEP,
        max_rounds: 200,
        non_concave: NonConcaveModel::Shift,
    };
    let refined = compass_search(&mut batch, &|_| false, vec![best], &lo, &hi, &compass);
    if stop() {
        return Err(Interrupted);
    }
    Ok(refined.into_iter().next().expect("one start").0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::design::latin_hypercube;
    use crate::math::maximise::to_matrix;

    fn data(n: usize) -> (faer::Mat<f64>, Vec<f64>) {
        let pts = latin_hypercube(n, 2, &mut seeded_rng(&[77]));
        let y: Vec<f64> = pts
            .iter()
            .map(|p| (5.0 * p[0]).sin() + 0.5 * (3.0 * p[1]).cos())
            .collect();
        (to_matrix(&pts, 2), y)
    }

    /// `sweeps` sweeps of a chain at each of `thetas`, its stream read from the start.
    fn sweep_all(posterior: &Posterior<'_>, thetas: &mut [Vec<f64>], sweeps: usize, seed: u64) {
        let mut chains: Vec<Chain> = thetas
            .iter()
            .map(|t| Chain::new(t.clone(), sweeps))
            .collect();
        advance_chains(
            posterior,
            &mut chains,
            &SliceSettings::uniform(3),
            seed,
            &never,
            |_| (),
        )
        .unwrap();
        for (theta, chain) in thetas.iter_mut().zip(chains) {
            *theta = chain.theta;
        }
    }

    /// Fitted widths are the chains' spread times [`SLICE_WIDTHS_PER_SD`], at most each
    /// coordinate's range; a coordinate the chains have not spread over, and too few chains,
    /// keep the default.
    #[test]
    fn fitted_widths_follow_the_chains_spread_within_limits() {
        // Coordinate 0 spreads with sd 0.1, coordinate 1 not at all, coordinate 2 over far
        // more than its range.
        let thetas: Vec<Vec<f64>> = [-1.0, 1.0, -1.0, 1.0]
            .iter()
            .map(|s| vec![0.5 + 0.1 * s, 0.2, 40.0 * s])
            .collect();
        let (lo, hi) = ([-5.0, -5.0, -6.0], [3.0, 3.0, 6.0]);
        let w = SliceSettings::fitted(&thetas, &lo, &hi).widths;
        assert!((w[0] - SLICE_WIDTHS_PER_SD * 0.1).abs() < 1e-12, "{w:?}");
        assert_eq!(w[1], DEFAULT_SLICE_WIDTH);
        assert_eq!(w[2], 12.0);
        let one = SliceSettings::fitted(&thetas[..1], &lo, &hi).widths;
        assert_eq!(one, vec![DEFAULT_SLICE_WIDTH; 3], "one chain has no spread");
    }

    /// Stopped after every few of its checks (a different number each time, the chains run
    /// on rayon's threads) and advanced again until it finishes, an advance ends on the bits of
    /// one never stopped; every stop keeps the sweeps done, and a stop at the first check of
    /// every chain changes nothing.
    #[test]
    fn a_stopped_advance_resumes_to_the_bits_of_an_unstopped_one() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let (x, y) = data(25);
        let diffs = PairwiseDifferences::new(x.as_ref());
        let posterior = posterior(&diffs, &y);
        let fresh = || vec![Chain::new(posterior.prior.centre(2), 12); 4];
        let fit = |t: &[f64]| posterior.log_density(t);
        let mut unstopped = fresh();
        let expected = advance_chains(
            &posterior,
            &mut unstopped,
            &SliceSettings::uniform(3),
            3,
            &never,
            fit,
        )
        .unwrap();

        let mut chains = fresh();
        let always = || true;
        assert_eq!(
            advance_chains(
                &posterior,
                &mut chains,
                &SliceSettings::uniform(3),
                3,
                &always,
                fit
            ),
            Err(Interrupted)
        );
        assert_eq!(chains, fresh());

        let mut stops = 0;
        let result = loop {
            let checks = AtomicUsize::new(0);
            let allowed = 1 + (stops * 5) % 7;
            let stop = || checks.fetch_add(1, Ordering::Relaxed) >= allowed;
            let owed: usize = chains.iter().map(|c| c.sweeps_left).sum();
            let result = advance_chains(
                &posterior,
                &mut chains,
                &SliceSettings::uniform(3),
                3,
                &stop,
                fit,
            );
            let done = owed - chains.iter().map(|c| c.sweeps_left).sum::<usize>();
            assert!(
                done >= allowed.min(owed),
                "{done} sweeps done of {allowed} allowed"
            );
            match result {
                Ok(values) => break values,
                Err(Interrupted) => stops += 1,
            }
        };
        assert!(stops >= 5, "stopped only {stops} times");
        assert_eq!(chains, unstopped);
        let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&result), bits(&expected));
        for (c, u) in chains.iter().zip(&unstopped) {
            assert_eq!(bits(&c.theta), bits(&u.theta));
        }
    }

    fn moments(samples: &[Vec<f64>]) -> Vec<(f64, f64)> {
        let n = samples.len() as f64;
        (0..samples[0].len())
            .map(|k| {
                let m = samples.iter().map(|s| s[k]).sum::<f64>() / n;
                let v = samples.iter().map(|s| (s[k] - m).powi(2)).sum::<f64>() / n;
                (m, v.sqrt())
            })
            .collect()
    }

    /// The posterior of standardised outputs `y` with the tests' noise variance (1e-4) and
    /// the default prior.
    fn posterior<'a>(diffs: &'a PairwiseDifferences, y: &'a [f64]) -> Posterior<'a> {
        Posterior {
            diffs,
            y,
            noise_variance: 1e-4,
            prior: Prior::default(),
        }
    }

    /// `raw` standardised to mean 0 and standard deviation 1, and that standard deviation.
    fn standardised(raw: &[f64]) -> (Vec<f64>, f64) {
        let n = raw.len() as f64;
        let mean = raw.iter().sum::<f64>() / n;
        let sd = (raw.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        (raw.iter().map(|v| (v - mean) / sd).collect(), sd)
    }

    /// The MAP estimate is at least as probable as 99 % of the posterior's own samples.
    #[test]
    fn the_map_estimate_is_a_mode() {
        let (x, y) = data(25);
        let diffs = PairwiseDifferences::new(x.as_ref());
        let posterior = posterior(&diffs, &y);
        let start = posterior.prior.centre(2);
        let map = maximum_a_posteriori(&posterior, &start, MapSearch::COLD, 5, &never).unwrap();
        let map_logp = posterior.log_density(&map);
        let mut chains = vec![start; 10];
        sweep_all(&posterior, &mut chains, 50, 6);
        let mut logps = Vec::new();
        for s in 0..50 {
            sweep_all(&posterior, &mut chains, 1, 60 + s);
            logps.extend(chains.iter().map(|t| posterior.log_density(t)));
        }
        logps.sort_by(f64::total_cmp);
        let q99 = logps[logps.len() * 99 / 100];
        assert!(
            map_logp >= q99,
            "MAP log density {map_logp} below the samples' 99th percentile {q99}"
        );
        assert!(map_logp > posterior.log_density(&posterior.prior.centre(2)));
    }

    /// The mode of `posterior`'s data without its last point (a cold search from the prior's
    /// centre, the engine's first fit) and the warm search from it on all the data (the
    /// engine's next), as (old mode, warm result). `x` holds the data's points.
    fn warm_search(x: faer::MatRef<'_, f64>, posterior: &Posterior<'_>) -> (Vec<f64>, Vec<f64>) {
        let n = x.nrows();
        let fewer = PairwiseDifferences::new(x.subrows(0, n - 1));
        let previous = Posterior {
            diffs: &fewer,
            y: &posterior.y[..n - 1],
            ..*posterior
        };
        let start = previous.prior.centre(x.ncols());
        let old_mode = maximum_a_posteriori(&previous, &start, MapSearch::COLD, 5, &never).unwrap();
        let warm = maximum_a_posteriori(posterior, &old_mode, MapSearch::WARM, 6, &never).unwrap();
        (old_mode, warm)
    }

    /// A warm MAP search (from the mode of the data without its last point) ends within a
    /// thousandth of a nat of where a compass search with a hundredfold finer step ends.
    #[test]
    fn a_warm_map_is_refined_to_a_thousandth_of_a_nat() {
        let (x, y) = data(41);
        let diffs = PairwiseDifferences::new(x.as_ref());
        let posterior = posterior(&diffs, &y);
        let (old_mode, warm) = warm_search(x.as_ref(), &posterior);
        let warm_logp = posterior.log_density(&warm);
        let (lo, hi) = posterior.bounds(2);
        let mut batch = |points: &[Vec<f64>]| -> Vec<f64> {
            points.iter().map(|t| posterior.log_density(t)).collect()
        };
        let finer = CompassSettings {
            initial_step: MAP_MIN_STEP,
            min_step: MAP_MIN_STEP / 100.0,
            max_rounds: 1000,
            non_concave: NonConcaveModel::Shift,
        };
        let fine = compass_search(
            &mut batch,
            &|_| false,
            vec![(warm.clone(), warm_logp)],
            &lo,
            &hi,
            &finer,
        );
        let gain = fine[0].1 - warm_logp;
        assert!((0.0..1e-3).contains(&gain), "a finer search gains {gain}");
        assert_ne!(warm, old_mode, "the mode moved with the new point");
    }

    /// On nearly noise-free data the log posterior has a ridge off the axes (length-scales and
    /// signal variance growing together), which no single-axis move climbs. A warm search from
    /// the mode of the data without its last point (the engine benchmark's data: Hartmann-3,
    /// 160 points, standardised, the default observation noise) gains at least half of what a
    /// long search (300 slice sweeps from the warm result, then the compass from half of each
    /// coordinate's range) reaches. (The long search finds nothing higher here; with the MAP's
    /// compass skipping non-concave models the test fails: 0.96 of 4.66 nats.)
    #[test]
    fn a_warm_map_search_climbs_the_ridge_of_nearly_noise_free_data() {
        let n = 160;
        let pts = latin_hypercube(n, 3, &mut seeded_rng(&[2024]));
        let raw: Vec<f64> = pts
            .iter()
            .map(|p| crate::bench::functions::hartmann3(p))
            .collect();
        let (y, sd) = standardised(&raw);
        let x = to_matrix(&pts, 3);
        let diffs = PairwiseDifferences::new(x.as_ref());
        let posterior = Posterior {
            diffs: &diffs,
            y: &y,
            noise_variance: (1e-4 / sd).powi(2),
            prior: Prior::default(),
        };
        let (old_mode, warm) = warm_search(x.as_ref(), &posterior);
        let long = MapSearch {
            sweeps: 300,
            initial_step: 0.5,
        };
        let deep = maximum_a_posteriori(&posterior, &warm, long, 7, &never).unwrap();
        let from = posterior.log_density(&old_mode);
        let gained = posterior.log_density(&warm) - from;
        let possible = posterior.log_density(&deep) - from;
        assert!(
            gained >= 0.5 * possible,
            "the warm search gains {gained:.4} of the long search's {possible:.4}"
        );
    }

    /// A warm search follows a mode that jumps: one new observation 3 standard deviations off
    /// its near neighbour (0.02 away) moves the smooth data's mode (log length-scales about 0.5
    /// and 1.3) about 5 log units shorter along the first axis. Without a slice sweep, from the
    /// old mode, the warm search ends within 0.05 nats of a cold search from the prior's
    /// centre, on three data sets.
    #[test]
    fn a_warm_map_search_follows_a_mode_that_jumps() {
        for seed in 0..3 {
            let n = 30;
            let mut pts = latin_hypercube(n, 2, &mut seeded_rng(&[300 + seed]));
            let mut raw: Vec<f64> = pts
                .iter()
                .map(|p| (3.0 * p[0]).sin() + 0.5 * (2.0 * p[1]).cos())
                .collect();
            pts.push(vec![pts[0][0] + 0.02, pts[0][1] + 0.01]);
            raw.push(raw[0] + 3.0);
            let (y, _) = standardised(&raw);
            let x = to_matrix(&pts, 2);
            let diffs = PairwiseDifferences::new(x.as_ref());
            let posterior = posterior(&diffs, &y);
            let (old_mode, warm) = warm_search(x.as_ref(), &posterior);
            let centre = posterior.prior.centre(2);
            let cold =
                maximum_a_posteriori(&posterior, &centre, MapSearch::COLD, 7, &never).unwrap();
            let jump = (0..2)
                .map(|k| (warm[k] - old_mode[k]).abs())
                .fold(0.0, f64::max);
            assert!(
                jump > 3.0,
                "seed {seed}: the mode moved only {jump} log units"
            );
            let (warm_logp, cold_logp) =
                (posterior.log_density(&warm), posterior.log_density(&cold));
            assert!(
                warm_logp >= cold_logp - 0.05,
                "seed {seed}: warm {warm_logp} against cold {cold_logp}"
            );
        }
    }

    /// The engine's update rule (burn in on early data, then one sweep per new observation)
    /// leaves the chains distributed like a long fresh run on the final data.
    #[test]
    fn warm_started_chains_agree_with_a_long_fresh_chain() {
        let (x, y) = data(25);
        let noise = 1e-4;
        let prior = Prior::default();
        let full = PairwiseDifferences::new(x.as_ref());
        let posterior = Posterior {
            diffs: &full,
            y: &y,
            noise_variance: noise,
            prior,
        };
        // Long fresh run: 10 chains x 400 sweeps, the first 100 of each discarded.
        let mut long = Vec::new();
        let mut chains = vec![prior.centre(2); 10];
        sweep_all(&posterior, &mut chains, 100, 1);
        for s in 0..300 {
            sweep_all(&posterior, &mut chains, 1, 100 + s);
            long.extend(chains.iter().cloned());
        }

        // Warm start: 100 chains burnt in on the first 20 points, then one sweep per new point.
        let mut warm = vec![prior.centre(2); 100];
        for n in 20..=25 {
            let diffs = PairwiseDifferences::new(x.subrows(0, n));
            let p = Posterior {
                diffs: &diffs,
                y: &y[..n],
                noise_variance: noise,
                prior,
            };
            let sweeps = if n == 20 { 100 } else { 1 };
            sweep_all(&p, &mut warm, sweeps, n as u64);
        }

        // 100 nearly independent warm draws: the standard error of their mean is sd / 10, so a
        // margin of 4 standard errors; their spread within a factor 1.6 of the long run's.
        for (k, ((m_long, sd_long), (m_warm, sd_warm))) in
            moments(&long).into_iter().zip(moments(&warm)).enumerate()
        {
            assert!(
                (m_warm - m_long).abs() < 0.4 * sd_long,
                "theta[{k}]: warm mean {m_warm:.3} vs long {m_long:.3} (sd {sd_long:.3})"
            );
            eprintln!(
                "theta[{k}]: long {m_long:.3} +- {sd_long:.3}, warm {m_warm:.3} +- {sd_warm:.3}"
            );
            let ratio = sd_warm / sd_long;
            assert!(
                (1.0 / 1.6..1.6).contains(&ratio),
                "theta[{k}]: sd warm {sd_warm:.3} vs long {sd_long:.3}"
            );
        }
    }
}
