//! `grasp-sim experiment`: the paper's four configurations (Sec. 6, Table 1) on the glass,
//! the bottle and the mug, many runs each, against a ubo server over HTTP; then the report
//! ([`report`]: `table.md`, Figures 2-4, best-grasp pictures) from every run found in the
//! output directory.
//!
//! Runs are independent studies. They go in parallel (`--jobs`), can be split across processes
//! or machines (`--shard i/N`, all writing to one directory or copied together afterwards),
//! and a run whose CSV is already complete is not run again, so an interrupted experiment
//! resumes where it stopped. The runs of one object share one simulator: its search bounds and
//! its 2-D plane (a scan of 625-1,000 trials) are found once, not once per run, and its memo
//! answers a point the paired runs simulate again, the same bits (`Simulator::with_memo`).

pub mod plot;
pub mod report;
pub mod robust;
pub mod shares;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;

use crate::optimize::{self, HyperArg, OnOff};
use crate::server::Server;
use crate::{Measure, ObjectKind, Simulator};
use ubo_client::wire::Strategy;

/// One of the paper's compared set-ups.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Configuration {
    /// File-name key, e.g. `3d-ubo-cp`.
    pub key: &'static str,
    /// Table 1's row label.
    pub label: &'static str,
    pub dims: u8,
    pub strategy: Strategy,
    pub penalty: OnOff,
}

/// Table 1's rows, in its order.
pub const CONFIGURATIONS: [Configuration; 4] = [
    Configuration {
        key: "2d-ubo-cp",
        label: "2D UBO CP",
        dims: 2,
        strategy: Strategy::Ubo,
        penalty: OnOff::On,
    },
    Configuration {
        key: "3d-ubo-nocp",
        label: "3D UBO no CP",
        dims: 3,
        strategy: Strategy::Ubo,
        penalty: OnOff::Off,
    },
    Configuration {
        key: "3d-ubo-cp",
        label: "3D UBO CP",
        dims: 3,
        strategy: Strategy::Ubo,
        penalty: OnOff::On,
    },
    Configuration {
        key: "3d-bo-cp",
        label: "3D BO CP",
        dims: 3,
        strategy: Strategy::Bo,
        penalty: OnOff::On,
    },
];

/// The configuration with this key.
pub fn configuration(key: &str) -> Option<&'static Configuration> {
    CONFIGURATIONS.iter().find(|c| c.key == key)
}

/// Part `index` (1-based) of `count` equal parts of the run list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Self { index: 1, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `i/N` with 1 <= i <= N.
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?}: expected i/N, e.g. 1/2"))?;
        let parse = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|e| format!("shard {s:?}: {e}"))
        };
        let (index, count) = (parse(i)?, parse(n)?);
        if count == 0 || index == 0 || index > count {
            return Err(format!("shard {s:?}: need 1 <= i <= N"));
        }
        Ok(Self { index, count })
    }
}

