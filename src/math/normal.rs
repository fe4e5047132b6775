//! The standard normal density and distribution function, written without branches or library
//! calls so that loops over them vectorise (see [`super::simd`]).

use std::f64::consts::FRAC_1_SQRT_2;

use super::kernel::exp_nonpositive;

/// 1 / sqrt(2 pi).
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// phi(z) = exp(-z^2 / 2) / sqrt(2 pi).
#[inline(always)]
pub fn pdf(z: f64) -> f64 {
    exp_nonpositive(-0.5 * z * z) * FRAC_1_SQRT_2PI
}

/// Phi(z) = erfc(-z / sqrt 2) / 2, accurate in both tails (for z > 0 as 1 - erfc(z / sqrt 2) / 2,
/// so no value is computed as a difference of nearly equal numbers).
#[inline(always)]
pub fn cdf(z: f64) -> f64 {
    let tail = 0.5 * erfc_nonnegative(z.abs() * FRAC_1_SQRT_2);
    if z < 0.0 { tail } else { 1.0 - tail }
}

// The rational approximations below are those of FreeBSD's s_erf.c (the libm of FreeBSD, musl
// and Rust's `libm` crate), whose notice follows.
//
// ====================================================
// Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
//
// Developed at SunPro, a Sun Microsystems, Inc. business.
// Permission to use, copy, modify, and distribute this
// software is freely granted, provided that this notice
// is preserved.
// ====================================================

