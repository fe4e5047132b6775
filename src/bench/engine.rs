//! `ubo bench engine`: the time of one full suggestion (hyperparameter update plus acquisition
//! maximisation) at growing data sizes, on the Hartmann-3 function scaled to [0, 1]^3.

use std::time::Instant;

use serde::Serialize;

use crate::math::design::latin_hypercube;
use crate::math::seeded_rng;
use crate::study::engine::{AskContext, Engine, Observation};
use crate::study::settings::{EngineSettings, Hyperparameters, Strategy};

/// Options of the engine benchmark.
#[derive(Debug, Clone, clap::Args)]
pub struct EngineBenchArgs {
    /// Observation counts to time.
    #[arg(long, value_delimiter = ',', default_value = "40,80,160")]
    pub sizes: Vec<usize>,
    /// Timed suggestions per size.
    #[arg(long, default_value_t = 15)]
    pub repeats: usize,
    /// Strategy to time: ubo or bo.
    #[arg(long, default_value = "ubo", value_parser = parse_strategy)]
    pub strategy: Strategy,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

fn parse_strategy(s: &str) -> Result<Strategy, String> {
    serde_json::from_value(serde_json::Value::String(s.to_owned()))
        .map_err(|_| format!("{s:?}: ubo or bo"))
}

/// The timing of one data size.
#[derive(Debug, Clone, Serialize)]
pub struct SizeResult {
    pub observations: usize,
    pub repeats: usize,
    pub median_ms: f64,
    pub p95_ms: f64,
    pub min_ms: f64,
}

/// The whole benchmark report.
#[derive(Debug, Clone, Serialize)]
pub struct EngineBenchReport {
    pub dims: usize,
    pub strategy: &'static str,
    pub particles: usize,
    pub sweeps_per_update: usize,
    pub global_evaluations: usize,
    pub threads: usize,
    pub results: Vec<SizeResult>,
}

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

/// An asked count past any initial design, so every timed suggestion is model-based.
const ASKED_PAST_DESIGN: usize = 1_000_000;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let rank = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank]
}

/// Runs the benchmark. For each size n, the chain is burnt in on n - 1 observations (untimed);
/// each repeat then restores that chain and times `suggest` on n observations, which advances
/// every particle's chain on the new data and maximises the acquisition.
pub fn run(args: &EngineBenchArgs) -> EngineBenchReport {
    let dims = 3;
    let strategy = args.strategy;
    let settings = EngineSettings::defaults(dims, strategy, 0);
    let max_n = args.sizes.iter().copied().max().unwrap_or(0);
    let observations: Vec<Observation> = latin_hypercube(max_n, dims, &mut seeded_rng(&[2024]))
        .into_iter()
        .map(|x| Observation {
            y: hartmann3(&x),
            x,
        })
        .collect();
    let (particles, sweeps) = match &settings.hyperparameters {
        Hyperparameters::Mcmc {
            particles, sweeps, ..
        } => (*particles, *sweeps),
        _ => (1, 0),
    };
    let mut results = Vec::new();
    for &n in &args.sizes {
        let mut warm = Engine::new(dims, settings.clone()).expect("valid settings");
        warm.incumbents(&observations[..n - 1])
            .expect("the bench's data fit");
        let chain = warm.chain_state().cloned();
        let mut times = Vec::with_capacity(args.repeats);
        for r in 0..args.repeats {
            let mut s = settings.clone();
            s.seed = r as u64;
            let mut engine = Engine::restore(dims, s, chain.clone()).expect("valid settings");
            let start = Instant::now();
            let context = AskContext::new(ASKED_PAST_DESIGN, &observations[..n], &[]);
            let suggestion = engine.suggest(&context, 1).expect("a suggestion");
            times.push(start.elapsed().as_secs_f64() * 1e3);
            assert_eq!(suggestion.len(), 1);
        }
        times.sort_by(f64::total_cmp);
        results.push(SizeResult {
            observations: n,
            repeats: args.repeats,
            median_ms: percentile(&times, 0.5),
            p95_ms: percentile(&times, 0.95),
            min_ms: times[0],
        });
    }
    EngineBenchReport {
        dims,
        strategy: match strategy {
            Strategy::Ubo => "ubo",
            Strategy::Bo => "bo",
        },
        particles,
        sweeps_per_update: sweeps,
        global_evaluations: 500 * dims,
        threads: rayon::current_num_threads(),
        results,
    }
}

/// Prints the report as a table.
pub fn print(report: &EngineBenchReport) {
    println!(
        "engine: d = {}, {}, m = {} particles, {} sweep(s) per update, {} global acquisition evaluations, {} threads",
        report.dims,
        report.strategy,
        report.particles,
        report.sweeps_per_update,
        report.global_evaluations,
        report.threads
    );
    println!(
        "{:>6} {:>8} {:>11} {:>9} {:>9}",
        "n", "repeats", "median ms", "p95 ms", "min ms"
    );
    for r in &report.results {
        println!(
            "{:>6} {:>8} {:>11.2} {:>9.2} {:>9.2}",
            r.observations, r.repeats, r.median_ms, r.p95_ms, r.min_ms
        );
    }
}
