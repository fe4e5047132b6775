//! Univariate slice sampling applied coordinate by coordinate (Neal 2003, "Slice sampling",
//! sec. 4: stepping out, then shrinkage).

use rand::seq::SliceRandom;
use rand::{Rng, RngExt};

/// One sweep: every coordinate of `x`, in random order, is resampled from its full conditional.
///
/// `log_density` is the unnormalised log density (minus infinity outside its support);
/// `current` is its value at `x` on entry. `widths` are the initial bracket widths per
/// coordinate and `max_steps` bounds the stepping out. Returns the log density at the new `x`.
/// The bracket's two sides step out independently, so they run in parallel (`rayon::join`):
/// a lone chain, as in a MAP search, then uses two threads; the draws are the same.
pub fn sweep<R: Rng>(
    x: &mut [f64],
    current: f64,
    log_density: &(impl Fn(&[f64]) -> f64 + Sync),
    widths: &[f64],
    max_steps: usize,
    rng: &mut R,
) -> f64 {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.shuffle(rng);
    let mut logp = current;
    for i in order {
        logp = update_coordinate(x, i, logp, log_density, widths[i], max_steps, rng);
    }
    logp
}

fn update_coordinate<R: Rng>(
    x: &mut [f64],
    i: usize,
    logp: f64,
    log_density: &(impl Fn(&[f64]) -> f64 + Sync),
    width: f64,
    max_steps: usize,
    rng: &mut R,
) -> f64 {
    let x0 = x[i];
    // The slice: { x : log p(x) > level }, level = log p(x0) - Exp(1).
    let level = logp + rng.random::<f64>().ln();
    let at = |x: &mut [f64], v: f64| {
        x[i] = v;
        log_density(x)
    };

    // Stepping out with a randomly placed bracket of the given width: each side moves out by
    // whole widths while it is inside the slice, within its share of `max_steps`.
    let lo = x0 - width * rng.random::<f64>();
    let hi = lo + width;
    let left_steps = (max_steps as f64 * rng.random::<f64>()) as usize;
    let right_steps = max_steps.saturating_sub(1 + left_steps);
    let step_out = |mut end: f64, steps: usize, direction: f64| {
        let mut x = x.to_vec();
        for _ in 0..steps {
            if at(&mut x, end) <= level {
                break;
            }
            end += direction * width;
        }
        end
    };
    let (mut lo, mut hi) = rayon::join(
        || step_out(lo, left_steps, -1.0),
        || step_out(hi, right_steps, 1.0),
    );

    // Shrinkage: draw uniformly in the bracket, pulling the side beyond the draw inwards.
    loop {
        let v = lo + (hi - lo) * rng.random::<f64>();
        let lp = at(x, v);
        if lp > level {
            return lp;
        }
        if v < x0 {
            lo = v;
        } else {
            hi = v;
        }
        if hi - lo < 1e-12 * width {
            // Numerically collapsed onto x0: keep it.
            x[i] = x0;
            return logp;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    fn moments(samples: &[Vec<f64>], k: usize) -> (f64, f64) {
        let n = samples.len() as f64;
        let mean = samples.iter().map(|s| s[k]).sum::<f64>() / n;
        let var = samples.iter().map(|s| (s[k] - mean).powi(2)).sum::<f64>() / n;
        (mean, var)
    }

    fn run(
        start: Vec<f64>,
        logp: &(impl Fn(&[f64]) -> f64 + Sync),
        n: usize,
        seed: u64,
    ) -> Vec<Vec<f64>> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut x = start;
        let mut lp = logp(&x);
        let widths = vec![2.0; x.len()];
        let mut out = Vec::with_capacity(n);
        for s in 0..n + 500 {
            lp = sweep(&mut x, lp, logp, &widths, 50, &mut rng);
            if s >= 500 {
                out.push(x.clone());
            }
        }
        out
    }

    #[test]
    fn reproduces_a_gaussian_in_one_dimension() {
        // N(1.5, 0.7^2): with 20,000 nearly independent draws the standard error of the mean is
        // about 0.005 and that of the variance about 0.005; margins are several times that.
        let logp = |x: &[f64]| -0.5 * ((x[0] - 1.5) / 0.7).powi(2);
        let s = run(vec![-3.0], &logp, 20_000, 7);
        let (m, v) = moments(&s, 0);
        assert!((m - 1.5).abs() < 0.03, "mean {m}");
        assert!((v - 0.49).abs() < 0.03, "variance {v}");
    }

    #[test]
    fn reproduces_a_correlated_bounded_density_in_two_dimensions() {
        // A correlated Gaussian (rho = 0.8, sd 1 and 2) truncated to x0 > 0: the truncated
        // marginal of x0 is half-normal with mean sqrt(2/pi) and variance 1 - 2/pi.
        let rho: f64 = 0.8;
        let logp = |x: &[f64]| {
            if x[0] <= 0.0 {
                return f64::NEG_INFINITY;
            }
            let (a, b) = (x[0], x[1] / 2.0);
            -0.5 * (a * a - 2.0 * rho * a * b + b * b) / (1.0 - rho * rho)
        };
        let s = run(vec![0.5, 0.0], &logp, 40_000, 11);
        let (m0, v0) = moments(&s, 0);
        let (m1, v1) = moments(&s, 1);
        let half_mean = (2.0 / std::f64::consts::PI).sqrt();
        assert!((m0 - half_mean).abs() < 0.03, "mean0 {m0}");
        assert!(
            (v0 - (1.0 - 2.0 / std::f64::consts::PI)).abs() < 0.03,
            "var0 {v0}"
        );
        // x1 | x0 ~ N(2 rho x0, 4 (1 - rho^2)), so E x1 = 2 rho E x0 and
        // Var x1 = 4 (1 - rho^2) + 4 rho^2 Var x0.
        assert!((m1 - 2.0 * rho * half_mean).abs() < 0.06, "mean1 {m1}");
        let var1 = 4.0 * (1.0 - rho * rho) + 4.0 * rho * rho * (1.0 - 2.0 / std::f64::consts::PI);
        assert!((v1 - var1).abs() < 0.12, "var1 {v1} vs {var1}");
    }
}
