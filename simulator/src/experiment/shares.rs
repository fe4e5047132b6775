//! How a run spent the trials after its initial design: how many sat on the search box's
//! boundary, repeated an earlier point exactly, came within [`NEAR`] of one, or were the
//! stagnation guard's random jumps. A trial that teaches the model nothing is a wasted
//! minute of a real arm; these shares keep that visible.

use serde::Serialize;
use ubo_client::wire::TrialOrigin;

/// "Near repeat": within this unit-cube distance of an earlier trial of the run.
pub const NEAR: f64 = 0.01;

/// A coordinate within this of 0 or 1 is on the boundary.
const ON_BOUNDARY: f64 = 1e-9;

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Counts over the trials after the initial design (acquisition and random origins).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TrialShares {
    pub model_based: usize,
    pub boundary: usize,
    pub exact_repeats: usize,
    pub near_repeats: usize,
    pub random_jumps: usize,
}

impl TrialShares {
    /// The counts of one run, from its trials in order (unit-cube points and origins).
    pub fn of(trials: &[(Vec<f64>, TrialOrigin)]) -> Self {
        let mut s = Self::default();
        for (i, (x, origin)) in trials.iter().enumerate() {
            if !matches!(origin, TrialOrigin::Acquisition | TrialOrigin::Random) {
                continue;
            }
            let earlier = &trials[..i];
            s.model_based += 1;
            s.boundary += usize::from(
                x.iter()
                    .any(|c| *c <= ON_BOUNDARY || *c >= 1.0 - ON_BOUNDARY),
            );
            s.exact_repeats += usize::from(earlier.iter().any(|(p, _)| p == x));
            s.near_repeats += usize::from(earlier.iter().any(|(p, _)| distance(p, x) < NEAR));
            s.random_jumps += usize::from(*origin == TrialOrigin::Random);
        }
        s
    }

    /// The sum of two counts.
    pub fn plus(self, o: Self) -> Self {
        Self {
            model_based: self.model_based + o.model_based,
            boundary: self.boundary + o.boundary,
            exact_repeats: self.exact_repeats + o.exact_repeats,
            near_repeats: self.near_repeats + o.near_repeats,
            random_jumps: self.random_jumps + o.random_jumps,
        }
    }

    /// `count` as a share of the model-based trials (0 when there are none).
    pub fn share(&self, count: usize) -> f64 {
        if self.model_based == 0 {
            0.0
        } else {
            count as f64 / self.model_based as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_follow_the_definitions() {
        let a = |x: &[f64], o| (x.to_vec(), o);
        let trials = vec![
            a(&[0.5, 0.5], TrialOrigin::InitialDesign),
            a(&[0.0, 0.3], TrialOrigin::InitialDesign),
            a(&[0.5, 0.505], TrialOrigin::Acquisition), // near the first
            a(&[0.0, 0.3], TrialOrigin::Acquisition),   // exact repeat, boundary
            a(&[0.9, 1.0], TrialOrigin::Acquisition),   // boundary
            a(&[0.2, 0.7], TrialOrigin::Random),        // a jump
        ];
        let s = TrialShares::of(&trials);
        assert_eq!(
            s,
            TrialShares {
                model_based: 4,
                boundary: 2,
                exact_repeats: 1,
                near_repeats: 2,
                random_jumps: 1,
            }
        );
        assert_eq!(s.share(s.boundary), 0.5);
        assert_eq!(s.plus(s).model_based, 8);
    }
}
