//! The Matérn 5/2 kernel with automatic relevance determination (one length-scale per input).
//!
//! k(x, x') = s2 (1 + r + r^2 / 3) exp(-r),  r = sqrt(5) || (x - x') / l ||
//! (Rasmussen & Williams eq. 4.17; the kernel of the paper, sec. 5).

use std::sync::atomic::{AtomicU64, Ordering};

use faer::{Mat, MatRef};

use super::simd::{Isa, multiversion};

/// Kernel hyperparameters: length-scales in unit-cube units and the signal variance.
#[derive(Debug, Clone, PartialEq)]
pub struct Matern52 {
    pub length_scales: Vec<f64>,
    pub signal_variance: f64,
}

impl Matern52 {
    /// The kernel as a function of the scaled distance r.
    #[inline]
    pub fn of_distance(&self, r: f64) -> f64 {
        self.signal_variance * (1.0 + r + r * r / 3.0) * (-r).exp()
    }

    /// k(a, b) for two points.
    pub fn value(&self, a: &[f64], b: &[f64]) -> f64 {
        let r2: f64 = a
            .iter()
            .zip(b)
            .zip(&self.length_scales)
            .map(|((x, y), l)| ((x - y) / l).powi(2))
            .sum();
        self.of_distance((5.0 * r2).sqrt())
    }

    /// The factors sqrt(5) / l_k that scale coordinates so that r is a plain Euclidean
    /// distance.
    pub fn scale_factors(&self) -> Vec<f64> {
        self.length_scales.iter().map(|l| 5f64.sqrt() / l).collect()
    }
}

/// Squared coordinate differences of every pair of a point set, kept per input dimension, so
/// that the Gram matrix for new length-scales costs d multiply-adds per pair (the slice sampler
/// evaluates hundreds of length-scale settings on the same points).
#[derive(Debug, Clone)]
pub struct PairwiseDifferences {
    n: usize,
    /// Unique to the point set it was made from (a clone keeps it: same points, same bits), so
    /// that a factorisation of its Gram matrix can be recognised (see `gp::Workspace`).
    id: u64,
    /// For dimension k, the strictly-lower triangle packed column by column:
    /// (x_i,k - x_j,k)^2 for j = 0, 1, ... and i = j + 1 .. n, so that each column of the
    /// Gram matrix's lower triangle is one contiguous run.
    per_dim: Vec<Vec<f64>>,
}