/// The options of `grasp-sim experiment`.
#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Output directory: runs/*.csv, table.md, fig*.png, best-*.png, summary.json, and
    /// experiment.json, the options its runs were made with (a later run with other options
    /// is refused there).
    #[arg(long)]
    pub out: PathBuf,
    /// Base URL of a ubo server; without it, one is started in-process on a loopback port
    /// (its database in OUT/ubo.db, or OUT/ubo-shardIofN.db for a shard).
    #[arg(long)]
    pub server: Option<String>,
    /// A small version for a quick look and CI: 3 runs of 20 + 40 trials.
    #[arg(long)]
    pub quick: bool,
    /// Runs per configuration and object (default 20; 3 with --quick).
    #[arg(long)]
    pub runs: Option<u32>,
    /// Latin hypercube trials per run (default 20).
    #[arg(long)]
    pub init: Option<u32>,
    /// Model-based trials per run (default 140; 40 with --quick).
    #[arg(long)]
    pub iterations: Option<u32>,
    /// Runs in parallel (default: the number of cores plus one).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only part i of N of the run list (1-based), e.g. --shard 1/2 here and --shard 2/2
    /// on another machine; the report covers every complete run in OUT.
    #[arg(long, default_value = "1/1")]
    pub shard: Shard,
    /// Only these configurations (keys: 2d-ubo-cp, 3d-ubo-nocp, 3d-ubo-cp, 3d-bo-cp).
    #[arg(long, value_delimiter = ',')]
    pub configurations: Option<Vec<String>>,
    /// Only these objects.
    #[arg(long, value_delimiter = ',')]
    pub objects: Option<Vec<ObjectKind>>,
    /// Kernel hyperparameters: mcmc (the paper's) or map.
    #[arg(long, value_enum, default_value = "mcmc")]
    pub hyperparameters: HyperArg,
    /// The quality optimised and evaluated: volume (the paper's Sec. 4, default) or epsilon.
    #[arg(long, value_enum, default_value = "volume")]
    pub measure: Measure,
    #[command(flatten)]
    pub engine: optimize::EngineOptions,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl Args {
    /// The defaults of the command line, writing to `out`.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            server: None,
            quick: false,
            runs: None,
            init: None,
            iterations: None,
            jobs: None,
            shard: Shard::default(),
            configurations: None,
            objects: None,
            hyperparameters: HyperArg::Mcmc,
            measure: Measure::Volume,
            engine: optimize::EngineOptions::default(),
            quiet: false,
        }
    }

    pub fn runs(&self) -> u32 {
        self.runs.unwrap_or(if self.quick { 3 } else { 20 })
    }

    pub fn init(&self) -> u32 {
        self.init.unwrap_or(20)
    }

    pub fn iterations(&self) -> u32 {
        self.iterations.unwrap_or(if self.quick { 40 } else { 140 })
    }

    fn configurations(&self) -> Result<Vec<&'static Configuration>> {
        match &self.configurations {
            None => Ok(CONFIGURATIONS.iter().collect()),
            Some(keys) => keys
                .iter()
                .map(|k| {
                    configuration(k).with_context(|| {
                        let keys: Vec<&str> = CONFIGURATIONS.iter().map(|c| c.key).collect();
                        format!("unknown configuration {k:?}: one of {}", keys.join(", "))
                    })
                })
                .collect(),
        }
    }
}

/// One run of the experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSpec {
    pub configuration: &'static Configuration,
    pub object: ObjectKind,
    /// 1-based; also the study's seed, so run r of every configuration starts from the same
    /// Latin hypercube (common random numbers make the comparisons paired).
    pub run: u32,
}

impl RunSpec {
    /// `CONFIG-OBJECT-runR`, the CSV's stem.
    pub fn name(&self) -> String {
        format!("{}-{}-run{}", self.configuration.key, self.object, self.run)
    }

    /// The run's CSV in the runs directory `dir`.
    pub fn csv(&self, dir: &Path) -> PathBuf {
        dir.join(format!("{}.csv", self.name()))
    }

    /// Parses [`Self::name`].
    pub fn parse(stem: &str) -> Option<Self> {
        let (rest, run) = stem.rsplit_once("-run")?;
        let (key, object) = rest.rsplit_once('-')?;
        Some(Self {
            configuration: configuration(key)?,
            object: object.parse().ok()?,
            run: run.parse().ok()?,
        })
    }
}

/// Every run of the experiment, interleaved so that a partial experiment (or one shard) covers
/// all configurations and objects: run 1 of everything, then run 2, and so on. A configuration
/// or object named twice is run once.
pub fn plan(args: &Args) -> Result<Vec<RunSpec>> {
    let configurations = first_of_each(args.configurations()?);
    let objects = first_of_each(args.objects.clone().unwrap_or(ObjectKind::ALL.to_vec()));
    let mut runs = Vec::new();
    for run in 1..=args.runs() {
        for &configuration in &configurations {
            for &object in &objects {
                runs.push(RunSpec {
                    configuration,
                    object,
                    run,
                });
            }
        }
    }
    Ok(runs)
}

/// `items` without repeats, in the order of their first appearance.
fn first_of_each<T: PartialEq>(items: Vec<T>) -> Vec<T> {
    let mut kept = Vec::new();
    for item in items {
        if !kept.contains(&item) {
            kept.push(item);
        }
    }
    kept
}

/// This shard's part of `runs`: every N-th, starting at the i-th.
pub fn shard(runs: Vec<RunSpec>, shard: Shard) -> Vec<RunSpec> {
    runs.into_iter()
        .enumerate()
        .filter(|(k, _)| k % shard.count == shard.index - 1)
        .map(|(_, r)| r)
        .collect()
}

