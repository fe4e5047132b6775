//! `grasp-sim demo`: the product's point in one command. Starts a ubo server in-process and runs
//! the paper's set-up twice on one object and seed, over HTTP with a progress bar: 3-D UBO with
//! the collision penalty, and 3-D BO with the penalty, from the same Latin hypercube (20 trials,
//! then 140 model-based ones each, MCMC hyperparameters). It prints the two final grasps side by
//! side (nominal quality, Monte Carlo mean and std of the true quality under the arm's error,
//! how many of those samples collided) and how each run spent its trials, and writes one picture
//! with both grasps and one convergence plot with both runs.
//!
//! The default object is the mug: the hardest of the three (the lowest qualities, the most
//! collisions, good grasps in a narrow band between the handle and the rim), the one where a
//! grasp that ignores the arm's error is most likely to fail, so where robustness shows most.

use std::path::PathBuf;

use anyhow::{Context, Result};
use plotters::style::RGBColor;

use crate::experiment::plot::{Band, Panel, figure};
use crate::experiment::shares::TrialShares;
use crate::optimize::{self, EngineOptions, McEstimate, OnOff, Summary};
use crate::server::Server;
use crate::{Measure, ObjectKind, Simulator};
use ubo_client::wire::Strategy;

/// The options of `grasp-sim demo`.
#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Output directory for the runs' CSVs, best-grasps.png and convergence.png.
    #[arg(long, default_value = "ubo-demo")]
    pub out: PathBuf,
    /// Object: glass, bottle or mug.
    #[arg(long, default_value = "mug")]
    pub object: ObjectKind,
    /// Seed of both studies (so both start from the same initial design).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The quality: volume (the paper's Sec. 4, default) or epsilon.
    #[arg(long, value_enum, default_value = "volume")]
    pub measure: Measure,
    /// Model-based trials after the 20 initial ones.
    #[arg(long, default_value_t = 140)]
    pub iterations: u32,
    /// Base URL of a running ubo server; without it, one is started in-process.
    #[arg(long)]
    pub server: Option<String>,
    #[command(flatten)]
    pub engine: EngineOptions,
}

/// One of the demo's two runs.
pub struct DemoRun {
    pub label: &'static str,
    pub summary: Summary,
    pub shares: TrialShares,
}

/// What the demo produced.
pub struct Demo {
    pub runs: Vec<DemoRun>,
    pub picture: PathBuf,
    pub plot: PathBuf,
    pub seconds: f64,
}

/// The two runs: (label, strategy, CSV name).
const RUNS: [(&str, Strategy, &str); 2] = [
    ("3D UBO CP", Strategy::Ubo, "ubo.csv"),
    ("3D BO CP", Strategy::Bo, "bo.csv"),
];

