//! `grasp-sim optimize`: the simulator as an HTTP client of a ubo server.
//!
//! Creates a study over the grasp offset (`dx`, `dy` and, in 3-D, `dz`, in mm within
//! [`Simulator::bounds`]; 2-D runs fix `dz` at [`Simulator::z_2d`]), then loops ask ->
//! simulate -> tell over real HTTP requests. After each tell it reads the study's best trial
//! (the unscented incumbent for UBO, the observed one for BO) and, each time that incumbent
//! changes, draws [`MC_SAMPLES`] Monte Carlo samples of the true quality (a collision counts as
//! quality 0, no penalty) at `x_opt + N(0, MC_SIGMA^2 I)` in the unit cube (clamped to
//! `[0, 1]`), recording their mean and standard deviation on every CSV row from then on.
//!
//! Only the server's public client types ([`ubo::wire`]) are used.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;
use ubo::wire::{
    AskRequest, AskResponse, Best, CollisionPenalty, Hyperparameters, Incumbent, Outcome,
    ParameterSpec, Problem, Progress, Strategy, Study, StudyCreate, TellRequest, Trial,
};

use crate::rng::{SplitMix64, mix};
use crate::{ObjectKind, Simulator};

/// Monte Carlo samples of the true quality per incumbent.
pub const MC_SAMPLES: usize = 10;
/// Standard deviation of the Monte Carlo perturbation, unit-cube units (the paper's sigma_x).
pub const MC_SIGMA: f64 = 0.03;
/// The collision penalty's lambda (the paper's).
pub const PENALTY_LAMBDA: f64 = 0.1;

/// Stream tags of the run seed.
const TAG_TRIAL: u64 = 0x7431;
const TAG_MC: u64 = 0x4d43;

/// Acquisition and incumbent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StrategyArg {
    /// Unscented expected improvement, unscented incumbent.
    Ubo,
    /// Plain expected improvement, best observed incumbent.
    Bo,
}

/// A switch given as `on` or `off`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// How the server chooses the kernel hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum HyperArg {
    /// Marginalised by MCMC with the engine's defaults (the paper's).
    Mcmc,
    /// The posterior mode (fast; for tests and quick looks).
    Map,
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
    #[arg(long, value_enum, default_value = "ubo")]
    pub strategy: StrategyArg,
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
    /// Kernel hyperparameters: mcmc (default, the paper's) or map.
    #[arg(long, value_enum, default_value = "mcmc")]
    pub hyperparameters: HyperArg,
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
            strategy: StrategyArg::Ubo,
            dims: 3,
            penalty: OnOff::On,
            init: 20,
            iterations: 140,
            seed: 0,
            hyperparameters: HyperArg::Mcmc,
            out: None,
            quiet: false,
        }
    }

    fn strategy(&self) -> Strategy {
        match self.strategy {
            StrategyArg::Ubo => Strategy::Ubo,
            StrategyArg::Bo => Strategy::Bo,
        }
    }

    fn out_path(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!(
                "{}-{}-{}d-{}-seed{}.csv",
                self.object,
                self.strategy_name(),
                self.dims,
                if self.penalty == OnOff::On {
                    "cp"
                } else {
                    "nocp"
                },
                self.seed
            ))
        })
    }

    fn strategy_name(&self) -> &'static str {
        match self.strategy {
            StrategyArg::Ubo => "ubo",
            StrategyArg::Bo => "bo",
        }
    }
}

/// Monte Carlo estimate of the true quality around an incumbent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct McEstimate {
    pub mean: f64,
    /// Sample standard deviation (n - 1).
    pub std: f64,
}

/// One CSV row: the state of the run after one tell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// 1-based.
    pub iteration: u32,
    pub trial_id: i64,
    /// `quality` or `collision`.
    pub outcome: &'static str,
    /// The trial's model target as the server computed it.
    pub target: Option<f64>,
    pub incumbent_trial_id: Option<i64>,
    pub incumbent_value: Option<f64>,
    pub mc: Option<McEstimate>,
}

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

/// A small blocking client of the ubo API.
pub struct Client {
    http: reqwest::blocking::Client,
    base: String,
}

