//! egobox-ego as a peer of `ubo bench engine --hyperparameters map --strategy bo`: Matérn 5/2
//! kernel, constant mean, maximum-likelihood hyperparameters, LogEI, Hartmann-3 in [0, 1]^3.
//! Two timings:
//! - `suggest`: one ask/tell suggestion (`EgorService::suggest`) on n fixed points, each repeat
//!   from a fresh service with its own seed: the GP fitted from scratch, then LogEI maximised.
//! - `loop`: egobox's own loop (`Egor::run`, 20 initial points, then one point per iteration
//!   up to the largest n), each iteration timed from one objective call to the next. Between
//!   iterations egobox keeps its hyperparameters and updates the GP incrementally unless the new
//!   point's z-score exceeds 1 (egobox-ego 0.42, `solver_impl.rs`), so most iterations skip the
//!   likelihood search. The row for n is the median of the iterations that started with n - 10
//!   to n + 10 observations (21 iterations), over the seeds `0..repeats` pooled.
//!
//! `cargo run --release -- [--mode suggest|loop] [--sizes 40,80,160] [--repeats 21]`;
//! threads: `RAYON_NUM_THREADS`.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use egobox_ego::{
    CorrelationSpec, EgorBuilder, EgorConfig, EgorServiceBuilder, InfillStrategy, RegressionSpec,
};
use ndarray::{Array2, ArrayView2, array};

/// ubo's benchmark functions (maxima), the same file.
#[allow(dead_code)]
#[path = "../../../src/bench/functions.rs"]
mod functions;

/// Initial design of the `loop` mode, as in the measurement (20 LHS + 140).
const INITIAL_POINTS: usize = 20;

/// Uniform points from a fixed xorshift64 stream: the same data on every run.
fn points(n: usize, state: &mut u64) -> Array2<f64> {
    Array2::from_shape_fn((n, 3), |_| {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    })
}

/// The percentile rule of `ubo bench engine`: the sorted value at the rounded rank.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[(q * (sorted.len() - 1) as f64).round() as usize]
}

fn option(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// The settings both modes share: the peer's closest match to ubo's MAP-EI.
fn configure(config: EgorConfig, seed: u64) -> EgorConfig {
    config
        .infill_strategy(InfillStrategy::LogEI)
        .configure_gp(|gp| {
            gp.regression_spec(RegressionSpec::CONSTANT)
                .correlation_spec(CorrelationSpec::MATERN52)
        })
        .seed(seed)
}

/// The search box, [0, 1]^3.
fn unit_cube() -> Array2<f64> {
    array![[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]
}

/// Hartmann-3 at each row of `x`, as the column egobox expects: egobox minimises, so ubo's
/// maximised form negated (minimum -3.86278 at (0.1146, 0.5556, 0.8525)).
fn values(x: &ArrayView2<f64>) -> Array2<f64> {
    Array2::from_shape_fn((x.nrows(), 1), |(i, _)| {
        -functions::hartmann3(&x.row(i).to_vec())
    })
}

/// Milliseconds of `repeats` fresh-service suggestions on `n` points.
fn suggest_times(n: usize, repeats: usize, state: &mut u64) -> Vec<f64> {
    let bounds = unit_cube();
    let x = points(n, state);
    let y = values(&x.view());
    (0..repeats)
        .map(|seed| {
            let egor = EgorServiceBuilder::optimize()
                .configure(|c| configure(c, seed as u64))
                .min_within(&bounds)
                .expect("egobox configured");
            let start = Instant::now();
            std::hint::black_box(egor.suggest(&x, &y));
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// Milliseconds of each iteration of egobox's own loop, by the observations it started with.
fn loop_times(largest: usize, seed: u64) -> Vec<(usize, f64)> {
    let bounds = unit_cube();
    let calls: Arc<Mutex<Vec<(usize, Instant)>>> = Arc::default();
    let record = Arc::clone(&calls);
    let objective = move |x: &ArrayView2<f64>| -> Array2<f64> {
        let y = values(x);
        record
            .lock()
            .expect("calls")
            .push((x.nrows(), Instant::now()));
        y
    };
    EgorBuilder::optimize(objective)
        .configure(|c| {
            configure(c, seed)
                .n_doe(INITIAL_POINTS)
                .max_iters(largest + 11 - INITIAL_POINTS)
        })
        .min_within(&bounds)
        .expect("egobox configured")
        .run()
        .expect("egobox run");
    let calls = calls.lock().expect("calls");
    let mut observed = 0;
    calls
        .windows(2)
        .map(|pair| {
            observed += pair[0].0;
            (observed, (pair[1].1 - pair[0].1).as_secs_f64() * 1e3)
        })
        .collect()
}

fn main() {
    let mode = option("--mode").unwrap_or_else(|| "suggest".to_owned());
    let sizes: Vec<usize> = option("--sizes")
        .unwrap_or_else(|| "40,80,160".to_owned())
        .split(',')
        .map(|s| s.trim().parse().expect("--sizes: comma-separated counts"))
        .collect();
    let repeats: usize = option("--repeats").map_or(21, |s| s.parse().expect("--repeats: a count"));
    println!(
        "egobox-ego 0.42 ({mode}): ML hyperparameters, Matérn 5/2, constant mean, LogEI; d = 3, {} threads",
        rayon::current_num_threads()
    );
    println!(
        "{:>6} {:>8} {:>11} {:>9} {:>9}",
        "n", "timings", "median ms", "p95 ms", "min ms"
    );
    let per_size: Vec<(usize, Vec<f64>)> = match mode.as_str() {
        "suggest" => {
            let mut state = 0x9E37_79B9_7F4A_7C15_u64;
            sizes
                .iter()
                .map(|&n| (n, suggest_times(n, repeats, &mut state)))
                .collect()
        }
        "loop" => {
            let largest = sizes.iter().copied().max().unwrap_or(INITIAL_POINTS);
            assert!(
                sizes.iter().all(|&n| n >= INITIAL_POINTS + 10),
                "--sizes: at least {} in loop mode",
                INITIAL_POINTS + 10
            );
            let iterations: Vec<(usize, f64)> = (0..repeats as u64)
                .flat_map(|seed| loop_times(largest, seed))
                .collect();
            sizes
                .iter()
                .map(|&n| {
                    let near = iterations
                        .iter()
                        .filter(|(observed, _)| observed.abs_diff(n) <= 10)
                        .map(|&(_, ms)| ms)
                        .collect();
                    (n, near)
                })
                .collect()
        }
        other => panic!("--mode {other}: suggest or loop"),
    };
    for (n, mut times) in per_size {
        times.sort_by(f64::total_cmp);
        println!(
            "{n:>6} {:>8} {:>11.2} {:>9.2} {:>9.2}",
            times.len(),
            percentile(&times, 0.5),
            percentile(&times, 0.95),
            times[0]
        );
    }
}
