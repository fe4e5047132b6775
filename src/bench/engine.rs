//! `ubo bench engine`: the time of one full suggestion (hyperparameter update plus acquisition
//! maximisation) at growing data sizes, on the Hartmann-3 function scaled to [0, 1]^3 or on a
//! stored study's own data and settings (`--db`, `--study`).

use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;
use tracing::{Level, Subscriber, span};
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::{Context, Layer, SubscriberExt};
use tracing_subscriber::registry::LookupSpan;

use crate::app::ObservationLog;
use crate::math::design::latin_hypercube;
use crate::math::seeded_rng;
use crate::math::simd::{ISA_CAP_VARIABLE, Isa};
use crate::storage::{Db, Durability, Location};
use crate::study::Id;
use crate::study::engine::{AskContext, Engine, Observation, stage};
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
    #[arg(long, default_value = "ubo", value_parser = parse_strategy, conflicts_with = "study")]
    pub strategy: Strategy,
    /// Hyperparameters: mcmc (chains advanced one sweep per suggestion, the default) or map
    /// (the posterior mode searched again for every suggestion, as MAP-EI peers do).
    #[arg(long, default_value = "mcmc", value_parser = ["mcmc", "map"], conflicts_with = "study")]
    pub hyperparameters: String,
    /// MCMC particles (chains).
    #[arg(long, default_value_t = DEFAULT_PARTICLES, conflicts_with = "study")]
    pub particles: usize,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Dimensions: 3 times Hartmann-3, any other number a Styblinski-Tang function.
    #[arg(long, default_value_t = 3, conflicts_with = "study")]
    pub dims: usize,
    /// The unscented transform's k (default: a study's default, 1).
    #[arg(long, conflicts_with = "study")]
    pub sigma_point_k: Option<f64>,
    /// Time on this stored study's data and engine settings instead of a test function: at
    /// each size n, its first n observations (their model targets as the whole study gives
    /// them, the collision penalty scaled by all its qualities). Needs `--db`.
    #[arg(long, requires = "db")]
    pub study: Option<Id>,
    /// The database holding `--study` (a SQLite file, e.g. an experiment's OUT/ubo.db, or a
    /// postgres:// URL), opened as the server opens it (its migrations applied); no study in
    /// it is changed.
    #[arg(long, requires = "study")]
    pub db: Option<String>,
    /// Also time each stage of a suggestion (the hyperparameter update with the particles'
    /// GPs, the incumbents, the maximiser's global stage, settle and local stage) and report
    /// their medians.
    #[arg(long)]
    pub stages: bool,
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
    /// With `--stages`: the median time of each stage that ran, in the order a suggestion runs
    /// them (stages run one after another, so a repeat's stages add up to less than its total).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stages_ms: Option<Vec<(String, f64)>>,
}

/// The whole benchmark report.
#[derive(Debug, Clone, Serialize)]
pub struct EngineBenchReport {
    /// The CPU (its model name) and the instruction set the engine's loops ran on.
    pub cpu: String,
    pub isa: &'static str,
    /// What the suggestions were timed on (see [`BenchData::label`]).
    pub data: String,
    pub dims: usize,
    pub strategy: &'static str,
    pub hyperparameters: &'static str,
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

/// The observations and engine settings suggestions are timed on.
#[derive(Debug, Clone)]
pub struct BenchData {
    /// What they are: `hartmann-3` (or `styblinski-tang-D`) on a Latin hypercube, or `study ID
    /// of DB`.
    pub label: String,
    pub dims: usize,
    pub settings: EngineSettings,
    pub observations: Vec<Observation>,
}

impl BenchData {
    /// The test function's values on a seeded Latin hypercube of the largest size, with a
    /// study's default settings changed by the options (checked by a study's own rules).
    pub fn synthetic(args: &EngineBenchArgs) -> anyhow::Result<Self> {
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
        let dims = args.dims;
        let settings = bench_settings(args);
        validate(dims, &settings).map_err(|e| anyhow::anyhow!("engine settings: {e}"))?;
        let (objective, label): (fn(&[f64]) -> f64, String) = if dims == 3 {
            (hartmann3, "hartmann-3".into())
        } else {
            (styblinski_tang, format!("styblinski-tang-{dims}"))
        };
        let max_n = args.sizes.iter().copied().max().unwrap_or(0);
        let observations = latin_hypercube(max_n, dims, &mut seeded_rng(&[2024]))
            .into_iter()
            .map(|x| Observation {
                y: objective(&x),
                x,
            })
            .collect();
        Ok(Self {
            label,
            dims,
            settings,
            observations,
        })
    }

