//! Sharing expected-improvement evaluations between the sigma points of many candidates.
//!
//! On a lattice whose spacing along axis i equals the sigma-point offset h_i = sqrt(d + k) sd_i,
//! every sigma point of a node is itself a node (its axis neighbour). EI evaluated once on the
//! lattice plus a one-node margin therefore gives UEI at every interior node: about one EI
//! evaluation per UEI value instead of 2d + 1 (paper eq. 7 is unchanged, only shared).
//!
//! Most nodes are nowhere near the maximum, and only the best few start the local stage. So
//! the lattice is first screened with upper bounds of EI, which cost single-precision
//! cross-kernel values and no forward substitution (see
//! [`Mixture::expected_improvement_bound`]); [`GlobalStage::settle`] then asks for exact values
//! only where a bound could reach a start, and the starts, their values and the suggestion are
//! the bits that exact values everywhere give.

use faer::Mat;
use rand::{Rng, RngExt};

use super::acquisition::SigmaPoints;
use super::maximise::GlobalStage;
use super::mixture::Mixture;

/// UEI on a fresh sigma lattice, screened: EI at the evaluation points is an upper bound until
/// [`Self::exact`] computes it.
pub struct ScreenedLattice<'a> {
    mixture: &'a Mixture,
    sigma: &'a SigmaPoints,
    incumbent: f64,
    lattice: SigmaLattice,
    points: Mat<f64>,
    ei: Vec<f64>,
    exact: Vec<bool>,
}

impl<'a> ScreenedLattice<'a> {
    /// The screened lattice for UEI over `incumbent`, if a lattice fits in `max_evaluations`
    /// EI evaluations.
    pub fn new<R: Rng>(
        mixture: &'a Mixture,
        sigma: &'a SigmaPoints,
        incumbent: f64,
        max_evaluations: usize,
        rng: &mut R,
    ) -> Option<Self> {
        let lattice = SigmaLattice::new(sigma, max_evaluations, rng)?;
        let points = lattice.evaluation_points(sigma);
        let ei = mixture.expected_improvement_bound(points.as_ref(), incumbent);
        let exact = vec![false; ei.len()];
        Some(Self {
            mixture,
            sigma,
            incumbent,
            lattice,
            points,
            ei,
            exact,
        })
    }

    /// The interior nodes with their UEI bounds (a node's value is exact once all the EI
    /// values it combines are). Node `i` of the lattice is point `i` of the stage.
    pub fn stage(&self) -> GlobalStage {
        self.lattice.unscented(self.sigma, &self.ei, &self.exact)
    }

    /// Exact UEI at the interior nodes `nodes` (indices into [`Self::stage`]), computing EI
    /// exactly at the evaluation points of their sigma points that still hold bounds.
    pub fn exact(&mut self, nodes: &[usize]) -> Vec<f64> {
        let strides = self.lattice.strides();
        let flats: Vec<usize> = nodes
            .iter()
            .map(|&i| self.lattice.flat(i, &strides))
            .collect();
        let mut needed: Vec<usize> = flats
            .iter()
            .flat_map(|&flat| SigmaLattice::stencil(flat, &strides))
            .filter(|&e| !self.exact[e])
            .collect();
        needed.sort_unstable();
        needed.dedup();
        if !needed.is_empty() {
            let rows = Mat::from_fn(needed.len(), self.points.ncols(), |r, k| {
                self.points[(needed[r], k)]
            });
            let ei = self
                .mixture
                .expected_improvement(rows.as_ref(), self.incumbent);
            for (e, v) in needed.into_iter().zip(ei) {
                self.ei[e] = v;
                self.exact[e] = true;
            }
        }
        let w = self.sigma.weights();
        flats
            .into_iter()
            .map(|flat| SigmaLattice::node_value(w, &strides, &self.ei, flat))
            .collect()
    }
}

/// A randomly shifted lattice covering [0, 1]^d with the sigma points' spacing.
#[derive(Debug, Clone)]
pub struct SigmaLattice {
    origin: Vec<f64>,
    steps: Vec<f64>,
    /// Interior nodes per axis (inside the unit cube).
    counts: Vec<usize>,
}

