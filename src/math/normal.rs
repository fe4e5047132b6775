//! The standard normal density and distribution function.

use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// phi(z) = exp(-z^2 / 2) / sqrt(2 pi).
pub fn pdf(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * PI).sqrt()
}

/// Phi(z) = erfc(-z / sqrt 2) / 2, accurate in both tails.
pub fn cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z * FRAC_1_SQRT_2)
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
}
