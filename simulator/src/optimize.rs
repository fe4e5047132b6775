//! `grasp-sim optimize`: the simulator as an HTTP client of a ubo server.
//!
//! Creates a study over the grasp offset (`dx`, `dy` and, in 3-D, `dz`, in mm within
//! [`Simulator::bounds`]; 2-D runs fix `dz` at [`Simulator::z_2d`]), then loops ask ->
//! simulate -> tell over real HTTP requests. After each tell it reads the study's best trial
//! (the unscented incumbent for UBO, the observed one for BO) and, each time that incumbent
//! changes, draws [`MC_SAMPLES`] Monte Carlo samples of the true quality (a collision counts as
//! quality 0, no penalty) at `x_opt + N(0, MC_SIGMA^2 I)` in the unit cube, recording their
//! mean and standard deviation on every CSV row from then on. A perturbed pose may leave the
//! search box and is simulated there: the input noise is physical, and the engine's sigma
//! points are not clipped to the box either.
//!
//! With `--study ID` the process joins an existing study instead (made by another
//! `grasp-sim optimize`, or by anyone over the API) and works on it until its budget is spent:
//! several processes, on one machine or many, can share a study; the server keeps their
//! pending points distinct.
//!
//! Only the API's client crate (`ubo-client` and its wire types) is used.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
use ubo_client::wire::{
    AskRequest, CollisionPenalty, Hyperparameters, Incumbent, Outcome, ParameterSpec, PenaltyScale,
    SigmaPointBounds, Strategy, Study, StudyCreate, TrialOrigin,
};

use crate::client::Client;
use crate::rng::{SplitMix64, mix};
use crate::{Measure, ObjectKind, Observation, Offset, SimConfig, Simulator};

/// Monte Carlo samples of the true quality per incumbent.
pub const MC_SAMPLES: usize = 10;
/// Standard deviation of the Monte Carlo perturbation, unit-cube units (the paper's sigma_x).
pub const MC_SIGMA: f64 = 0.03;

/// Stream tags of the run seed.
const TAG_TRIAL: u64 = 0x7431;
const TAG_MC: u64 = 0x4d43;

/// A switch given as `on` or `off`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// How the server chooses the kernel hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum HyperArg {
    /// Marginalised by MCMC with the engine's defaults (the paper's).
    Mcmc,
    /// The posterior mode (fast; for tests and quick looks).
    Map,
}

/// A wire enum from its JSON name (e.g. `absolute`), for command-line options and CSV columns.
pub fn wire_enum<T: serde::de::DeserializeOwned>(s: &str) -> Result<T, String> {
    serde_json::from_value(serde_json::Value::String(s.to_owned())).map_err(|e| e.to_string())
}

/// A wire enum's JSON name (e.g. `initial_design`).
pub fn wire_name<T: Serialize>(value: &T) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(s)) => s,
        other => format!("{other:?}"),
    }
}

/// The study settings that differ between the paper's set-up and the server's defaults; unset,
/// the server's defaults apply.
#[derive(clap::Args, Clone, Debug, Default, PartialEq, Serialize)]
pub struct EngineOptions {
    /// The paper's set-up: absolute penalty, no separation from observed points, a zero prior
    /// mean (the stagnation guard stays on, as in the paper's runs). The options below override
    /// single settings.
    #[arg(long)]
    pub paper: bool,
    /// Collision penalty scale: qualities (the server's default) or absolute (the paper's).
    #[arg(long, value_parser = wire_enum::<PenaltyScale>)]
    pub penalty_scale: Option<PenaltyScale>,
    /// Sigma points at the boundary: unclipped (the server's default) or clipped.
    #[arg(long, value_parser = wire_enum::<SigmaPointBounds>)]
    pub sigma_points: Option<SigmaPointBounds>,
    /// The unscented transform's k (paper eq. 5-6; the server's default 1, the method authors'
    /// value).
    #[arg(long)]
    pub sigma_point_k: Option<f64>,
    /// Separation of suggestions from observed and pending points, in input-noise standard
    /// deviations (the server's default 0.5; 0 allows replicates).
    #[arg(long)]
    pub min_separation: Option<f64>,
    /// The stagnation guard's limit (the server's default 20; 0 turns it off).
    #[arg(long)]
    pub stagnation_jump: Option<u32>,
    /// Observation noise (standard deviation, quality units; the server's default 1e-4).
    #[arg(long)]
    pub observation_noise: Option<f64>,
    /// Depth of the model's bowl-shaped prior mean, in output standard deviations (the
    /// server's default 1; 0 is the paper's zero mean).
    #[arg(long)]
    pub prior_mean_depth: Option<f64>,
}