/// Runs the demo.
pub fn run(args: &Args) -> Result<Demo> {
    let start = std::time::Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let db = tempfile::tempdir().context("a directory for the demo's database")?;
    let server = Server::at_or_local(args.server.as_deref(), &db.path().join("ubo.db"))?;
    // One simulator for both runs and the picture: its bounds are found once, and the trials
    // the two runs share (their initial design, the Monte Carlo samples of an incumbent they
    // share) are simulated once, from its memo the same bits (`Simulator::with_memo`).
    let sim = optimize::simulator(args.object, args.measure).with_memo();
    let mut runs = Vec::new();
    for (label, strategy, csv) in RUNS {
        eprintln!("{label} on the {}:", args.object);
        let run = optimize::Args {
            object: args.object,
            strategy,
            dims: 3,
            penalty: OnOff::On,
            seed: args.seed,
            iterations: args.iterations,
            measure: args.measure,
            engine: args.engine.clone(),
            out: Some(args.out.join(csv)),
            ..optimize::Args::new(server.base())
        };
        let bar = optimize::progress_bar(0, run.quiet);
        let summary = optimize::run_on(&run, Some(&sim), &bar)?;
        bar.finish();
        let trials: Vec<_> = summary
            .rows
            .iter()
            .map(|r| (sim.unit_from_offset(r.offset, 3), r.origin))
            .collect();
        runs.push(DemoRun {
            label,
            shares: TrialShares::of(&trials),
            summary,
        });
    }
    server.stop()?;

    let picture = args.out.join("best-grasps.png");
    let plot = args.out.join("convergence.png");
    let grasps: Vec<(String, crate::TrialOutcome)> = runs
        .iter()
        .filter_map(|r| {
            let inc = r.summary.incumbent.as_ref()?;
            let outcome = sim.trial(sim.offset_from_unit(&inc.unit), 0);
            Some((
                format!("{} final grasp (trial {})", r.label, inc.trial_id),
                outcome,
            ))
        })
        .collect();
    let refs: Vec<(String, &crate::TrialOutcome)> =
        grasps.iter().map(|(l, o)| (l.clone(), o)).collect();
    crate::render::render_grasps(&sim, &refs, &picture)?;
    convergence_plot(&runs, &plot, args.object)?;
    Ok(Demo {
        runs,
        picture,
        plot,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The two final grasps side by side, and how each run spent its trials.
pub fn table(demo: &Demo, sim: &Simulator) -> String {
    let mut rows: Vec<(String, Vec<String>)> = Vec::new();
    let mut add = |name: &str, cells: Vec<String>| rows.push((name.to_owned(), cells));
    let column = |f: &dyn Fn(&DemoRun) -> String| demo.runs.iter().map(f).collect::<Vec<_>>();
    add("", column(&|r| r.label.to_owned()));
    add(
        "final grasp",
        column(&|r| match &r.summary.incumbent {
            Some(i) => format!("trial {} ({})", i.trial_id, origin_of(r, i.trial_id)),
            None => "none".into(),
        }),
    );
    add(
        "offset (mm)",
        column(&|r| match &r.summary.incumbent {
            Some(i) => {
                let o = sim.offset_from_unit(&i.unit);
                format!("{:.1}, {:.1}, {:.1}", o.dx, o.dy, o.dz)
            }
            None => "-".into(),
        }),
    );
    add(
        "nominal quality",
        column(&|r| match &r.summary.incumbent {
            Some(i) => format!("{:.4}", i.target),
            None => "-".into(),
        }),
    );
    let mc = |f: fn(&McEstimate) -> String| {
        column(&|r: &DemoRun| r.summary.mc.as_ref().map_or("-".into(), f))
    };
    add(
        "MC true quality (10 samples)",
        mc(|m| format!("{:.4} ± {:.4}", m.mean, m.std)),
    );
    add(
        "MC samples that collide",
        mc(|m| format!("{} of {}", m.collisions, optimize::MC_SAMPLES)),
    );
    add(
        "trials that collided",
        column(&|r| {
            let n = r
                .summary
                .rows
                .iter()
                .filter(|x| x.outcome == "collision")
                .count();
            format!("{n} of {}", r.summary.rows.len())
        }),
    );
    let share = |f: fn(&TrialShares) -> usize| {
        column(&|r: &DemoRun| format!("{:.0} %", 100.0 * r.shares.share(f(&r.shares))))
    };
    add("model-based on the boundary", share(|s| s.boundary));
    add("model-based exact repeats", share(|s| s.exact_repeats));
    add("model-based near repeats", share(|s| s.near_repeats));
    add("random jumps", share(|s| s.random_jumps));
    let width = rows.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
    let cell = rows
        .iter()
        .flat_map(|(_, c)| c.iter().map(String::len))
        .max()
        .unwrap_or(0);
    rows.iter()
        .map(|(name, cells)| {
            let cells: Vec<String> = cells.iter().map(|c| format!("{c:<cell$}")).collect();
            format!("{name:<width$}   {}\n", cells.join("   "))
                .trim_end()
                .to_owned()
                + "\n"
        })
        .collect()
}

/// The origin of trial `id` of a run, as the API names it.
fn origin_of(run: &DemoRun, id: i64) -> String {
    run.summary
        .rows
        .iter()
        .find(|r| r.trial_id == id)
        .map_or("?".to_owned(), |r| optimize::wire_name(&r.origin))
}

/// Two panels: each run's incumbent MC mean (band: ± the MC std) per iteration; each trial's
/// model target per iteration (collisions negative).
fn convergence_plot(runs: &[DemoRun], path: &std::path::Path, object: ObjectKind) -> Result<()> {
    const COLORS: [RGBColor; 2] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];
    let nan = f64::NAN;
    let mut incumbent = Vec::new();
    let mut targets = Vec::new();
    for (r, color) in runs.iter().zip(COLORS) {
        let rows = &r.summary.rows;
        let mean: Vec<f64> = rows.iter().map(|x| x.mc.map_or(nan, |m| m.mean)).collect();
        let std: Vec<f64> = rows.iter().map(|x| x.mc.map_or(nan, |m| m.std)).collect();
        incumbent.push(Band {
            label: format!(
                "{}: MC mean of the incumbent's true quality (band: ± MC std)",
                r.label
            ),
            color,
            lo: mean.iter().zip(&std).map(|(m, s)| m - s).collect(),
            hi: mean.iter().zip(&std).map(|(m, s)| m + s).collect(),
            mean,
        });
        let target: Vec<f64> = rows.iter().map(|x| x.target.unwrap_or(nan)).collect();
        targets.push(Band {
            label: format!("{}: trial target", r.label),
            color,
            lo: target.clone(),
            hi: target.clone(),
            mean: target,
        });
    }
    let panels = [
        Panel {
            title: format!("{object}: incumbent"),
            y_label: "true quality under the input noise".into(),
            bands: incumbent,
        },
        Panel {
            title: format!("{object}: every trial"),
            y_label: "model target (collision < 0)".into(),
            bands: targets,
        },
    ];
    figure(
        path,
        &format!("grasp-sim demo: 3D UBO CP and 3D BO CP on the {object}, same initial design"),
        &panels,
        2,
    )
}
