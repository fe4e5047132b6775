//! `grasp-sim` command line: trial, render, scan, bench, bounds, optimize, experiment, demo.

use anyhow::Result;
use clap::{Parser, Subcommand};
use grasp_sim::{ConeModel, Measure, ObjectKind, Offset, SimConfig, Simulator};

#[derive(Parser)]
#[command(
    name = "grasp-sim",
    about = "iCub-like hand grasp simulator (Simox rules)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// One trial's pose and options.
#[derive(clap::Args, Clone)]
struct TrialArgs {
    /// dx,dy[,dz] in mm (object frame; dz = retreat from the facet).
    #[arg(long, allow_hyphen_values = true, default_value = "0,0,0")]
    offset: Offset,
    /// Seed of the optional noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run the rapier lift check after closing.
    #[arg(long)]
    lift: bool,
}

#[derive(clap::Args, Clone)]
struct Common {
    /// Object: glass, bottle or mug.
    #[arg(long, default_value = "glass")]
    object: ObjectKind,
    /// Friction cone: simox (45-degree quirk, default) or true.
    #[arg(long, value_enum, default_value = "simox")]
    cone: ConeModel,
    /// Bisect the last closing step (iterations).
    #[arg(long)]
    bisect: Option<u32>,
    /// Reported quality: volume (paper, default) or epsilon (Simox getGraspQuality).
    #[arg(long, value_enum, default_value = "volume")]
    measure: Measure,
    /// Additive seeded quality noise (standard deviation; paper 1e-4).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
}

/// A grid's points per axis: at least 2 (both ends of the range), at most 1000.
fn grid_size(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (2..=1000).contains(&n) => Ok(n),
        Ok(n) => Err(format!("{n} is not between 2 and 1000")),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite number of mm.
fn finite_mm(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number of mm")),
        Err(e) => Err(e.to_string()),
    }
}

