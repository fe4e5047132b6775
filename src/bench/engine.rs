//! `ubo bench engine`: the time of one full suggestion (hyperparameter update plus acquisition
//! maximisation) at growing data sizes, on the Hartmann-3 function scaled to [0, 1]^3.

use std::time::Instant;

use serde::Serialize;

use crate::math::design::latin_hypercube;
use crate::math::seeded_rng;
use crate::math::simd::{ISA_CAP_VARIABLE, Isa};
use crate::study::engine::{AskContext, Engine, Observation};
use crate::study::settings::{
    DEFAULT_PARTICLES, EngineSettings, Hyperparameters, Strategy, bounds, validate,
};
use crate::study::space::Space;

use super::functions::{hartmann3, styblinski_tang};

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
    /// Hyperparameters: mcmc (chains advanced one sweep per suggestion, the default) or map
    /// (the posterior mode searched again for every suggestion, as MAP-EI peers do).
    #[arg(long, default_value = "mcmc", value_parser = ["mcmc", "map"])]
    pub hyperparameters: String,
    /// MCMC particles (chains).
    #[arg(long, default_value_t = DEFAULT_PARTICLES)]
    pub particles: usize,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Dimensions: 3 times Hartmann-3, any other number a Styblinski-Tang function.
    #[arg(long, default_value_t = 3)]
    pub dims: usize,
    /// The unscented transform's k (default: a study's default, 1).
    #[arg(long)]
    pub sigma_point_k: Option<f64>,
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
    /// The CPU (its model name) and the instruction set the engine's loops ran on.
    pub cpu: String,
    pub isa: &'static str,
    pub dims: usize,
    pub strategy: &'static str,
    pub hyperparameters: String,
    pub particles: usize,
    pub sweeps_per_update: usize,
    pub sigma_point_k: f64,
    pub global_evaluations: usize,
    pub threads: usize,
    pub results: Vec<SizeResult>,
}

/// An asked count past any initial design, so every timed suggestion is model-based.
const ASKED_PAST_DESIGN: usize = 1_000_000;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let rank = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank]
}

/// The CPU's model name, from `/proc/cpuinfo` where there is one.
fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find_map(|line| line.strip_prefix("model name"))
                .map(|rest| rest.trim_start_matches([' ', '\t', ':']).to_owned())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned())
}

/// Runs the benchmark on `args.threads` worker threads.
pub fn run(args: &EngineBenchArgs) -> anyhow::Result<EngineBenchReport> {
    anyhow::ensure!(
        (1..=bounds::PARTICLES).contains(&args.particles),
        "--particles must be 1 to {}",
        bounds::PARTICLES
    );
    anyhow::ensure!(
        (1..=Space::MAX_DIMENSIONS).contains(&args.dims),
        "--dims must be 1 to {}",
        Space::MAX_DIMENSIONS
    );
    anyhow::ensure!(
        args.sizes.iter().all(|&n| n >= 2) && args.repeats >= 1,
        "--sizes must be 2 or more observations and --repeats at least 1"
    );
    let settings = bench_settings(args);
    validate(args.dims, &settings).map_err(|e| anyhow::anyhow!("engine settings: {e}"))?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(threads) = args.threads {
        pool = pool.num_threads(threads);
    }
    Ok(pool.build()?.install(|| time_suggestions(args, &settings)))
}

/// A study's defaults for the benchmark's dimensions and strategy, with the options' changes.
fn bench_settings(args: &EngineBenchArgs) -> EngineSettings {
    let mut settings = EngineSettings::defaults(args.dims, args.strategy, 0);
    if let Some(k) = args.sigma_point_k {
        settings.sigma_point_k = k;
    }
    if args.hyperparameters == "map" {
        settings.hyperparameters = Hyperparameters::Map;
    } else if let Hyperparameters::Mcmc { particles, .. } = &mut settings.hyperparameters {
        *particles = args.particles;
    }
    settings
}

/// For each size n, the hyperparameters are fitted on n - 1 observations (untimed; MCMC: the
/// chains burnt in); each repeat then restores that state and times `suggest` on n
/// observations, which updates the hyperparameters on the new data (MCMC: one sweep of every
/// chain; MAP: the mode searched again) and maximises the acquisition.
fn time_suggestions(args: &EngineBenchArgs, settings: &EngineSettings) -> EngineBenchReport {
    let dims = args.dims;
    let strategy = args.strategy;
    let objective = if dims == 3 {
        hartmann3
    } else {
        styblinski_tang
    };
    let max_n = args.sizes.iter().copied().max().unwrap_or(0);
    let observations: Vec<Observation> = latin_hypercube(max_n, dims, &mut seeded_rng(&[2024]))
        .into_iter()
        .map(|x| Observation {
            y: objective(&x),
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
        cpu: cpu_name(),
        isa: Isa::widest().name(),
        dims,
        strategy: match strategy {
            Strategy::Ubo => "ubo",
            Strategy::Bo => "bo",
        },
        hyperparameters: args.hyperparameters.clone(),
        particles,
        sweeps_per_update: sweeps,
        sigma_point_k: settings.sigma_point_k,
        global_evaluations: 500 * dims,
        threads: rayon::current_num_threads(),
        results,
    }
}

/// Prints the report as a table.
pub fn print(report: &EngineBenchReport) {
    println!(
        "cpu: {}; engine loops on {} (cap with {}=avx2|portable)",
        report.cpu, report.isa, ISA_CAP_VARIABLE
    );
    println!(
        "engine: d = {}, {}, {} hyperparameters, m = {} particles, {} sweep(s) per update, sigma points k = {}, {} global acquisition evaluations, {} threads",
        report.dims,
        report.strategy,
        report.hyperparameters,
        report.particles,
        report.sweeps_per_update,
        report.sigma_point_k,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The options are held to a study's own rules before anything is timed.
    #[test]
    fn settings_a_study_would_refuse_are_refused_before_any_timing() {
        let args = EngineBenchArgs {
            sizes: vec![40],
            repeats: 1,
            strategy: Strategy::Ubo,
            hyperparameters: "mcmc".into(),
            particles: DEFAULT_PARTICLES,
            threads: Some(1),
            dims: 3,
            sigma_point_k: Some(bounds::SIGMA_POINT_K * 2.0),
            json: None,
        };
        let error = run(&args).expect_err("k beyond its bound").to_string();
        assert!(error.contains("sigma_point_k"), "{error}");
    }
}