impl PairwiseDifferences {
    pub fn new(points: MatRef<'_, f64>) -> Self {
        let n = points.nrows();
        let per_dim = (0..points.ncols())
            .map(|k| {
                let mut v = Vec::with_capacity(n * (n.saturating_sub(1)) / 2);
                for j in 0..n {
                    for i in j + 1..n {
                        let t = points[(i, k)] - points[(j, k)];
                        v.push(t * t);
                    }
                }
                v
            })
            .collect();
        static NEXT_ID: AtomicU64 = AtomicU64::new(0);
        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        Self { n, id, per_dim }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    /// The point set's identity: two sets of differences with the same id hold the same bits.
    pub fn id(&self) -> u64 {
        self.id
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Writes the lower triangle of k(X, X) + diagonal * I into `gram` (n x n), column by
    /// column in place (see [`gram_column`]); the strictly upper triangle is not touched (the
    /// Cholesky factorisation reads the lower one only).
    pub fn gram_into(&self, kernel: &Matern52, diagonal: f64, gram: &mut Mat<f64>) {
        let n = self.n;
        assert_eq!((gram.nrows(), gram.ncols()), (n, n), "an n x n matrix");
        let isa = Isa::widest();
        let factors: Vec<f64> = kernel.length_scales.iter().map(|l| 5.0 / (l * l)).collect();
        let mut offset = 0;
        for j in 0..n {
            let column = gram.col_as_slice_mut(j);
            column[j] = kernel.signal_variance + diagonal;
            let below = &mut column[j + 1..];
            let len = below.len();
            gram_column_on(
                isa,
                below,
                &self.per_dim,
                offset,
                &factors,
                kernel.signal_variance,
            );
            offset += len;
        }
    }
}

/// One column of the Gram matrix below its diagonal, in place (whatever `out` held before):
/// from r^2 = 0, for each dimension k in turn r^2 += (x_i,k - x_j,k)^2 * 5 / l_k^2 (a
/// multiply, then an add: the bits of the scalar loop on every path), then the kernel profile
/// of r^2. `offset` is the column's start in the packed differences. The column (at most a few
/// kilobytes) stays in the L1 cache through all d + 1 passes.
#[inline(always)]
fn gram_column(
    out: &mut [f64],
    per_dim: &[Vec<f64>],
    offset: usize,
    factors: &[f64],
    signal_variance: f64,
) {
    out.fill(0.0);
    for (dim, factor) in per_dim.iter().zip(factors) {
        for (a, v) in out.iter_mut().zip(&dim[offset..]) {
            *a += v * factor;
        }
    }
    matern_profile(out, signal_variance);
}

multiversion! {
    /// [`gram_column`] on an instruction set.
    fn gram_column_on(
        out: &mut [f64],
        per_dim: &[Vec<f64>],
        offset: usize,
        factors: &[f64],
        signal_variance: f64,
    ) => gram_column;
}

/// s2 (1 + r + r^2 / 3) exp(-r) with r = sqrt(v), in place, in a loop the compiler vectorises
/// (see [`exp_nonpositive`]). Inlined into callers compiled for wider vector units (the Gram
/// column and the GP's block predictor).
#[inline(always)]
pub(crate) fn matern_profile(values: &mut [f64], signal_variance: f64) {
    for v in values.iter_mut() {
        let r = v.sqrt();
        let polynomial = (r * (1.0 / 3.0)).mul_add(r, 1.0 + r);
        *v = signal_variance * polynomial * exp_nonpositive(-r);
    }
}

/// The relative part of [`matern_profile_single`]'s error bound, constant and per unit of r.
/// The profile's relative error has two sources: single-precision rounding (a few units of
/// 2^-24 = 6e-8 in r^2, r, the polynomial and the exponential), and r's own rounding, which
/// d ln p / d ln r = -r^2 (1 + r) / (3 + 3 r + r^2), at most r in size, turns into up to
/// 1.5 r units in p: the bound is about 16 + 3 r units, at least twice the worst error
/// measured (`single_precision_profile_keeps_its_error_bound`).
pub(crate) const PROFILE_SINGLE_ERROR: (f32, f32) = (1e-6, 1.8e-7);

/// The absolute part of the bound, in units of the signal variance: beyond r = 80 (r^2 above
/// [`PROFILE_SINGLE_CUTOFF`]) the profile is returned as 0, where it is below 2214 e^-80 =
/// 4e-32 (so that single-precision subnormals never slow the loop down).
pub(crate) const PROFILE_SINGLE_FLOOR: f32 = 1e-31;

/// r^2 beyond which [`matern_profile_single`] returns 0.
const PROFILE_SINGLE_CUTOFF: f32 = 6_400.0;

/// The Matérn 5/2 profile without the signal variance, p = (1 + r + r^2 / 3) exp(-r) at
/// r = sqrt(r2), in single precision (twice the vector lanes, a correctly rounded square root
/// at a third of the double-precision one's cost, an exponential of degree 7), with a bound of
/// its error: |p - p_double| <= e = p (c0 + c1 r) + floor (see [`PROFILE_SINGLE_ERROR`]).
/// Returns (p, e). For bounds only (the screen of the global stage): exact values come from
/// [`matern_profile`]. Every instruction set gives the same bits (fused multiply-adds only).
#[inline(always)]
pub(crate) fn matern_profile_single(r2: f32) -> (f32, f32) {
    let r = r2.sqrt();
    let polynomial = (r * (1.0 / 3.0)).mul_add(r, 1.0 + r);
    let inside = r2 < PROFILE_SINGLE_CUTOFF;
    let p = if inside {
        polynomial * exp_nonpositive_single(-r)
    } else {
        0.0
    };
    let (base, per_r) = PROFILE_SINGLE_ERROR;
    (p, p.mul_add(per_r.mul_add(r, base), PROFILE_SINGLE_FLOOR))
}

/// The Taylor coefficients of exp, 1 / i! for i = 0..13 (each quotient correctly rounded).
const INVERSE_FACTORIALS: [f64; 14] = [
    1.0,
    1.0,
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// exp(x) for -80 <= x <= 0 in single precision, the scheme of [`exp_nonpositive`]: Cody-Waite
/// reduction by ln 2 (its high part has 9 bits, so k ln2_hi is exact), then the Taylor
/// polynomial of degree 7 (truncation below 1e-8 relative; [`INVERSE_FACTORIALS`] rounded to
/// single precision) by Estrin's scheme, times 2^k.
#[inline(always)]
fn exp_nonpositive_single(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer.
    const LN2_HI: f32 = 0.693_359_4; // 355 / 512
    const LN2_LO: f32 = -2.121_944_4e-4; // ln 2 - 355 / 512
    let x = if x > -80.0 { x } else { -80.0 };
    let t = x.mul_add(std::f32::consts::LOG2_E, MAGIC);
    let k = t - MAGIC;
    let r = (-k).mul_add(LN2_LO, (-k).mul_add(LN2_HI, x));
    let r2 = r * r;
    let c = |i: usize| INVERSE_FACTORIALS[i] as f32;
    let pair = |i: usize| r.mul_add(c(i + 1), c(i));
    let low = pair(2).mul_add(r2, pair(0));
    let high = pair(6).mul_add(r2, pair(4));
    let p = high.mul_add(r2 * r2, low);
    let exponent = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32) + 127;
    p * f32::from_bits((exponent as u32) << 23)
}

/// exp(x) for x <= 0 without a library call, so that loops over it vectorise: x = k ln 2 + r
/// with |r| <= ln 2 / 2 (Cody-Waite split of ln 2), exp(r) by its Taylor polynomial of degree 13
/// (truncation below 1e-17 relative), times 2^k built from the exponent bits. Arguments below
/// -700 give exp(-700) ~ 1e-304, which is zero for every use here. Fused multiply-adds round
/// exactly on every code path, so every path gives the same bits.
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // fdlibm's ln2_hi
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // fdlibm's ln2_lo
    let x = x.max(-700.0);
    let t = x.mul_add(std::f64::consts::LOG2_E, MAGIC);
    let k = t - MAGIC;
    let r = (-k).mul_add(LN2_LO, (-k).mul_add(LN2_HI, x));
    // The Taylor polynomial by Estrin's scheme: a dependency chain of depth 4 instead of
    // Horner's 13, so the vectorised loop is not latency-bound.
    const C: [f64; 14] = INVERSE_FACTORIALS;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let pair = |i: usize| r.mul_add(C[i + 1], C[i]);
    let low = pair(6)
        .mul_add(r2, pair(4))
        .mul_add(r4, pair(2).mul_add(r2, pair(0)));
    let high = pair(12).mul_add(r4, pair(10).mul_add(r2, pair(8)));
    let p = high.mul_add(r8, low);
    let exponent = (t.to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64) + 1023;
    p * f64::from_bits((exponent as u64) << 52)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kernel() -> Matern52 {
        Matern52 {
            length_scales: vec![0.3, 0.7],
            signal_variance: 1.7,
        }
    }

    #[test]
    fn matches_the_closed_form() {
        let k = kernel();
        let (a, b) = ([0.1, 0.2], [0.4, 0.9]);
        let r = (5.0f64 * ((0.3f64 / 0.3).powi(2) + (0.7f64 / 0.7).powi(2))).sqrt();
        let expected = 1.7 * (1.0 + r + r * r / 3.0) * (-r).exp();
        assert!((k.value(&a, &b) - expected).abs() < 1e-14);
        assert_eq!(k.value(&a, &a), 1.7);
    }

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst: f64 = 0.0;
        for i in 0..200_000 {
            let x = -(i as f64) * 7e-4;
            let rel = (exp_nonpositive(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-800.0) < 1e-300);
    }

    /// The single-precision profile stays within half of its stated error bound of the
    /// double-precision one (from r = 0 to beyond the cut-off, densely), so the bound holds
    /// with a factor of two to spare; printed with `--nocapture`: the worst share of it used.
    #[test]
    fn single_precision_profile_keeps_its_error_bound() {
        let mut worst: f64 = 0.0;
        for i in 0..400_000 {
            let r2 = (i as f64 * 2.5e-4).powi(2) * (1.0 + 1e-7 * (i % 7) as f64);
            let mut exact = [r2];
            matern_profile(&mut exact, 1.0);
            let (p, e) = matern_profile_single(r2 as f32);
            let used = (p as f64 - exact[0]).abs() / e as f64;
            worst = worst.max(used);
        }
        println!("worst share of the bound: {worst}");
        assert!(worst <= 0.5, "the error uses {worst} of its bound");
    }

    #[test]
    fn every_code_path_gives_the_same_kernel_values() {
        let r2: Vec<f64> = (0..101).map(|i| (i as f64 * 0.173).powi(2)).collect();
        let mut portable = r2.clone();
        matern_profile(&mut portable, 1.7);
        for (value, r2) in portable.iter().zip(&r2) {
            let k = kernel().of_distance(r2.sqrt());
            assert!((value - k).abs() <= 1e-15 * k.max(1e-300), "{value} vs {k}");
        }
    }

    #[test]
    fn gram_agrees_with_pointwise_values() {
        let k = kernel();
        let x = Mat::from_fn(5, 2, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0);
        let mut gram = Mat::<f64>::zeros(x.nrows(), x.nrows());
        PairwiseDifferences::new(x.as_ref()).gram_into(&k, 0.25, &mut gram);
        for i in 0..5 {
            for j in 0..5 {
                if j > i {
                    assert_eq!(gram[(i, j)], 0.0, "the upper triangle is not touched");
                    continue;
                }
                let a: Vec<f64> = (0..2).map(|c| x[(i, c)]).collect();
                let b: Vec<f64> = (0..2).map(|c| x[(j, c)]).collect();
                let v = k.value(&a, &b);
                let diag = if i == j { 0.25 } else { 0.0 };
                assert!((gram[(i, j)] - v - diag).abs() < 1e-13);
            }
        }
    }

    /// Every vectorised path builds the Gram matrix's columns with the portable loop's bits.
    #[test]
    fn every_code_path_builds_the_same_gram_bits() {
        let k = kernel();
        let x = Mat::from_fn(37, 2, |i, j| ((i * 7 + j * 3) % 23) as f64 / 23.0);
        let diffs = PairwiseDifferences::new(x.as_ref());
        let factors: Vec<f64> = k.length_scales.iter().map(|l| 5.0 / (l * l)).collect();
        let mut offset = 0;
        for len in (1..37).rev() {
            let mut portable = vec![0.0; len];
            gram_column(&mut portable, &diffs.per_dim, offset, &factors, 1.7);
            for isa in Isa::available() {
                // Whatever the column held before (a reused matrix) is overwritten.
                let mut path = vec![f64::NAN; len];
                gram_column_on(isa, &mut path, &diffs.per_dim, offset, &factors, 1.7);
                assert_eq!(path, portable, "{isa:?}, column of {len}");
            }
            offset += len;
        }
    }
}