impl SigmaLattice {
    /// The lattice for these sigma points, or None when an axis has no input noise, when an
    /// axis's spacing is longer than the cube (its origin, drawn in [0, h), could then lie
    /// outside it, and one node per axis shares nothing), or when evaluating the lattice with
    /// its margin would take more than `max_evaluations` EIs.
    pub fn new<R: Rng>(sigma: &SigmaPoints, max_evaluations: usize, rng: &mut R) -> Option<Self> {
        let d = sigma.offsets()[0].len();
        let steps: Vec<f64> = (0..d).map(|i| sigma.offsets()[1 + i][i]).collect();
        if steps.iter().any(|h| h.is_nan() || *h <= 1e-9 || *h > 1.0) {
            return None;
        }
        let origin: Vec<f64> = steps.iter().map(|h| h * rng.random::<f64>()).collect();
        let counts: Vec<usize> = origin
            .iter()
            .zip(&steps)
            .map(|(o, h)| ((1.0 - o) / h).floor() as usize + 1)
            .collect();
        let total = counts
            .iter()
            .try_fold(1usize, |acc, c| acc.checked_mul(c + 2))?;
        (total <= max_evaluations).then_some(Self {
            origin,
            steps,
            counts,
        })
    }

    /// Number of interior nodes.
    pub fn len(&self) -> usize {
        self.counts.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn extended(&self) -> Vec<usize> {
        self.counts.iter().map(|c| c + 2).collect()
    }

    /// Coordinate `axis` of the extended lattice's node with flat index `flat` (one margin
    /// layer each side; axis 0 varies fastest).
    fn coordinate(&self, flat: usize, axis: usize, strides: &[usize], extended: &[usize]) -> f64 {
        let m = (flat / strides[axis]) % extended[axis];
        self.origin[axis] + (m as f64 - 1.0) * self.steps[axis]
    }

    /// The flat index steps of the extended lattice's axes.
    fn strides(&self) -> Vec<usize> {
        let extended = self.extended();
        (0..extended.len())
            .map(|i| extended[..i].iter().product())
            .collect()
    }

    /// The flat index (in the extended lattice) of interior node `inner`.
    fn flat(&self, mut inner: usize, strides: &[usize]) -> usize {
        let mut flat = 0;
        for (count, stride) in self.counts.iter().zip(strides) {
            flat += (inner % count + 1) * stride;
            inner /= count;
        }
        flat
    }

    /// The flat indices of a node's sigma points: itself, then +stride_i, -stride_i per axis.
    fn stencil(flat: usize, strides: &[usize]) -> impl Iterator<Item = usize> + '_ {
        std::iter::once(flat).chain(strides.iter().flat_map(move |s| [flat + s, flat - s]))
    }

    /// UEI at the node with flat index `flat`, from EI at the evaluation points: w_0 EI(x) plus,
    /// axis by axis, w_(+i) EI(x + h_i e_i) + w_(-i) EI(x - h_i e_i).
    fn node_value(w: &[f64], strides: &[usize], ei: &[f64], flat: usize) -> f64 {
        let d = strides.len();
        let mut u = w[0] * ei[flat];
        for (i, stride) in strides.iter().enumerate() {
            u += w[1 + i] * ei[flat + stride] + w[1 + d + i] * ei[flat - stride];
        }
        u
    }

    /// The points at which EI is needed, as rows: the interior nodes and their margin. The
    /// margin lies outside the unit cube (and only its nodes do); for clipped sigma points a
    /// margin node stands for the sigma point it is, clamped onto the face it crossed.
    pub fn evaluation_points(&self, sigma: &SigmaPoints) -> Mat<f64> {
        let extended = self.extended();
        let strides = self.strides();
        let total: usize = extended.iter().product();
        Mat::from_fn(total, self.counts.len(), |flat, axis| {
            sigma.place(self.coordinate(flat, axis, &strides, &extended))
        })
    }