impl Client {
    /// A client of the server at `base` (scheme, host and port).
    pub fn new(base: &str) -> Result<Self> {
        let http = reqwest::blocking::Client::builder()
            // a model-based ask with MCMC can take a while
            .timeout(Duration::from_secs(600))
            .build()?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_owned(),
        })
    }

    /// GET `path`, decoded.
    pub fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T> {
        let r = self.http.get(format!("{}{path}", self.base)).send();
        decode("GET", path, r)
    }

    /// POST `body` to `path`, decoded.
    pub fn post<B: Serialize, T: DeserializeOwned>(&self, path: &str, body: &B) -> Result<T> {
        let r = self
            .http
            .post(format!("{}{path}", self.base))
            .json(body)
            .send();
        decode("POST", path, r)
    }

    /// The study's progress counts.
    pub fn progress(&self, study: i64) -> Result<Progress> {
        self.get(&format!("/v1/studies/{study}/progress"))
    }
}

/// The body of a successful response, or an error with the problem's detail.
fn decode<T: DeserializeOwned>(
    method: &str,
    path: &str,
    r: reqwest::Result<reqwest::blocking::Response>,
) -> Result<T> {
    let r = r.with_context(|| format!("{method} {path}"))?;
    let status = r.status();
    let text = r
        .text()
        .with_context(|| format!("{method} {path}: reading the body"))?;
    if !status.is_success() {
        match serde_json::from_str::<Problem>(&text) {
            Ok(p) => {
                let mut msg = format!("{method} {path}: {status}: {}", p.detail);
                for e in &p.errors {
                    msg.push_str(&format!("\n  {}: {}", e.pointer, e.detail));
                }
                bail!(msg)
            }
            Err(_) => bail!("{method} {path}: {status}: {text}"),
        }
    }
    serde_json::from_str(&text).with_context(|| format!("{method} {path}: bad body {text}"))
}

/// The true quality of a trial for the Monte Carlo estimate: 0 for a collision.
fn true_quality(sim: &Simulator, unit: &[f64], seed: u64) -> f64 {
    let o = sim.trial_unit(unit, seed);
    if o.collision { 0.0 } else { o.quality }
}

/// [`MC_SAMPLES`] samples of the true quality at `x + N(0, MC_SIGMA^2 I)`, clamped to the unit
/// cube; the draws depend only on `seed` and `x`'s trial.
pub fn monte_carlo(sim: &Simulator, x: &[f64], seed: u64) -> McEstimate {
    let mut g = SplitMix64::new(seed);
    let points: Vec<(Vec<f64>, u64)> = (0..MC_SAMPLES)
        .map(|_| {
            let p = x
                .iter()
                .map(|&v| (v + MC_SIGMA * g.normal()).clamp(0.0, 1.0))
                .collect();
            (p, g.next_u64())
        })
        .collect();
    let q: Vec<f64> = points
        .par_iter()
        .map(|(p, s)| true_quality(sim, p, *s))
        .collect();
    let n = q.len() as f64;
    let mean = q.iter().sum::<f64>() / n;
    let var = q.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    McEstimate {
        mean,
        std: var.sqrt(),
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v}")).unwrap_or_default()
}

fn write_csv(path: &PathBuf, rows: &[Row]) -> Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(
        f,
        "iteration,trial_id,outcome,target,incumbent_trial_id,incumbent_value,mc_mean,mc_std"
    )?;
    for r in rows {
        writeln!(
            f,
            "{},{},{},{},{},{},{},{}",
            r.iteration,
            r.trial_id,
            r.outcome,
            opt(r.target),
            r.incumbent_trial_id
                .map(|i| i.to_string())
                .unwrap_or_default(),
            opt(r.incumbent_value),
            opt(r.mc.map(|m| m.mean)),
            opt(r.mc.map(|m| m.std)),
        )?;
    }
    f.flush()?;
    Ok(())
}