/// The directory of the per-run CSVs.
pub fn runs_dir(out: &Path) -> PathBuf {
    out.join("runs")
}

/// The options a run's CSV depends on besides its name (configuration, object, run): the
/// measure, the hyperparameters, the engine options and the trials' split into design and
/// model-based ones. An output directory holds runs of one setting: [`run`] records it in
/// `OUT/experiment.json` and refuses other settings there, so that a resumed experiment never
/// reports runs made one way under the options of another.
fn run_settings(args: &Args) -> serde_json::Value {
    serde_json::json!({
        "measure": args.measure,
        "hyperparameters": args.hyperparameters,
        "engine": args.engine,
        "init": args.init(),
        "iterations": args.iterations(),
    })
}

/// Records `settings` in `OUT/experiment.json`, or checks them against those recorded there.
/// Shards starting together race safely: the file is made whole and linked into place only if
/// none is there yet, and whoever loses compares. A directory that holds runs but no such file
/// (written before the file existed) is refused: nothing says how its runs were made.
fn record_settings(out: &Path, settings: &serde_json::Value) -> Result<()> {
    let path = out.join("experiment.json");
    let text = serde_json::to_string_pretty(settings)? + "\n";
    if !path.exists() {
        let runs = std::fs::read_dir(runs_dir(out))
            .map(|d| {
                d.flatten()
                    .any(|e| e.path().extension().is_some_and(|x| x == "csv"))
            })
            .unwrap_or(false);
        if runs {
            bail!(
                "{} holds runs but no experiment.json saying how they were made; if they were \
                 made with these options, write this to {}:\n{text}or use another --out",
                out.display(),
                path.display()
            );
        }
        let partial = out.join(format!("experiment.json.{}", std::process::id()));
        std::fs::write(&partial, &text)
            .with_context(|| format!("writing {}", partial.display()))?;
        let linked = std::fs::hard_link(&partial, &path);
        let _ = std::fs::remove_file(&partial);
        match linked {
            Ok(()) => return Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(e).with_context(|| format!("writing {}", path.display())),
        }
    }
    let recorded: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("{} is not the settings file it should be", path.display()))?;
    if &recorded != settings {
        bail!(
            "{} holds runs made with other settings (use another --out, or the options of those \
             runs):\n  there: {recorded}\n  now:   {settings}",
            out.display()
        );
    }
    Ok(())
}

/// Whether `path` holds a run of `trials` rows (named once whole, see [`optimize::CsvWriter`]).
fn complete(path: &Path, trials: u32) -> bool {
    std::fs::read_to_string(path).is_ok_and(|t| t.lines().count() == trials as usize + 1)
}

/// What an experiment did.
#[derive(Debug)]
pub struct Outcome {
    /// Runs done now, and runs skipped because their CSV was complete.
    pub ran: usize,
    pub skipped: usize,
    pub wall_seconds: f64,
    pub report: report::Report,
}