    /// The interior nodes with their UEI, given EI at [`Self::evaluation_points`] (where
    /// `exact` does not hold, an upper bound of EI, and the node's value then a bound).
    pub fn unscented(&self, sigma: &SigmaPoints, ei: &[f64], exact: &[bool]) -> GlobalStage {
        let d = self.counts.len();
        let extended = self.extended();
        let strides = self.strides();
        let w = sigma.weights();
        let mut coords = Vec::with_capacity(self.len() * d);
        let mut values = Vec::with_capacity(self.len());
        let mut exact_values = Vec::with_capacity(self.len());
        for inner in 0..self.len() {
            let flat = self.flat(inner, &strides);
            coords.extend((0..d).map(|axis| self.coordinate(flat, axis, &strides, &extended)));
            values.push(Self::node_value(w, &strides, ei, flat));
            exact_values.push(Self::stencil(flat, &strides).all(|e| exact[e]));
        }
        GlobalStage::from_bounds(d, coords, values, exact_values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::seeded_rng;

    /// Every node lies in the unit cube, whatever the origin drawn, up to a spacing of the whole
    /// cube; a longer spacing (input noise a large share of the range, or a large k) gives no
    /// lattice, since its one node per axis could lie outside.
    #[test]
    fn nodes_lie_in_the_cube_and_spacings_longer_than_it_give_no_lattice() {
        let cases = [
            (0.03, 1.0),
            (0.2, 1.0),
            (0.5, 1.0),
            (0.577, 1.0),
            (0.5, 3.0),
            (0.0905, 120.0),
            (0.091, 120.0),
        ];
        for (sd, k) in cases {
            let sigma = SigmaPoints::new(&[sd, sd], k);
            let h = sigma.offsets()[1][0];
            for seed in 0..20 {
                let lattice = SigmaLattice::new(&sigma, usize::MAX, &mut seeded_rng(&[seed]));
                if h > 1.0 {
                    assert!(lattice.is_none(), "spacing {h}");
                    continue;
                }
                let lattice = lattice.expect("a lattice");
                let evaluations = lattice.evaluation_points(&sigma).nrows();
                let stage =
                    lattice.unscented(&sigma, &vec![0.0; evaluations], &vec![true; evaluations]);
                assert!(!stage.is_empty());
                for i in 0..stage.len() {
                    assert!(
                        stage.point(i).iter().all(|c| (0.0..=1.0).contains(c)),
                        "spacing {h}, seed {seed}: {:?}",
                        stage.point(i)
                    );
                }
            }
        }
        let long = SigmaPoints::new(&[0.3, 0.01], 100.0);
        assert!(SigmaLattice::new(&long, usize::MAX, &mut seeded_rng(&[1])).is_none());
    }

    /// Lattice UEI equals the sigma-point average computed point by point, for unclipped and
    /// clipped sigma points.
    #[test]
    fn lattice_uei_equals_direct_uei() {
        for clipped in [false, true] {
            let sigma = SigmaPoints::new(&[0.05, 0.08], 1.0);
            lattice_matches_direct(if clipped { sigma.clipped() } else { sigma });
        }
    }

    fn lattice_matches_direct(sigma: SigmaPoints) {
        let lattice = SigmaLattice::new(&sigma, 10_000, &mut seeded_rng(&[1])).unwrap();
        let f = |x: &[f64]| (3.0 * x[0]).sin() + x[1] * x[1] - 0.3 * x[0] * x[1];
        let points = lattice.evaluation_points(&sigma);
        let ei: Vec<f64> = (0..points.nrows())
            .map(|i| f(&[points[(i, 0)], points[(i, 1)]]))
            .collect();
        let stage = lattice.unscented(&sigma, &ei, &vec![true; ei.len()]);
        assert_eq!(stage.len(), lattice.len());
        let nodes: Vec<&[f64]> = (0..stage.len()).map(|i| stage.point(i)).collect();
        assert!(
            nodes
                .iter()
                .copied()
                .flatten()
                .all(|c| (0.0..=1.0).contains(c))
        );
        for (node, v) in nodes.iter().zip(stage.values()) {
            let direct: f64 = sigma
                .offsets()
                .iter()
                .zip(sigma.weights())
                .map(|(o, w)| w * f(&[sigma.place(node[0] + o[0]), sigma.place(node[1] + o[1])]))
                .sum();
            assert!((direct - v).abs() < 1e-12, "{direct} vs {v}");
        }
        // The nodes cover the cube: every point has a node within one step on every axis.
        let mut rng = seeded_rng(&[3]);
        for _ in 0..200 {
            let x = [rng.random::<f64>(), rng.random::<f64>()];
            assert!(nodes.iter().any(|n| {
                (n[0] - x[0]).abs() <= lattice.steps[0] && (n[1] - x[1]).abs() <= lattice.steps[1]
            }));
        }
    }

    #[test]
    fn no_lattice_without_noise_or_beyond_the_budget() {
        let mut rng = seeded_rng(&[2]);
        assert!(
            SigmaLattice::new(&SigmaPoints::new(&[0.03, 0.0], 1.0), 1 << 20, &mut rng).is_none()
        );
        assert!(SigmaLattice::new(&SigmaPoints::new(&[0.001; 3], 1.0), 10_000, &mut rng).is_none());
    }
}