/// Runs one optimisation against the server and writes its CSV.
pub fn run(args: &Args) -> Result<Summary> {
    if args.init + args.iterations == 0 {
        bail!("nothing to do: --init and --iterations are both 0");
    }
    let client = Client::new(&args.server)?;
    let sim = Simulator::new(args.object);
    let b = sim.bounds();
    let mut parameters = vec![
        ParameterSpec {
            name: "dx".into(),
            low: b.x[0],
            high: b.x[1],
        },
        ParameterSpec {
            name: "dy".into(),
            low: b.y[0],
            high: b.y[1],
        },
    ];
    let mut metadata = serde_json::json!({
        "client": "grasp-sim optimize",
        "object": args.object,
        "dims": args.dims,
    });
    if args.dims == 3 {
        parameters.push(ParameterSpec {
            name: "dz".into(),
            low: b.z[0],
            high: b.z[1],
        });
    } else {
        metadata["dz"] = serde_json::json!(sim.z_2d());
    }
    let total = args.init + args.iterations;
    let create = StudyCreate {
        name: format!(
            "grasp-sim {} {} {}d {} seed {}",
            args.object,
            args.strategy_name(),
            args.dims,
            if args.penalty == OnOff::On {
                "cp"
            } else {
                "nocp"
            },
            args.seed
        ),
        parameters,
        strategy: args.strategy(),
        input_noise: None,
        sigma_point_k: None,
        initial_design: Some(args.init),
        budget: Some(total),
        collision_penalty: Some(CollisionPenalty {
            enabled: args.penalty == OnOff::On,
            lambda: PENALTY_LAMBDA,
        }),
        observation_noise: None,
        hyperparameters: match args.hyperparameters {
            HyperArg::Mcmc => None,
            HyperArg::Map => Some(Hyperparameters::Map),
        },
        seed: Some(args.seed),
        metadata: Some(metadata),
    };
    let study: Study = client.post("/v1/studies", &create)?;
    let sid = study.id;
    let client_id = format!("grasp-sim-{}-{}", std::process::id(), args.seed);

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} (eta {eta}) {msg}",
        )
        .expect("a valid template"),
    );
    bar.set_message(format!("study {sid}"));

    let mut rows = Vec::with_capacity(total as usize);
    let mut incumbent: Option<Incumbent> = None;
    let mut mc: Option<McEstimate> = None;
    for iteration in 1..=total {
        let ask: AskResponse = client.post(
            &format!("/v1/studies/{sid}/ask"),
            &AskRequest {
                count: 1,
                client_id: Some(client_id.clone()),
            },
        )?;
        let Some(trial) = ask.trials.into_iter().next() else {
            bail!("ask on study {sid} handed out no trial at iteration {iteration}");
        };
        let o = sim.trial_unit(&trial.unit, mix(args.seed ^ TAG_TRIAL, trial.id as u64));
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
        let told: Trial = client.post(
            &format!("/v1/studies/{sid}/trials/{}/tell", trial.id),
            &TellRequest { outcome },
        )?;
        let best: Best = client.get(&format!("/v1/studies/{sid}/best"))?;
        let now = match args.strategy {
            StrategyArg::Ubo => best.unscented,
            StrategyArg::Bo => best.observed,
        };
        let changed = now.as_ref().map(|i| i.trial_id) != incumbent.as_ref().map(|i| i.trial_id);
        if changed {
            mc = now
                .as_ref()
                .map(|i| monte_carlo(&sim, &i.unit, mix(args.seed ^ TAG_MC, i.trial_id as u64)));
        }
        incumbent = now;
        rows.push(Row {
            iteration,
            trial_id: trial.id,
            outcome: kind,
            target: told.target,
            incumbent_trial_id: incumbent.as_ref().map(|i| i.trial_id),
            incumbent_value: incumbent.as_ref().map(|i| i.value),
            mc,
        });
        if let (Some(i), Some(m)) = (&incumbent, mc) {
            bar.set_message(format!(
                "best trial {} value {:.4}, MC {:.4} +- {:.4}",
                i.trial_id, i.value, m.mean, m.std
            ));
        }
        bar.inc(1);
    }
    bar.finish();

    let out = args.out_path();
    write_csv(&out, &rows)?;
    Ok(Summary {
        study_id: sid,
        rows,
        incumbent,
        mc,
        out,
    })
}
