//! The best safe grasp of each object, to say how close a method came: the robust maximum of
//! the true quality under the input noise, max_x E[q(x + eps)], eps ~ N(0, 0.03^2 I) in the
//! unit cube (a collision counts as quality 0, as in the runs' Monte Carlo estimates).
//!
//! Method (seeded, so a rerun gives the same numbers): a regular grid of `grid` points per axis
//! over the search box (faces included); the `shortlist` grid points of highest nominal quality
//! are each re-evaluated by `samples` Monte Carlo samples, seeded by the point; the best of
//! those means is the robust maximum. A maximum over many noisy means is biased upwards, so the
//! `finalists` best of them are evaluated once more on ten times as many fresh samples, and the
//! best of those (`refined`, nearly unbiased) is reported beside it. The grid's nominal best
//! under the same noise shows what a method that ignores the noise would get.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::optimize::{mc_seed, monte_carlo_samples, true_quality};
use crate::{Measure, ObjectKind, Offset, Simulator};

/// The effort of one robust-maximum search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Effort {
    pub grid: usize,
    pub shortlist: usize,
    pub samples: usize,
    pub finalists: usize,
}

impl Effort {
    /// The experiment's: a 24^d grid, the best 300 points, 48 samples each.
    pub const FULL: Effort = Effort {
        grid: 24,
        shortlist: 300,
        samples: 48,
        finalists: 10,
    };
    /// A quick look (the `--quick` experiment): 8^d, 20 points, 16 samples.
    pub const QUICK: Effort = Effort {
        grid: 8,
        shortlist: 20,
        samples: 16,
        finalists: 2,
    };
}

/// The robust maximum of one object in 2-D (the object's plane) or 3-D.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustMaximum {
    pub object: ObjectKind,
    pub dims: u8,
    pub measure: Measure,
    pub effort: Effort,
    /// The best Monte Carlo mean of the shortlist.
    pub expected_quality: f64,
    /// Where it is (mm).
    pub offset: Offset,
    /// The best of the finalists on ten times as many fresh samples, and where it is (mm).
    pub refined: f64,
    pub refined_offset: Offset,
    /// The grid's best nominal quality, and its Monte Carlo mean.
    pub nominal_best: f64,
    pub nominal_best_expected: f64,
}

/// Seed tags of the grid trials, the shortlist's samples and the check.
const SEED_GRID: u64 = 0x6772_6964;
const SEED_SHORTLIST: u64 = 0x7368_6f72;
const SEED_CHECK: u64 = 0x6368_6563;

/// The robust maximum of the simulator's object and measure over its `dims`-D search box, on
/// its hand-closing and quality settings (the experiment's are the defaults; its quality noise
/// plays no part: the true quality is evaluated).
pub fn robust_maximum(sim: &Simulator, dims: u8, effort: Effort) -> RobustMaximum {
    let (object, measure) = (sim.object.kind, sim.config.measure);
    let d = usize::from(dims);
    let n = effort.grid;
    let axis = |i: usize| i as f64 / (n - 1) as f64;
    let grid: Vec<Vec<f64>> = (0..n.pow(dims.into()))
        .map(|mut i| {
            (0..d)
                .map(|_| {
                    let c = axis(i % n);
                    i /= n;
                    c
                })
                .collect()
        })
        .collect();
    let nominal: Vec<f64> = grid
        .par_iter()
        .map(|u| true_quality(sim, u, mc_seed(SEED_GRID, u)))
        .collect();
    let mut order: Vec<usize> = (0..grid.len()).collect();
    order.sort_by(|&a, &b| nominal[b].total_cmp(&nominal[a]).then(a.cmp(&b)));
    let shortlist: Vec<(usize, f64)> = order
        .iter()
        .take(effort.shortlist)
        .map(|&i| {
            let u = &grid[i];
            (
                i,
                monte_carlo_samples(sim, u, mc_seed(SEED_SHORTLIST, u), effort.samples).mean,
            )
        })
        .collect();
    let nominal_best_expected = shortlist[0].1;
    let mut ranked = shortlist;
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let (best, expected_quality) = ranked[0];
    let (refined_at, refined) = ranked
        .iter()
        .take(effort.finalists.max(1))
        .map(|&(i, _)| {
            let u = &grid[i];
            let samples = 10 * effort.samples;
            (
                i,
                monte_carlo_samples(sim, u, mc_seed(SEED_CHECK, u), samples).mean,
            )
        })
        .fold(
            (best, f64::NEG_INFINITY),
            |b, (i, m)| if m > b.1 { (i, m) } else { b },
        );
    RobustMaximum {
        object,
        dims,
        measure,
        effort,
        expected_quality,
        offset: sim.offset_from_unit(&grid[best]),
        refined,
        refined_offset: sim.offset_from_unit(&grid[refined_at]),
        nominal_best: nominal[order[0]],
        nominal_best_expected,
    }
}