/// erfc(a) for a >= 0 by s_erf.c's four rational approximations, all evaluated and the right one
/// selected (no branches), with one division for the selected ratio:
/// - a < 0.84375: erfc = 1 - a - a P(a^2) / Q(a^2) (as 0.5 - (a - 0.5 + a P / Q) above 1/4);
/// - a < 1.25: erfc = (1 - c) - P(a - 1) / Q(a - 1), c = 0.84506291151;
/// - a < 28: erfc = exp(-a^2 - 0.5625 + R(1 / a^2) / S(1 / a^2)) / a, with R / S from one of two
///   coefficient sets (split at 1 / 0.35), and -a^2 split as -z^2 + (z - a)(z + a) with z the
///   leading 21 bits of a, so that the large part of the exponent is exact.
///
/// s_erf.c states errors below 2^-57 for each approximation. Arguments above 26 return
/// erfc(26) ~ 6e-296 (the true values are zero for every use here).
#[inline(always)]
#[allow(clippy::excessive_precision)] // The coefficients as s_erf.c prints them.
pub fn erfc_nonnegative(a: f64) -> f64 {
    const ERX: f64 = 8.45062911510467529297e-01;
    // [0, 0.84375]: erf(a) = a + a P(a^2) / Q(a^2).
    const PP: [f64; 5] = [
        1.28379167095512558561e-01,
        -3.25042107247001499370e-01,
        -2.84817495755985104766e-02,
        -5.77027029648944159157e-03,
        -2.37630166566501626084e-05,
    ];
    const QQ: [f64; 6] = [
        1.0,
        3.97917223959155352819e-01,
        6.50222499887672944485e-02,
        5.08130628187576562776e-03,
        1.32494738004321644526e-04,
        -3.96022827877536812320e-06,
    ];
    // [0.84375, 1.25]: erf(1 + s) - c = P(s) / Q(s).
    const PA: [f64; 7] = [
        -2.36211856075265944077e-03,
        4.14856118683748331666e-01,
        -3.72207876035701323847e-01,
        3.18346619901161753674e-01,
        -1.10894694282396677476e-01,
        3.54783043256182359371e-02,
        -2.16637559486879084300e-03,
    ];
    const QA: [f64; 7] = [
        1.0,
        1.06420880400844228286e-01,
        5.40397917702171048937e-01,
        7.18286544141962662868e-02,
        1.26171219808761642112e-01,
        1.36370839120290507362e-02,
        1.19844998467991074170e-02,
    ];
    // [1.25, 1 / 0.35] and [1 / 0.35, 28]: log(a erfc(a)) + a^2 + 0.5625 = R(s) / S(s),
    // s = 1 / a^2 (the second set padded with zeros to the first one's degrees).
    const RA: [f64; 8] = [
        -9.86494403484714822705e-03,
        -6.93858572707181764372e-01,
        -1.05586262253232909814e+01,
        -6.23753324503260060396e+01,
        -1.62396669462573470355e+02,
        -1.84605092906711035994e+02,
        -8.12874355063065934246e+01,
        -9.81432934416914548592e+00,
    ];
    const SA: [f64; 9] = [
        1.0,
        1.96512716674392571292e+01,
        1.37657754143519042600e+02,
        4.34565877475229228821e+02,
        6.45387271733267880336e+02,
        4.29008140027567833386e+02,
        1.08635005541779435134e+02,
        6.57024977031928170135e+00,
        -6.04244152148580987438e-02,
    ];
    const RB: [f64; 8] = [
        -9.86494292470009928597e-03,
        -7.99283237680523006574e-01,
        -1.77579549177547519889e+01,
        -1.60636384855821916062e+02,
        -6.37566443368389627722e+02,
        -1.02509513161107724954e+03,
        -4.83519191608651397019e+02,
        0.0,
    ];
    const SB: [f64; 9] = [
        1.0,
        3.03380607434824582924e+01,
        3.25792512996573918826e+02,
        1.53672958608443695994e+03,
        3.19985821950859553908e+03,
        2.55305040643316442583e+03,
        4.74528541206955367215e+02,
        -2.24409524465858183362e+01,
        0.0,
    ];
    /// Horner's rule for coefficients `c` (constant first) at `x`.
    #[inline(always)]
    fn horner(c: &[f64], x: f64) -> f64 {
        c.iter().rev().fold(0.0, |acc, &k| acc.mul_add(x, k))
    }

    let a = a.min(26.0);
    let near = a < 0.84375;
    let middle = a < 1.25;
    let square = a * a;
    let inverse = 1.0 / a;
    let s = inverse * inverse;
    // Every piece is evaluated; selecting afterwards keeps the loop free of branches.
    let pieces = [
        (horner(&PP, square), horner(&QQ, square)),
        (horner(&PA, a - 1.0), horner(&QA, a - 1.0)),
        (horner(&RA, s), horner(&SA, s)),
        (horner(&RB, s), horner(&SB, s)),
    ];
    let piece = if near {
        pieces[0]
    } else if middle {
        pieces[1]
    } else if a < 1.0 / 0.35 {
        pieces[2]
    } else {
        pieces[3]
    };
    let (numerator, denominator) = piece;
    let ratio = numerator / denominator;

    let near_value = if a < 0.25 {
        1.0 - a.mul_add(ratio, a)
    } else {
        0.5 - a.mul_add(ratio, a - 0.5)
    };
    let middle_value = (1.0 - ERX) - ratio;
    let z = f64::from_bits(a.to_bits() & 0xffff_ffff_0000_0000);
    let far_value =
        exp_nonpositive(-z * z - 0.5625) * exp_nonpositive((z - a).mul_add(z + a, ratio)) * inverse;
    if near {
        near_value
    } else if middle {
        middle_value
    } else {
        far_value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert!((cdf(0.0) - 0.5).abs() < 1e-16);
        assert!((cdf(1.959963984540054) - 0.975).abs() < 1e-12);
        assert!((cdf(-8.0) - 6.22096057427178e-16).abs() < 1e-27);
        assert!((pdf(1.0) - 0.24197072451914337).abs() < 1e-16);
    }

    /// The branch-free erfc agrees with the FreeBSD libm's (the `libm` crate) to a few units in
    /// the last place on every piece, across the piece boundaries.
    #[test]
    fn erfc_matches_the_reference_libm() {
        let mut worst: f64 = 0.0;
        for i in 0..=260_000 {
            let a = i as f64 * 1e-4;
            let reference = libm::erfc(a);
            let rel = (erfc_nonnegative(a) - reference).abs() / reference;
            worst = worst.max(rel);
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        for z in [-37.0, -30.0, -12.5, -3.0, 0.3, 2.0, 9.0, 40.0] {
            let reference = 0.5 * libm::erfc(-z * FRAC_1_SQRT_2);
            let rel = (cdf(z) - reference).abs() / reference.max(1e-300);
            assert!(
                rel < 1e-14 || reference < 1e-290,
                "cdf({z}): {} vs {reference}",
                cdf(z)
            );
        }
    }
}