impl EngineOptions {
    /// The settings these options give, on top of `create`.
    fn apply(&self, create: StudyCreate) -> StudyCreate {
        let (scale, min_separation, prior_mean_depth) = match self.paper {
            true => (Some(PenaltyScale::Absolute), Some(0.0), Some(0.0)),
            false => (None, None, None),
        };
        let collision_penalty = create.collision_penalty.map(|p| CollisionPenalty {
            scale: self.penalty_scale.or(scale).or(p.scale),
            ..p
        });
        StudyCreate {
            collision_penalty,
            sigma_points: self.sigma_points,
            sigma_point_k: self.sigma_point_k,
            min_separation: self.min_separation.or(min_separation),
            stagnation_jump: self.stagnation_jump,
            observation_noise: self.observation_noise,
            prior_mean_depth: self.prior_mean_depth.or(prior_mean_depth),
            ..create
        }
    }
}

/// The options of `grasp-sim optimize`.
#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Base URL of the ubo server, e.g. http://127.0.0.1:8080.
    #[arg(long)]
    pub server: String,
    /// Object: glass, bottle or mug.
    #[arg(long, default_value = "mug")]
    pub object: ObjectKind,
    /// ubo (unscented EI and incumbent) or bo (EI, best observed).
    #[arg(long, default_value = "ubo", value_parser = wire_enum::<Strategy>)]
    pub strategy: Strategy,
    /// 2 (dx, dy at the object's 2-D plane) or 3 (dx, dy, dz).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(2..=3))]
    pub dims: u8,
    /// The collision penalty (lambda 0.1): on or off.
    #[arg(long, value_enum, default_value = "on")]
    pub penalty: OnOff,
    /// Latin hypercube trials before the model-based ones.
    #[arg(long, default_value_t = 20)]
    pub init: u32,
    /// Model-based trials after the initial design.
    #[arg(long, default_value_t = 140)]
    pub iterations: u32,
    /// Seed of the study, the simulator and the Monte Carlo samples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The quality the simulator reports: volume (the paper's Sec. 4, default) or epsilon
    /// (Simox's getGraspQuality).
    #[arg(long, value_enum, default_value = "volume")]
    pub measure: Measure,
    /// Join this existing study (its object, dimensions and strategy come from the study)
    /// and work on it until its budget is spent, alongside any other clients.
    #[arg(long)]
    pub study: Option<i64>,
    /// Kernel hyperparameters: mcmc (default, the paper's) or map.
    #[arg(long, value_enum, default_value = "mcmc")]
    pub hyperparameters: HyperArg,
    #[command(flatten)]
    pub engine: EngineOptions,
    /// The client id this run asks with (default: grasp-sim-PID-SEED). The server hands a
    /// client its unfinished trial again: a run started with the id of one that died takes
    /// back the trial that one held, instead of waiting for its lease to run out.
    #[arg(long)]
    pub client_id: Option<String>,
    /// Output CSV (default: OBJECT-STRATEGY-DIMSd-cp|nocp-seedS.csv).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl Args {
    /// The defaults of the command line for a server.
    pub fn new(server: impl Into<String>) -> Self {
        Self {
            server: server.into(),
            object: ObjectKind::Mug,
            strategy: Strategy::Ubo,
            dims: 3,
            penalty: OnOff::On,
            init: 20,
            iterations: 140,
            seed: 0,
            measure: Measure::Volume,
            study: None,
            hyperparameters: HyperArg::Mcmc,
            engine: EngineOptions::default(),
            client_id: None,
            out: None,
            quiet: false,
        }
    }

    /// `OBJECT-STRATEGY-DIMSd-cp|nocp-seedS`: the study's name and the default CSV's stem.
    pub fn run_name(&self) -> String {
        format!(
            "{}-{}-{}d-{}-seed{}",
            self.object,
            self.strategy_name(),
            self.dims,
            if self.penalty == OnOff::On {
                "cp"
            } else {
                "nocp"
            },
            self.seed
        )
    }

    fn out_path(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| match self.study {
            Some(id) => PathBuf::from(format!("study{id}-pid{}.csv", std::process::id())),
            None => PathBuf::from(format!("{}.csv", self.run_name())),
        })
    }

    fn strategy_name(&self) -> &'static str {
        match self.strategy {
            Strategy::Ubo => "ubo",
            Strategy::Bo => "bo",
        }
    }
}

