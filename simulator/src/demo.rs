//! `grasp-sim demo`: the whole product in one command. Starts a ubo server in-process, runs
//! one 3-D UBO study with the collision penalty on the mug (20 Latin hypercube + 140 UEI
//! trials, MCMC hyperparameters: the paper's set-up) over HTTP with a progress bar, prints the
//! best grasp, and writes its picture and the convergence plot.

use std::path::PathBuf;

use anyhow::{Context, Result};
use plotters::style::RGBColor;

use crate::experiment::plot::{Band, Panel, figure};
use crate::local_server::LocalServer;
use crate::optimize::{self, Summary};
use crate::{Measure, ObjectKind};

/// The options of `grasp-sim demo`.
#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Output directory for the run's CSV, best-grasp.png and convergence.png.
    #[arg(long, default_value = "ubo-demo")]
    pub out: PathBuf,
    /// Object: glass, bottle or mug.
    #[arg(long, default_value = "mug")]
    pub object: ObjectKind,
    /// Seed of the study.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The quality: volume (the paper's Sec. 4, default) or epsilon.
    #[arg(long, value_enum, default_value = "volume")]
    pub measure: Measure,
    /// Model-based trials after the 20 initial ones.
    #[arg(long, default_value_t = 140)]
    pub iterations: u32,
}

/// What the demo produced.
pub struct Demo {
    pub summary: Summary,
    pub picture: PathBuf,
    pub plot: PathBuf,
    pub seconds: f64,
}

/// Runs the demo.
pub fn run(args: &Args) -> Result<Demo> {
    let start = std::time::Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let db = tempfile::tempdir().context("a directory for the demo's database")?;
    let server = LocalServer::start(&db.path().join("ubo.db"))?;
    eprintln!("ubo server on {} (in-process)", server.base());
    let run = optimize::Args {
        object: args.object,
        seed: args.seed,
        iterations: args.iterations,
        measure: args.measure,
        out: Some(args.out.join("run.csv")),
        ..optimize::Args::new(server.base())
    };
    let summary = optimize::run(&run)?;
    server.stop()?;

    let sim = optimize::simulator(args.object, args.measure);
    let picture = args.out.join("best-grasp.png");
    let plot = args.out.join("convergence.png");
    if let Some(inc) = &summary.incumbent {
        let outcome = sim.trial(sim.offset_from_unit(&inc.unit), 0);
        crate::render::render_grasp(&sim, &outcome, &picture)?;
    }
    convergence_plot(&summary, &plot, args.object)?;
    Ok(Demo {
        summary,
        picture,
        plot,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Two panels: the incumbent's value and its MC mean (band: ± the MC std) per iteration; each
/// trial's model target (collisions negative).
fn convergence_plot(summary: &Summary, path: &std::path::Path, object: ObjectKind) -> Result<()> {
    let rows = &summary.rows;
    let nan = f64::NAN;
    let mc_mean: Vec<f64> = rows.iter().map(|r| r.mc.map_or(nan, |m| m.mean)).collect();
    let mc_std: Vec<f64> = rows.iter().map(|r| r.mc.map_or(nan, |m| m.std)).collect();
    let value: Vec<f64> = rows
        .iter()
        .map(|r| r.incumbent_value.unwrap_or(nan))
        .collect();
    let target: Vec<f64> = rows.iter().map(|r| r.target.unwrap_or(nan)).collect();
    let line = |label: &str, color: RGBColor, v: &[f64]| Band {
        label: label.to_owned(),
        color,
        mean: v.to_vec(),
        lo: v.to_vec(),
        hi: v.to_vec(),
    };
    let panels = [
        Panel {
            title: format!("{object}: incumbent"),
            y_label: "quality".into(),
            bands: vec![
                Band {
                    label: "MC mean of the true quality (band: ± MC std)".into(),
                    color: RGBColor(31, 119, 180),
                    lo: mc_mean.iter().zip(&mc_std).map(|(m, s)| m - s).collect(),
                    hi: mc_mean.iter().zip(&mc_std).map(|(m, s)| m + s).collect(),
                    mean: mc_mean.clone(),
                },
                line("optimiser's incumbent value", RGBColor(44, 160, 44), &value),
            ],
        },
        Panel {
            title: format!("{object}: every trial"),
            y_label: "model target (collision < 0)".into(),
            bands: vec![line("trial target", RGBColor(127, 127, 127), &target)],
        },
    ];
    figure(
        path,
        &format!(
            "grasp-sim demo: 3D UBO CP on the {object}, study {}",
            summary.study_id
        ),
        &panels,
        2,
    )
}