/// Runs this shard's part of the experiment and writes the report over every complete run
/// in `args.out`.
pub fn run(args: &Args) -> Result<Outcome> {
    let start = std::time::Instant::now();
    let dir = runs_dir(&args.out);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let trials = args.init() + args.iterations();
    let runs = shard(plan(args)?, args.shard);
    if runs.is_empty() {
        bail!("no runs selected");
    }
    record_settings(&args.out, &run_settings(args))?;
    let (todo, done): (Vec<RunSpec>, Vec<RunSpec>) = runs
        .into_iter()
        .partition(|r| !complete(&r.csv(&dir), trials));

    // One database per shard: shards may run at the same time on one machine.
    let db = match args.shard.count {
        1 => "ubo.db".to_owned(),
        n => format!("ubo-shard{}of{n}.db", args.shard.index),
    };
    let target = Server::at_or_local(args.server.as_deref(), &args.out.join(db))?;
    let server = target.base().to_owned();

    let bar = optimize::progress_bar(todo.len() as u64 * u64::from(trials), args.quiet);
    if !done.is_empty() && !args.quiet {
        bar.println(format!(
            "{} runs already complete in {}, skipped",
            done.len(),
            dir.display()
        ));
    }
    let jobs = args
        .jobs
        // One more worker than cores: a run's simulation and HTTP time overlaps the others'
        // engine time (the server's engine already uses every core).
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()) + 1)
        .clamp(1, todo.len().max(1));
    // One simulator per object for all its runs: its bounds and its 2-D plane are found once,
    // and its memo simulates once what the paired runs share (`Simulator::with_memo`).
    let mut simulators: HashMap<ObjectKind, Simulator> = HashMap::new();
    for spec in &todo {
        simulators
            .entry(spec.object)
            .or_insert_with(|| optimize::simulator(spec.object, args.measure).with_memo());
    }
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                while let Some(spec) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let sim = &simulators[&spec.object];
                    match run_one(args, spec, sim, &server, &dir, &bar) {
                        Ok(()) => {
                            let n = finished.fetch_add(1, Ordering::Relaxed) + 1;
                            bar.set_message(format!("{n}/{} runs", todo.len()));
                        }
                        Err(e) => {
                            bar.println(format!("run {} failed: {e:#}", spec.name()));
                            failures
                                .lock()
                                .expect("failure list")
                                .push(format!("{}: {e:#}", spec.name()));
                        }
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    target.stop()?;
    let failures = failures.into_inner().expect("failure list");
    if !failures.is_empty() {
        bail!(
            "{} of {} runs failed (complete runs are kept; run again to retry):\n{}",
            failures.len(),
            todo.len(),
            failures.join("\n")
        );
    }
    let robust = robust_maxima(args)?;
    let wall_seconds = start.elapsed().as_secs_f64();
    let report = report::write(&args.out, trials, args.measure, robust)?;
    Ok(Outcome {
        ran: todo.len(),
        skipped: done.len(),
        wall_seconds,
        report,
    })
}

/// The robust maxima of the objects and dimensions the experiment covers, read from
/// `OUT/robust.json` when computed before with the same measure and effort, else computed
/// (about half a minute to two minutes per object in 3-D) and saved there.
fn robust_maxima(args: &Args) -> Result<Vec<robust::RobustMaximum>> {
    let effort = if args.quick {
        robust::Effort::QUICK
    } else {
        robust::Effort::FULL
    };
    let path = args.out.join("robust.json");
    let mut known: Vec<robust::RobustMaximum> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let mut wanted: Vec<(ObjectKind, u8)> = Vec::new();
    for c in args.configurations()? {
        for &o in args.objects.as_deref().unwrap_or(&ObjectKind::ALL) {
            if !wanted.contains(&(o, c.dims)) {
                wanted.push((o, c.dims));
            }
        }
    }
    let mut out = Vec::new();
    for (object, dims) in wanted {
        let same = |r: &robust::RobustMaximum| {
            r.object == object && r.dims == dims && r.measure == args.measure && r.effort == effort
        };
        let r = match known.iter().find(|r| same(r)) {
            Some(r) => r.clone(),
            None => {
                if !args.quiet {
                    eprintln!("robust maximum of the {object} in {dims}-D ...");
                }
                let sim = optimize::simulator(object, args.measure);
                let r = robust::robust_maximum(&sim, dims, effort);
                known.retain(|k| !same(k));
                known.push(r.clone());
                std::fs::write(&path, serde_json::to_string_pretty(&known)?)
                    .with_context(|| format!("writing {}", path.display()))?;
                r
            }
        };
        out.push(r);
    }
    out.sort_by_key(|r| (r.object, r.dims));
    Ok(out)
}

/// One run: a `grasp-sim optimize` against `server` simulated by `sim`, its CSV in `dir`.
fn run_one(
    args: &Args,
    spec: &RunSpec,
    sim: &Simulator,
    server: &str,
    dir: &Path,
    bar: &ProgressBar,
) -> Result<()> {
    let c = spec.configuration;
    let run = optimize::Args {
        object: spec.object,
        strategy: c.strategy,
        dims: c.dims,
        penalty: c.penalty,
        init: args.init(),
        iterations: args.iterations(),
        seed: u64::from(spec.run),
        hyperparameters: args.hyperparameters,
        measure: args.measure,
        engine: args.engine.clone(),
        out: Some(spec.csv(dir)),
        quiet: true,
        ..optimize::Args::new(server)
    };
    optimize::run_on(&run, Some(sim), bar).map(|_| ())
}