/// Monte Carlo estimate of the true quality around an incumbent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct McEstimate {
    pub mean: f64,
    /// Sample standard deviation (n - 1).
    pub std: f64,
    /// Samples that collided (quality 0).
    pub collisions: usize,
}

/// One CSV row: the state of the run after one tell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// 1-based, counting this process's tells.
    pub iteration: u32,
    pub trial_id: i64,
    /// Where the trial's point came from (initial design, acquisition, random jump).
    pub origin: TrialOrigin,
    /// The trial's hand offset (mm).
    pub offset: Offset,
    /// `quality` or `collision`.
    pub outcome: &'static str,
    /// The trial's model target as the server computed it.
    pub target: Option<f64>,
    pub incumbent_trial_id: Option<i64>,
    /// The incumbent's hand offset (mm).
    pub incumbent_offset: Option<Offset>,
    pub incumbent_value: Option<f64>,
    pub mc: Option<McEstimate>,
}

/// The CSV header; one [`Row`] per line below it.
pub const CSV_HEADER: &str = "iteration,trial_id,origin,dx,dy,dz,outcome,target,incumbent_trial_id,\
incumbent_dx,incumbent_dy,incumbent_dz,incumbent_value,mc_mean,mc_std";

/// What a run did.
#[derive(Clone, Debug)]
pub struct Summary {
    pub study_id: i64,
    pub rows: Vec<Row>,
    /// The strategy's incumbent at the end.
    pub incumbent: Option<Incumbent>,
    /// Its Monte Carlo estimate.
    pub mc: Option<McEstimate>,
    /// The CSV written.
    pub out: PathBuf,
}

/// The true quality of a trial for the Monte Carlo estimate: 0 for a collision.
pub fn true_quality(sim: &Simulator, unit: &[f64], seed: u64) -> f64 {
    true_quality_of(&sim.observe_unit(unit, seed))
}

/// An observation's true quality (module doc): a collision counts as 0, no penalty.
fn true_quality_of(o: &Observation) -> f64 {
    if o.collision { 0.0 } else { o.quality }
}

/// The Monte Carlo seed of an incumbent: from the study seed and the point itself, not the
/// trial's id, which depends on how studies sharing a server interleave; so an experiment's
/// estimates are the same however its runs were scheduled.
pub fn mc_seed(seed: u64, unit: &[f64]) -> u64 {
    unit.iter()
        .fold(mix(seed, TAG_MC), |h, v| mix(h, v.to_bits()))
}

/// [`MC_SAMPLES`] samples of the true quality at `x + N(0, MC_SIGMA^2 I)` (not clamped to the
/// unit cube); the draws depend only on `seed`.
pub fn monte_carlo(sim: &Simulator, x: &[f64], seed: u64) -> McEstimate {
    monte_carlo_samples(sim, x, seed, MC_SAMPLES)
}