    /// Study `id`'s completed observations, as its engine takes them, and its engine settings.
    pub async fn stored(db: &str, id: Id) -> anyhow::Result<Self> {
        let location = Location::parse(db);
        if let Location::Sqlite(path) = &location {
            // Opening a SQLite path creates the file: a mistyped path would time nothing.
            anyhow::ensure!(path.is_file(), "--db {location}: no such database file");
        }
        let db_handle = Db::open(&location, Durability::Process).await?;
        let study = db_handle
            .study(id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("--study {id}: no such study in {location}"))?;
        let mut log = ObservationLog::default();
        log.refresh(&db_handle, &study).await?;
        db_handle.close().await;
        Ok(Self {
            // The location as it is logged: a PostgreSQL URL without its password.
            label: format!("study {id} of {location}"),
            dims: study.space.dims(),
            observations: log.data(&study.settings).observations,
            settings: study.settings,
        })
    }
}

/// Runs the benchmark on `data`, on `args.threads` worker threads.
pub fn run(args: &EngineBenchArgs, data: &BenchData) -> anyhow::Result<EngineBenchReport> {
    anyhow::ensure!(
        args.sizes.iter().all(|&n| n >= 2) && args.repeats >= 1,
        "--sizes must be 2 or more observations and --repeats at least 1"
    );
    let largest = args.sizes.iter().copied().max().unwrap_or(0);
    anyhow::ensure!(
        largest <= data.observations.len(),
        "--sizes: {} has {} observations, fewer than {largest}",
        data.label,
        data.observations.len()
    );
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(threads) = args.threads {
        pool = pool.num_threads(threads);
    }
    Ok(pool.build()?.install(|| time_suggestions(args, data)))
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
fn time_suggestions(args: &EngineBenchArgs, data: &BenchData) -> EngineBenchReport {
    let BenchData {
        dims,
        settings,
        observations,
        ..
    } = data;
    let dims = *dims;
    let (hyperparameters, particles, sweeps) = match &settings.hyperparameters {
        Hyperparameters::Mcmc {
            particles, sweeps, ..
        } => ("mcmc", *particles, *sweeps),
        Hyperparameters::Map => ("map", 1, 0),
        Hyperparameters::Fixed { .. } => ("fixed", 1, 0),
    };
    let mut results = Vec::new();
    let stages = StageTimes::new();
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
            let context = AskContext::new(ASKED_PAST_DESIGN, &observations[..n], &[]);
            let mut suggest = || {
                let start = Instant::now();
                let suggestion = engine.suggest(&context, 1).expect("a suggestion");
                assert_eq!(suggestion.len(), 1);
                start.elapsed().as_secs_f64() * 1e3
            };
            times.push(if args.stages {
                stages.timing(suggest)
            } else {
                suggest()
            });
        }
        times.sort_by(f64::total_cmp);
        let stages_ms = args.stages.then(|| {
            stage::ALL
                .iter()
                .zip(stages.take())
                .filter(|(_, ms)| !ms.is_empty())
                .map(|(name, mut ms)| {
                    ms.sort_by(f64::total_cmp);
                    (name.to_string(), percentile(&ms, 0.5))
                })
                .collect()
        });
        results.push(SizeResult {
            observations: n,
            repeats: args.repeats,
            median_ms: percentile(&times, 0.5),
            p95_ms: percentile(&times, 0.95),
            min_ms: times[0],
            stages_ms,
        });
    }
    EngineBenchReport {
        cpu: cpu_name(),
        isa: Isa::widest().name(),
        data: data.label.clone(),
        dims,
        strategy: match settings.strategy {
            Strategy::Ubo => "ubo",
            Strategy::Bo => "bo",
        },
        hyperparameters,
        particles,
        sweeps_per_update: sweeps,
        sigma_point_k: settings.sigma_point_k,
        global_evaluations: 500 * dims,
        threads: rayon::current_num_threads(),
        results,
    }
}

/// The time each stage of a suggestion took (see [`stage`]): a `tracing` layer that times
/// the engine's stage spans, installed for one call on the calling thread (the spans are
/// entered there; a stage's parallel work is inside its span).
#[derive(Debug, Clone)]
struct StageTimes {
    /// Per stage of [`stage::ALL`], the time of each span since the last [`Self::take`].
    spans: Arc<Mutex<Vec<Vec<f64>>>>,
}

