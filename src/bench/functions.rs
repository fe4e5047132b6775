//! The benchmark's test functions on [0, 1]^d, written as maxima. Plain Rust with no imports, so
//! that the peer benchmark in `benches/egobox/` includes this same file rather than a copy.

/// Hartmann-3, negated so that larger is better (maximum 3.86278 at (0.1146, 0.5556, 0.8525)).
pub fn hartmann3(x: &[f64]) -> f64 {
    const A: [[f64; 3]; 4] = [
        [3.0, 10.0, 30.0],
        [0.1, 10.0, 35.0],
        [3.0, 10.0, 30.0],
        [0.1, 10.0, 35.0],
    ];
    const C: [f64; 4] = [1.0, 1.2, 3.0, 3.2];
    const P: [[f64; 3]; 4] = [
        [0.3689, 0.1170, 0.2673],
        [0.4699, 0.4387, 0.7470],
        [0.1091, 0.8732, 0.5547],
        [0.0381, 0.5743, 0.8828],
    ];
    (0..4)
        .map(|i| {
            let e: f64 = (0..3).map(|j| A[i][j] * (x[j] - P[i][j]).powi(2)).sum();
            C[i] * (-e).exp()
        })
        .sum()
}

/// The Styblinski-Tang function on [0, 1]^d (z = 10 x - 5), negated and divided by d so that
/// larger is better (maximum 39.166 at z_k = -2.9035): a smooth multimodal function for the
/// dimensions Hartmann-3 does not cover.
pub fn styblinski_tang(x: &[f64]) -> f64 {
    let sum: f64 = x
        .iter()
        .map(|&x| {
            let z = 10.0 * x - 5.0;
            z.powi(4) - 16.0 * z * z + 5.0 * z
        })
        .sum();
    -sum / (2.0 * x.len() as f64)
}