/// As [`monte_carlo`], with `samples` samples.
pub fn monte_carlo_samples(sim: &Simulator, x: &[f64], seed: u64, samples: usize) -> McEstimate {
    let mut g = SplitMix64::new(seed);
    let points: Vec<(Vec<f64>, u64)> = (0..samples)
        .map(|_| {
            let p = x.iter().map(|&v| v + MC_SIGMA * g.normal()).collect();
            (p, g.next_u64())
        })
        .collect();
    let outcomes: Vec<(f64, bool)> = points
        .par_iter()
        .map(|(p, s)| {
            let o = sim.observe_unit(p, *s);
            (true_quality_of(&o), o.collision)
        })
        .collect();
    let n = outcomes.len() as f64;
    let mean = outcomes.iter().map(|(q, _)| q).sum::<f64>() / n;
    let var = outcomes
        .iter()
        .map(|(q, _)| (q - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0);
    McEstimate {
        mean,
        std: var.sqrt(),
        collisions: outcomes.iter().filter(|(_, c)| *c).count(),
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v}")).unwrap_or_default()
}

/// A run's CSV, written row by row as the trials are told into `OUT.csv.partial` (each row
/// flushed, so that a run that dies keeps every row it had), which [`CsvWriter::finish`]
/// renames to `OUT.csv`: a complete file is never confused with one cut short. A run that
/// joins a study continues the partial file a run before it left.
pub struct CsvWriter {
    path: PathBuf,
    partial: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl CsvWriter {
    /// Starts the CSV of `path` with its header, or, with `continued`, goes on with the rows
    /// of its partial file when there is one.
    pub fn create(path: &Path, continued: bool) -> Result<Self> {
        let partial = path.with_extension("csv.partial");
        let goes_on = continued && partial.exists();
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(goes_on)
            .truncate(!goes_on)
            .open(&partial)
            .with_context(|| format!("creating {}", partial.display()))?;
        let mut writer = Self {
            path: path.to_path_buf(),
            partial,
            file: std::io::BufWriter::new(file),
        };
        if !goes_on {
            writeln!(writer.file, "{CSV_HEADER}")?;
            writer.file.flush()?;
        }
        Ok(writer)
    }

    /// Appends one row.
    pub fn push(&mut self, r: &Row) -> Result<()> {
        let inc = r.incumbent_offset;
        writeln!(
            self.file,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.iteration,
            r.trial_id,
            wire_name(&r.origin),
            r.offset.dx,
            r.offset.dy,
            r.offset.dz,
            r.outcome,
            opt(r.target),
            r.incumbent_trial_id
                .map(|i| i.to_string())
                .unwrap_or_default(),
            opt(inc.map(|o| o.dx)),
            opt(inc.map(|o| o.dy)),
            opt(inc.map(|o| o.dz)),
            opt(r.incumbent_value),
            opt(r.mc.map(|m| m.mean)),
            opt(r.mc.map(|m| m.std)),
        )?;
        self.file.flush()?;
        Ok(())
    }

    /// Syncs the rows to disk and gives the file its name.
    pub fn finish(self) -> Result<()> {
        self.file.into_inner()?.sync_all()?;
        std::fs::rename(&self.partial, &self.path)
            .with_context(|| format!("writing {}", self.path.display()))?;
        Ok(())
    }
}

/// A progress bar for one run of `total` trials (hidden when `quiet`).
pub fn progress_bar(total: u64, quiet: bool) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} (eta {eta}) {msg}",
        )
        .expect("a valid template"),
    );
    bar
}

/// Creates the study `args` describes.
fn create_study(client: &Client, args: &Args, sim: &Simulator) -> Result<Study> {
    if args.init + args.iterations == 0 {
        bail!("nothing to do: --init and --iterations are both 0");
    }
    let parameters = grasp_parameters(sim, args.dims);
    let mut metadata = serde_json::json!({
        "client": "grasp-sim optimize",
        "object": args.object,
        "dims": args.dims,
        "measure": args.measure,
    });
    if args.dims != 3 {
        metadata["dz"] = serde_json::json!(sim.z_2d());
    }
    let create = StudyCreate {
        strategy: Some(args.strategy),
        initial_design: Some(args.init),
        budget: Some(args.init + args.iterations),
        collision_penalty: Some(CollisionPenalty {
            enabled: Some(args.penalty == OnOff::On),
            ..CollisionPenalty::default()
        }),
        hyperparameters: match args.hyperparameters {
            HyperArg::Mcmc => None,
            HyperArg::Map => Some(Hyperparameters::Map {}),
        },
        seed: Some(args.seed),
        metadata: Some(metadata),
        ..StudyCreate::new(format!("grasp-sim {}", args.run_name()), parameters)
    };
    let create = args.engine.apply(create);
    Ok(client.block(client.api().create_study(&create))?)
}

/// The parameters of a grasp study on `sim` in `dims` (2 or 3) dimensions: the hand's offsets
/// dx, dy (and dz) over the simulator's search box, in mm.
fn grasp_parameters(sim: &Simulator, dims: u8) -> Vec<ParameterSpec> {
    let b = sim.bounds();
    let axis = |name: &str, r: [f64; 2]| ParameterSpec {
        name: name.into(),
        low: r[0],
        high: r[1],
    };
    let mut parameters = vec![axis("dx", b.x), axis("dy", b.y)];
    if dims == 3 {
        parameters.push(axis("dz", b.z));
    }
    parameters
}

/// A simulator of `object` reporting `measure`.
pub fn simulator(object: ObjectKind, measure: Measure) -> Simulator {
    Simulator::with_config(
        object,
        SimConfig {
            measure,
            ..SimConfig::default()
        },
    )
}