impl Common {
    fn sim(&self, lift: bool) -> Simulator {
        let mut c = SimConfig::default();
        c.quality.cone = self.cone;
        c.close.bisect = self.bisect;
        c.noise = self.noise;
        c.measure = self.measure;
        c.lift = lift;
        Simulator::with_config(self.object, c)
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// One trial; prints the outcome as JSON.
    Trial {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        trial: TrialArgs,
    },
    /// Draws a trial's grasp in three orthographic views (PNG).
    Render {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        trial: TrialArgs,
        /// Output PNG.
        #[arg(long, default_value = "grasp.png")]
        out: std::path::PathBuf,
    },
    /// Quality over the x-y search plane at a fixed dz, collisions marked (PNG).
    Scan {
        #[command(flatten)]
        common: Common,
        /// The fixed retreat dz (mm); default: the object's 2-D plane.
        #[arg(long, value_parser = finite_mm)]
        z: Option<f64>,
        /// Grid columns (dx), 2 to 1000.
        #[arg(long, default_value_t = 41, value_parser = grid_size)]
        nx: usize,
        /// Grid rows (dy), 2 to 1000.
        #[arg(long, default_value_t = 41, value_parser = grid_size)]
        ny: usize,
        /// Output PNG.
        #[arg(long, default_value = "map.png")]
        out: std::path::PathBuf,
    },
    /// Trial cost (median, p95) per object over an n x n x n grid of offsets in the search
    /// box, and over an n x n grid in the 2-D plane.
    Bench {
        #[command(flatten)]
        common: Common,
        /// Grid points per axis, 2 to 1000.
        #[arg(long, default_value_t = 8, value_parser = grid_size)]
        n: usize,
        /// Only this object (default: all three).
        #[arg(long)]
        only: Option<ObjectKind>,
    },
    /// Search bounds and the 2-D plane of every object, as JSON.
    Bounds {
        #[command(flatten)]
        common: Common,
    },
    /// The robust maximum of the true quality under the input noise (max_x E[q(x + eps)],
    /// sigma 0.03 of the range): a grid, its best points re-evaluated by Monte Carlo; as JSON.
    Robust {
        #[command(flatten)]
        common: Common,
        /// 2 (the object's plane) or 3.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(2..=3))]
        dims: u8,
        /// Grid points per axis.
        #[arg(long, default_value_t = grasp_sim::experiment::robust::Effort::FULL.grid)]
        grid: usize,
        /// Grid points re-evaluated by Monte Carlo.
        #[arg(long, default_value_t = grasp_sim::experiment::robust::Effort::FULL.shortlist)]
        shortlist: usize,
        /// Monte Carlo samples per re-evaluated point.
        #[arg(long, default_value_t = grasp_sim::experiment::robust::Effort::FULL.samples)]
        samples: usize,
    },
    /// Optimises a grasp on a ubo server over HTTP (ask, simulate, tell), with Monte Carlo
    /// estimates of the incumbent's true quality; writes one CSV row per iteration.
    Optimize(grasp_sim::optimize::Args),
    /// The paper's experiments (Table 1, Figures 2-4, best grasps): four configurations on
    /// three objects, many runs each, against a ubo server (started in-process by default).
    Experiment(grasp_sim::experiment::Args),
    /// Starts a server, runs 3-D UBO and 3-D BO with the collision penalty on one object (the
    /// mug by default) from the same initial design, prints both final grasps side by side and
    /// writes one picture of both and one convergence plot of both runs.
    Demo(grasp_sim::demo::Args),
}

/// `study S: incumbent trial T (dx .., dy .. mm), value V; MC true quality M +- S`.
fn describe(s: &grasp_sim::optimize::Summary) -> String {
    match (&s.incumbent, s.mc) {
        (Some(i), Some(mc)) => {
            let params: Vec<String> = i
                .parameters
                .iter()
                .map(|(k, v)| format!("{k} {v:.2}"))
                .collect();
            format!(
                "study {}: incumbent trial {} ({} mm), value {:.4}; MC true quality {:.4} +- {:.4}",
                s.study_id,
                i.trial_id,
                params.join(", "),
                i.value,
                mc.mean,
                mc.std
            )
        }
        _ => format!("study {}: no incumbent", s.study_id),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Trial { common, trial } => {
            let sim = common.sim(trial.lift);
            let t = std::time::Instant::now();
            let out = sim.trial(trial.offset, trial.seed);
            eprintln!("trial took {:.2} ms", t.elapsed().as_secs_f64() * 1e3);
            println!("{}", serde_json::to_string_pretty(&out)?);
        }
        Cmd::Render { common, trial, out } => {
            let sim = common.sim(trial.lift);
            let o = sim.trial(trial.offset, trial.seed);
            grasp_sim::render::render_grasp(&sim, &o, &out)?;
            println!("{}", serde_json::to_string(&o)?);
            eprintln!("wrote {}", out.display());
        }
        Cmd::Scan {
            common,
            z,
            nx,
            ny,
            out,
        } => {
            let sim = common.sim(false);
            let dz = z.unwrap_or_else(|| sim.z_2d());
            let t = std::time::Instant::now();
            let s = grasp_sim::render::scan(&sim, dz, nx, ny);
            eprintln!(
                "{} trials in {:.1} s",
                s.outcomes.len(),
                t.elapsed().as_secs_f64()
            );
            if let Some(best) = s
                .outcomes
                .iter()
                .max_by(|a, b| a.quality.total_cmp(&b.quality))
            {
                eprintln!(
                    "best: dx {:.1} dy {:.1} dz {:.1} quality {:.4}; collisions {} of {}",
                    best.offset.dx,
                    best.offset.dy,
                    best.offset.dz,
                    best.quality,
                    s.outcomes.iter().filter(|o| o.collision).count(),
                    s.outcomes.len()
                );
            }
            grasp_sim::render::render_scan(&sim, &s, &out)?;
            eprintln!("wrote {}", out.display());
        }
        Cmd::Bench { common, n, only } => {
            let cfg = common.sim(false).config;
            println!(
                "| object | grid | trials | collisions | median ms | p95 ms | max ms | median ms (closed) | mean contacts | OWS ms |"
            );
            println!("|---|---|---|---|---|---|---|---|---|---|");
            for (kind, plane) in ObjectKind::ALL
                .into_iter()
                .flat_map(|k| [(k, false), (k, true)])
            {
                if only.is_some_and(|o| o != kind) {
                    continue;
                }
                let r = grasp_sim::bench::bench_object(kind, &cfg, n, plane);
                println!(
                    "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.0} |",
                    r.object,
                    r.grid,
                    r.trials,
                    r.collisions,
                    r.median_ms,
                    r.p95_ms,
                    r.max_ms,
                    r.median_closed_ms,
                    r.mean_contacts,
                    r.ows_ms
                );
            }
        }
        Cmd::Bounds { common } => {
            for kind in ObjectKind::ALL {
                let mut c = common.clone();
                c.object = kind;
                let sim = c.sim(false);
                let b = sim.bounds();
                println!(
                    "{}",
                    serde_json::json!({"object": kind, "bounds": b, "z_2d": sim.z_2d(),
                        "L": sim.object.l_max, "center": sim.object.center})
                );
            }
        }
        Cmd::Robust {
            common,
            dims,
            grid,
            shortlist,
            samples,
        } => {
            let effort = grasp_sim::experiment::robust::Effort {
                grid: grid.max(2),
                shortlist: shortlist.max(1),
                samples: samples.max(2),
                ..grasp_sim::experiment::robust::Effort::FULL
            };
            let t = std::time::Instant::now();
            let r = grasp_sim::experiment::robust::robust_maximum(&common.sim(false), dims, effort);
            eprintln!("{:.1} s", t.elapsed().as_secs_f64());
            println!("{}", serde_json::to_string(&r)?);
        }
        Cmd::Optimize(args) => {
            let s = grasp_sim::optimize::run(&args)?;
            println!("{}", describe(&s));
            eprintln!("wrote {}", s.out.display());
        }
        Cmd::Experiment(args) => {
            let o = grasp_sim::experiment::run(&args)?;
            print!(
                "{}",
                grasp_sim::experiment::report::table_markdown(&o.report)
            );
            eprintln!(
                "{} runs done, {} already complete; {:.1} min wall; report in {}",
                o.ran,
                o.skipped,
                o.wall_seconds / 60.0,
                args.out.display()
            );
        }
        Cmd::Demo(args) => {
            let d = grasp_sim::demo::run(&args)?;
            let sim = grasp_sim::optimize::simulator(args.object, args.measure);
            print!("{}", grasp_sim::demo::table(&d, &sim));
            let csvs: Vec<String> = d
                .runs
                .iter()
                .map(|r| r.summary.out.display().to_string())
                .collect();
            eprintln!(
                "wrote {}, {} and {} in {:.0} s",
                csvs.join(", "),
                d.picture.display(),
                d.plot.display(),
                d.seconds
            );
        }
    }
    Ok(())
}