/// When a span was entered (kept in its extensions).
struct Entered(Instant);

impl StageTimes {
    fn new() -> Self {
        Self {
            spans: Arc::new(Mutex::new(Self::none())),
        }
    }

    fn none() -> Vec<Vec<f64>> {
        vec![Vec::new(); stage::ALL.len()]
    }

    /// Runs `f` with the stages timed.
    fn timing<R>(&self, f: impl FnOnce() -> R) -> R {
        let filter = Targets::new().with_target(stage::TARGET, Level::DEBUG);
        let subscriber = tracing_subscriber::registry().with(self.clone().with_filter(filter));
        tracing::subscriber::with_default(subscriber, f)
    }

    /// Per stage of [`stage::ALL`], its spans' times (ms) since the last take.
    fn take(&self) -> Vec<Vec<f64>> {
        std::mem::replace(&mut *self.spans.lock().expect("not poisoned"), Self::none())
    }
}

impl<S> Layer<S> for StageTimes
where
    S: Subscriber + for<'a> LookupSpan<'a>,
{
    fn on_enter(&self, id: &span::Id, ctx: Context<'_, S>) {
        if let Some(span) = ctx.span(id) {
            span.extensions_mut().insert(Entered(Instant::now()));
        }
    }

    fn on_exit(&self, id: &span::Id, ctx: Context<'_, S>) {
        let Some(span) = ctx.span(id) else { return };
        let Some(Entered(start)) = span.extensions_mut().remove::<Entered>() else {
            return;
        };
        if let Some(index) = stage::ALL.iter().position(|s| *s == span.name()) {
            self.spans.lock().expect("not poisoned")[index]
                .push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
}

/// Prints the report as a table.
pub fn print(report: &EngineBenchReport) {
    println!(
        "cpu: {}; engine loops on {} (cap with {}=avx2|portable)",
        report.cpu, report.isa, ISA_CAP_VARIABLE
    );
    println!("data: {}", report.data);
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
    for r in &report.results {
        if let Some(stages) = &r.stages_ms {
            let each: Vec<String> = stages
                .iter()
                .map(|(name, ms)| format!("{name} {ms:.2}"))
                .collect();
            println!(
                "stages at n = {}, median ms: {}",
                r.observations,
                each.join(", ")
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    /// The options are held to a study's own rules before anything is timed.
    #[test]
    fn settings_a_study_would_refuse_are_refused_before_any_timing() {
        let args = EngineBenchArgs {
            sigma_point_k: Some(bounds::SIGMA_POINT_K * 2.0),
            ..parse(&[])
        };
        let error = BenchData::synthetic(&args)
            .expect_err("k beyond its bound")
            .to_string();
        assert!(error.contains("sigma_point_k"), "{error}");
    }

    /// `--stages` times each stage a suggestion ran, in order; with two repeats the p95 is
    /// the slower repeat's total, which each stage's median stays below. Without it there are
    /// no stage times.
    #[test]
    fn stages_are_timed_in_order_within_the_total() {
        let options = ["--sizes", "12,16", "--repeats", "2", "--particles", "2"];
        let args = EngineBenchArgs {
            threads: Some(1),
            ..parse(&[&options[..], &["--stages"]].concat())
        };
        let report = run(&args, &BenchData::synthetic(&args).expect("data")).expect("timed");
        for size in &report.results {
            let stages = size.stages_ms.as_ref().expect("stage times");
            let names: Vec<&str> = stages.iter().map(|(name, _)| name.as_str()).collect();
            // No trial pends, so no fantasies.
            let expected: Vec<&str> = stage::ALL
                .into_iter()
                .filter(|s| *s != stage::FANTASIES)
                .collect();
            assert_eq!(names, expected);
            for (name, ms) in stages {
                assert!(*ms > 0.0 && *ms <= size.p95_ms, "{name}: {ms} of {size:?}");
            }
        }
        let args = EngineBenchArgs {
            threads: Some(1),
            ..parse(&options)
        };
        let report = run(&args, &BenchData::synthetic(&args).expect("data")).expect("timed");
        assert!(report.results.iter().all(|r| r.stages_ms.is_none()));
    }

    /// The benchmark's options as the command line gives them.
    fn parse(options: &[&str]) -> EngineBenchArgs {
        try_parse(options).expect("valid options")
    }

    fn try_parse(options: &[&str]) -> Result<EngineBenchArgs, clap::Error> {
        #[derive(clap::Parser)]
        struct Command {
            #[command(flatten)]
            args: EngineBenchArgs,
        }
        let argv = std::iter::once("engine").chain(options.iter().copied());
        <Command as clap::Parser>::try_parse_from(argv).map(|c| c.args)
    }

    /// A stored study is timed on its own completed observations, as its engine takes them
    /// (a failed trial left out, a collision a penalised target), with its own settings; the
    /// options that would change them are refused with it, and so are sizes beyond its data.
    #[tokio::test]
    async fn a_stored_study_is_timed_on_its_own_data_and_settings() {
        use crate::app::StudyRequest;
        use crate::study::settings::SettingsRequest;
        use crate::study::{Outcome, Parameter};

        let dir = tempfile::tempdir().expect("a temporary directory");
        let path = dir.path().join("bench.db");
        let db = Db::open(&Location::Sqlite(path.clone()), Durability::Process)
            .await
            .expect("a new database");
        let request = StudyRequest {
            name: "stored".into(),
            parameters: ["a", "b"]
                .map(|name| Parameter {
                    name: name.into(),
                    low: -1.0,
                    high: 1.0,
                })
                .to_vec(),
            settings: SettingsRequest {
                strategy: Some(Strategy::Bo),
                seed: Some(5),
                ..SettingsRequest::default()
            },
            budget: None,
            lease_seconds: None,
            metadata: None,
        };
        let study = db
            .create_study(&request.checked().expect("a valid study"))
            .await
            .expect("stored");
        let mut rng = seeded_rng(&[9]);
        let points = latin_hypercube(12, 2, &mut rng);
        for (i, x) in points.iter().enumerate() {
            let outcome = match i {
                3 => Outcome::Failed {
                    reason: "the arm stopped".into(),
                },
                7 => Outcome::Collision { contacts: 2 },
                _ => Outcome::Quality {
                    value: x[0] - x[1] * x[1],
                },
            };
            let lock = db.lock_study(study.id).await.expect("the lock");
            db.import(lock, x, &outcome).await.expect("imported");
        }
        db.close().await;

        let name = path.to_str().expect("a UTF-8 path");
        let data = BenchData::stored(name, study.id).await.expect("the study");
        assert_eq!(data.dims, 2);
        assert_eq!(data.settings, study.settings);
        assert_eq!(data.observations.len(), 11, "the failed trial left out");
        let collision = &data.observations[6];
        assert_eq!(collision.x, points[7]);
        let lowest_quality = data
            .observations
            .iter()
            .filter(|o| o.x != points[7])
            .map(|o| o.y)
            .fold(f64::INFINITY, f64::min);
        assert!(collision.y < lowest_quality, "{collision:?} is penalised");

        let args = parse(&[
            "--db",
            name,
            "--study",
            &study.id.to_string(),
            "--sizes",
            "8,11",
        ]);
        let args = EngineBenchArgs {
            repeats: 2,
            threads: Some(1),
            ..args
        };
        let report = run(&args, &data).expect("timed");
        assert_eq!(report.data, format!("study {} of {name}", study.id));
        assert_eq!((report.dims, report.strategy), (2, "bo"));
        let sizes: Vec<usize> = report.results.iter().map(|r| r.observations).collect();
        assert_eq!(sizes, [8, 11]);

        let too_many = EngineBenchArgs {
            sizes: vec![12],
            ..args
        };
        let error = run(&too_many, &data).expect_err("12 of 11").to_string();
        assert!(error.contains("fewer than 12"), "{error}");
        let missing = BenchData::stored(name, study.id + 1)
            .await
            .expect_err("no such study");
        assert!(missing.to_string().contains("no such study"), "{missing}");
        let typo = dir.path().join("typo.db");
        let typo = typo.to_str().expect("a UTF-8 path");
        assert!(BenchData::stored(typo, study.id).await.is_err());
        assert!(
            !Path::new(typo).exists(),
            "a mistyped path creates no database"
        );
        for changed in [["--dims", "3"], ["--strategy", "ubo"], ["--particles", "4"]] {
            let options = [&["--db", name, "--study", "1"][..], &changed[..]].concat();
            assert!(try_parse(&options).is_err(), "{changed:?} with a study");
        }
        assert!(
            try_parse(&["--study", "1"]).is_err(),
            "a study needs its database"
        );
    }
}