/// The simulator of a study made by `grasp-sim optimize` (object and measure from its
/// metadata), else the one `args` names.
fn study_simulator(study: &Study, args: &Args) -> Result<Simulator> {
    let field = |key: &str| study.metadata.get(key).and_then(|v| v.as_str());
    let object = match field("object") {
        Some(name) => name
            .parse()
            .map_err(|e| anyhow::anyhow!("study {}: object {name:?}: {e}", study.id))?,
        None => args.object,
    };
    let measure = match field("measure") {
        Some(m) => serde_json::from_value(serde_json::json!(m))
            .with_context(|| format!("study {}: measure {m:?}", study.id))?,
        None => args.measure,
    };
    let sim = simulator(object, measure);
    // The server's unit points are mapped onto the simulator's box: a study over other
    // parameters would be simulated at poses it never handed out.
    let dims = match study.parameters.len() {
        3 => 3,
        _ => 2,
    };
    let expected = grasp_parameters(&sim, dims);
    if study.parameters != expected {
        let show = |ps: &[ParameterSpec]| {
            ps.iter()
                .map(|p| format!("{} in [{}, {}]", p.name, p.low, p.high))
                .collect::<Vec<_>>()
                .join(", ")
        };
        bail!(
            "study {} is not a grasp study of the {object}: its parameters are {}; grasp-sim \
             simulates {} (mm) for it",
            study.id,
            show(&study.parameters),
            show(&expected)
        );
    }
    Ok(sim)
}

/// Runs one optimisation against the server and writes its CSV, with its own progress bar.
pub fn run(args: &Args) -> Result<Summary> {
    let bar = progress_bar(0, args.quiet);
    let summary = run_on(args, None, &bar)?;
    bar.finish();
    Ok(summary)
}

/// As [`run`], advancing `bar` by one per tell (its length is set when it is 0); a new study
/// is simulated by `shared` when given: the simulator of `args.object` and `args.measure`, one
/// that several runs share (with its bounds, its 2-D plane and its memo,
/// [`Simulator::with_memo`]). A joined study (`args.study`) is simulated as its metadata says.
pub fn run_on(args: &Args, shared: Option<&Simulator>, bar: &ProgressBar) -> Result<Summary> {
    let client = Client::new(&args.server)?;
    let own;
    let (study, sim) = match args.study {
        Some(id) => {
            let study = client.block(client.api().study(id))?;
            own = study_simulator(&study, args)?;
            (study, &own)
        }
        None => {
            let sim = match shared {
                Some(sim) => sim,
                None => {
                    own = simulator(args.object, args.measure);
                    &own
                }
            };
            (create_study(&client, args, sim)?, sim)
        }
    };
    let sid = study.id;
    let seed = study.settings.seed;
    // A third of the lease, so that two lost heartbeats still leave the trial held.
    let heartbeat_every =
        Duration::from_secs_f64(f64::from(study.settings.lease_seconds.max(1)) / 3.0);
    let strategy = study.settings.strategy;
    // This process's share: the whole budget for a new study; for a joined one, what is left
    // (others may take part of it), or --init + --iterations when it has no budget.
    let limit = match (args.study, study.progress.budget_left) {
        (Some(_), Some(left)) => left,
        _ => u64::from(args.init + args.iterations),
    };
    if bar.length() == Some(0) {
        bar.set_length(limit);
    }
    if !args.quiet {
        bar.set_message(format!("study {sid}"));
    }
    let client_id = args
        .client_id
        .clone()
        .unwrap_or_else(|| format!("grasp-sim-{}-{}", std::process::id(), args.seed));

    let out = args.out_path();
    let mut csv = CsvWriter::create(&out, args.study.is_some())?;
    let mut rows = Vec::with_capacity(limit as usize);
    let mut incumbent: Option<Incumbent> = None;
    let mut estimates: HashMap<i64, McEstimate> = HashMap::new();
    for iteration in 1..=limit as u32 {
        let request = AskRequest {
            count: 1,
            client_id: Some(client_id.clone()),
        };
        let ask = match client.block(client.api().ask(sid, &request)) {
            Ok(a) => a,
            // Another client took the rest of a shared study's budget.
            Err(e) if args.study.is_some() && e.kind() == Some("budget-exhausted") => break,
            Err(e) => return Err(e.into()),
        };
        let Some(trial) = ask.trials.into_iter().next() else {
            bail!("ask on study {sid} handed out no trial at iteration {iteration}");
        };
        let offset = sim.offset_from_unit(&trial.unit);
        let o = client.heartbeating(sid, trial.id, heartbeat_every, || {
            sim.observe(offset, mix(seed ^ TAG_TRIAL, trial.id as u64))
        });
        let (outcome, kind) = if o.collision {
            (
                Outcome::Collision {
                    contacts: o.n_j as u32,
                },
                "collision",
            )
        } else {
            (Outcome::Quality { value: o.quality }, "quality")
        };
        let told = client.block(client.api().tell(sid, trial.id, outcome))?;
        let best = client.block(client.api().best(sid))?;
        let now = match strategy {
            Strategy::Ubo => best.unscented,
            Strategy::Bo => best.observed,
        };
        // Sampled once per incumbent: the estimate depends only on its point and the seed.
        let mc = now.as_ref().map(|i| {
            *estimates
                .entry(i.trial_id)
                .or_insert_with(|| monte_carlo(sim, &i.unit, mc_seed(seed, &i.unit)))
        });
        incumbent = now;
        let row = Row {
            iteration,
            trial_id: trial.id,
            origin: trial.origin,
            offset,
            outcome: kind,
            target: told.target,
            incumbent_trial_id: incumbent.as_ref().map(|i| i.trial_id),
            incumbent_offset: incumbent.as_ref().map(|i| sim.offset_from_unit(&i.unit)),
            incumbent_value: incumbent.as_ref().map(|i| i.value),
            mc,
        };
        csv.push(&row)?;
        rows.push(row);
        if let (Some(i), Some(m), false) = (&incumbent, mc, args.quiet) {
            bar.set_message(format!(
                "best trial {} value {:.4}, MC {:.4} +- {:.4}",
                i.trial_id, i.value, m.mean, m.std
            ));
        }
        bar.inc(1);
    }

    csv.finish()?;
    Ok(Summary {
        study_id: sid,
        mc: rows.last().and_then(|r| r.mc),
        rows,
        incumbent,
        out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each row is on disk once pushed (a run that dies keeps it), and the CSV has its name
    /// only once finished.
    #[test]
    fn the_csv_grows_row_by_row_and_is_named_when_finished() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run.csv");
        let partial = dir.path().join("run.csv.partial");
        let mut csv = CsvWriter::create(&out, false).unwrap();
        let row = |iteration| Row {
            iteration,
            trial_id: i64::from(iteration),
            origin: TrialOrigin::InitialDesign,
            offset: Offset::new(1.0, 2.0, 3.0),
            outcome: "quality",
            target: Some(0.5),
            incumbent_trial_id: None,
            incumbent_offset: None,
            incumbent_value: None,
            mc: None,
        };
        for iteration in 1..=2 {
            csv.push(&row(iteration)).unwrap();
            let text = std::fs::read_to_string(&partial).unwrap();
            assert_eq!(text.lines().count(), 1 + iteration as usize, "{text}");
            assert!(!out.exists());
        }
        csv.finish().unwrap();
        assert!(!partial.exists());
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text.lines().next(), Some(CSV_HEADER));
        assert!(
            text.lines()
                .nth(2)
                .unwrap()
                .starts_with("2,2,initial_design,1,2,3,quality,0.5,")
        );
        // A run that joins the study again after one died goes on with its rows.
        let mut died = CsvWriter::create(&out, false).unwrap();
        died.push(&row(1)).unwrap();
        drop(died);
        let mut again = CsvWriter::create(&out, true).unwrap();
        again.push(&row(2)).unwrap();
        again.finish().unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text.lines().count(), 3, "{text}");
        assert_eq!(text.matches("iteration").count(), 1, "{text}");
    }

    /// The options replace only the settings they name; `--paper` sets the paper's three and
    /// the single options override it.
    #[test]
    fn engine_options_override_only_what_they_name() {
        let create = StudyCreate {
            collision_penalty: Some(CollisionPenalty {
                enabled: Some(true),
                ..CollisionPenalty::default()
            }),
            ..StudyCreate::new("s", Vec::new())
        };
        assert_eq!(EngineOptions::default().apply(create.clone()), create);

        let options = EngineOptions {
            paper: true,
            sigma_point_k: Some(0.0),
            min_separation: Some(1.0),
            ..EngineOptions::default()
        };
        let applied = options.apply(create.clone());
        let penalty = applied.collision_penalty.expect("a penalty");
        assert_eq!(
            (penalty.enabled, penalty.scale),
            (Some(true), Some(PenaltyScale::Absolute))
        );
        assert_eq!(applied.sigma_point_k, Some(0.0));
        assert_eq!(applied.min_separation, Some(1.0));
        assert_eq!(applied.prior_mean_depth, Some(0.0));
        assert_eq!(applied.stagnation_jump, None);
    }
}
