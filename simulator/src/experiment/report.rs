//! The experiment's report, from the per-run CSVs: `table.md` (Table 1's layout, ours next to
//! the paper's), `fig2-cp-vs-nocp.png`, `fig3-2d-vs-3d.png`, `fig4-ubo-vs-bo.png` (Figures 2-4:
//! MC mean and MC std of the incumbent per iteration, mean over runs with a 95 % band),
//! `best-CONFIG-OBJECT.png` (Fig. 6: the best run's final grasp) and `summary.json`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::style::RGBColor;
use serde::Serialize;

use super::plot::{Band, Panel, figure};
use super::robust::RobustMaximum;
use super::shares::TrialShares;
use super::{CONFIGURATIONS, Configuration, RunSpec, runs_dir};
use crate::optimize::simulator;
use crate::trial::Offset;
use crate::{Measure, ObjectKind};
use ubo_client::wire::TrialOrigin;

/// Table 1 of the paper: (MC mean, MC std) at n = 160 per configuration (in
/// [`CONFIGURATIONS`]' order) and object (glass, bottle, mug).
pub const PAPER_TABLE: [[(f64, f64); 3]; 4] = [
    [(0.4396, 0.0536), (0.5026, 0.0887), (0.1205, 0.0256)],
    [(0.4462, 0.0761), (0.4810, 0.0754), (0.0979, 0.0378)],
    [(0.4867, 0.0260), (0.5011, 0.0725), (0.1567, 0.0361)],
    [(0.4489, 0.0805), (0.4767, 0.1097), (0.1551, 0.0415)],
];

/// One run's trace, read back from its CSV.
#[derive(Debug, Clone)]
pub struct RunTrace {
    pub spec: RunSpec,
    /// MC mean and std of the incumbent after each tell (NaN before the first incumbent).
    pub mc_mean: Vec<f64>,
    pub mc_std: Vec<f64>,
    /// Trials that were collisions.
    pub collisions: usize,
    /// The final incumbent's offset and the value the optimiser gave it.
    pub incumbent: Option<(Offset, f64)>,
    /// How the trials after the initial design were spent.
    pub shares: TrialShares,
}

/// Mean over runs with the half-width of its 95 % confidence interval (Student's t).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub half_width: f64,
    pub runs: usize,
}

/// One cell of the table: a configuration on an object.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub configuration: &'static str,
    pub object: ObjectKind,
    pub mc_mean: Estimate,
    pub mc_std: Estimate,
    pub paper_mc_mean: f64,
    pub paper_mc_std: f64,
    /// Share of all trials of these runs that were collisions.
    pub collision_share: f64,
    /// The model-based trials of these runs: on the boundary, repeats, random jumps.
    pub shares: TrialShares,
    /// The MC mean as a share of the object's robust maximum (same dimensions), when known.
    pub share_of_robust_maximum: Option<f64>,
}

/// What the report found.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub trials_per_run: u32,
    pub measure: Measure,
    pub cells: Vec<Cell>,
    /// The best safe grasp of each object (see [`super::robust`]).
    pub robust_maxima: Vec<RobustMaximum>,
}

/// Two-sided 95 % quantile of Student's t with `df` degrees of freedom (table for df <= 30,
/// then the normal quantile with the first-order correction 1.96 + 2.4 / df).
pub fn t_quantile_95(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        _ => 1.96 + 2.4 / df as f64,
    }
}

/// Mean of the finite values and its 95 % confidence half-width (NaN with fewer than two).
pub fn estimate(values: impl IntoIterator<Item = f64>) -> Estimate {
    let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    let n = v.len();
    let mean = if n == 0 {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / n as f64
    };
    let half_width = if n < 2 {
        f64::NAN
    } else {
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        t_quantile_95(n - 1) * (var / n as f64).sqrt()
    };
    Estimate {
        mean,
        half_width,
        runs: n,
    }
}

fn parse_opt(s: &str) -> f64 {
    if s.is_empty() {
        f64::NAN
    } else {
        s.parse().unwrap_or(f64::NAN)
    }
}

/// Reads one run's CSV (see [`crate::optimize::CSV_HEADER`]).
pub fn read_trace(path: &Path, spec: RunSpec) -> Result<RunTrace> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (outcome, mean, std) = (col("outcome")?, col("mc_mean")?, col("mc_std")?);
    let (origin, point) = (col("origin")?, [col("dx")?, col("dy")?, col("dz")?]);
    let sim = simulator(spec.object, Measure::default());
    let dims = usize::from(spec.configuration.dims);
    let mut trials = Vec::new();
    let inc = [
        col("incumbent_dx")?,
        col("incumbent_dy")?,
        col("incumbent_dz")?,
        col("incumbent_value")?,
    ];
    let mut trace = RunTrace {
        spec,
        mc_mean: Vec::new(),
        mc_std: Vec::new(),
        collisions: 0,
        incumbent: None,
        shares: TrialShares::default(),
    };
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            bail!("{}: a row of {} fields: {line}", path.display(), f.len());
        }
        trace.mc_mean.push(parse_opt(f[mean]));
        trace.mc_std.push(parse_opt(f[std]));
        trace.collisions += usize::from(f[outcome] == "collision");
        let [dx, dy, dz] = point.map(|k| parse_opt(f[k]));
        let unit = sim.unit_from_offset(Offset::new(dx, dy, dz), dims);
        let origin: TrialOrigin = crate::optimize::wire_enum(f[origin])
            .map_err(|e| anyhow::anyhow!("{}: origin {:?}: {e}", path.display(), f[origin]))?;
        trials.push((unit, origin));
        let v: Vec<f64> = inc.iter().map(|&c| parse_opt(f[c])).collect();
        trace.incumbent = v
            .iter()
            .all(|x| x.is_finite())
            .then(|| (Offset::new(v[0], v[1], v[2]), v[3]));
    }
    trace.shares = TrialShares::of(&trials);
    Ok(trace)
}

/// Every complete run (exactly `trials` rows) in `out`'s runs directory.
pub fn read_runs(out: &Path, trials: u32) -> Result<Vec<RunTrace>> {
    let dir = runs_dir(out);
    let mut traces = Vec::new();
    for entry in std::fs::read_dir(&dir).with_context(|| format!("{}", dir.display()))? {
        let path = entry?.path();
        let Some(spec) = path
            .extension()
            .filter(|e| *e == "csv")
            .and_then(|_| path.file_stem()?.to_str())
            .and_then(RunSpec::parse)
        else {
            continue;
        };
        let trace = read_trace(&path, spec)?;
        if trace.mc_mean.len() == trials as usize {
            traces.push(trace);
        }
    }
    traces.sort_by_key(|t| (t.spec.configuration.key, t.spec.object, t.spec.run));
    Ok(traces)
}

fn group<'a>(traces: &'a [RunTrace], c: &Configuration, object: ObjectKind) -> Vec<&'a RunTrace> {
    traces
        .iter()
        .filter(|t| t.spec.configuration.key == c.key && t.spec.object == object)
        .collect()
}

/// Builds the report over every complete run in `out` and writes its files there; each
/// configuration's final MC mean is also given as a share of the object's robust maximum in
/// `robust_maxima` (of the configuration's dimensions), where there is one.
pub fn write(
    out: &Path,
    trials: u32,
    measure: Measure,
    robust_maxima: Vec<RobustMaximum>,
) -> Result<Report> {
    let traces = read_runs(out, trials)?;
    if traces.is_empty() {
        bail!(
            "no complete runs of {trials} trials in {}",
            runs_dir(out).display()
        );
    }
    let mut cells = Vec::new();
    for (ci, c) in CONFIGURATIONS.iter().enumerate() {
        for (oi, &object) in ObjectKind::ALL.iter().enumerate() {
            let runs = group(&traces, c, object);
            if runs.is_empty() {
                continue;
            }
            let last = |v: &Vec<f64>| v.last().copied().unwrap_or(f64::NAN);
            let mc_mean = estimate(runs.iter().map(|t| last(&t.mc_mean)));
            let robust = robust_maxima
                .iter()
                .find(|r| r.object == object && r.dims == c.dims);
            cells.push(Cell {
                configuration: c.key,
                object,
                share_of_robust_maximum: robust.map(|r| mc_mean.mean / r.expected_quality),
                shares: runs
                    .iter()
                    .fold(TrialShares::default(), |a, t| a.plus(t.shares)),
                mc_mean,
                mc_std: estimate(runs.iter().map(|t| last(&t.mc_std))),
                paper_mc_mean: PAPER_TABLE[ci][oi].0,
                paper_mc_std: PAPER_TABLE[ci][oi].1,
                collision_share: runs.iter().map(|t| t.collisions).sum::<usize>() as f64
                    / (runs.len() * trials as usize) as f64,
            });
        }
    }
    let report = Report {
        trials_per_run: trials,
        measure,
        cells,
        robust_maxima,
    };
    std::fs::write(out.join("table.md"), table_markdown(&report))?;
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    figures(out, &traces)?;
    best_grasps(out, &traces, measure)?;
    Ok(report)
}

fn cell_text(e: &Estimate) -> String {
    if e.half_width.is_finite() {
        format!("{:.4} ± {:.4}", e.mean, e.half_width)
    } else {
        format!("{:.4}", e.mean)
    }
}

/// Table 1's layout: a row per configuration, MC mean and MC std per object; ours (mean over
/// runs ± 95 % half-width) with the paper's value below it.
pub fn table_markdown(report: &Report) -> String {
    let mut s = String::new();
    let runs = report
        .cells
        .iter()
        .map(|c| c.mc_mean.runs)
        .max()
        .unwrap_or(0);
    let _ = writeln!(
        s,
        "Results at the last iteration (n = {}) of each run, quality measure `{:?}`: mean over \
         runs of the Monte Carlo mean and standard deviation of the true quality at the \
         incumbent (10 samples at \
         x + N(0, 0.03^2 I)), ± the half-width of its 95 % confidence interval (Student's t; up \
         to {runs} runs per cell). Below each: the paper's Table 1 (n = 160, 20 runs). Last \
         column group: share of all trials that collided.\n",
        report.trials_per_run, report.measure
    );
    let _ = writeln!(
        s,
        "| | Glass E[q] | Glass std | Bottle E[q] | Bottle std | Mug E[q] | Mug std | collisions (glass / bottle / mug) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for c in &CONFIGURATIONS {
        let row: Vec<&Cell> = report
            .cells
            .iter()
            .filter(|x| x.configuration == c.key)
            .collect();
        if row.is_empty() {
            continue;
        }
        let _ = write!(s, "| {} |", c.label);
        let mut shares = Vec::new();
        for object in ObjectKind::ALL {
            match row.iter().find(|x| x.object == object) {
                Some(x) => {
                    let _ = write!(
                        s,
                        " {}<br>paper {:.4} | {}<br>paper {:.4} |",
                        cell_text(&x.mc_mean),
                        x.paper_mc_mean,
                        cell_text(&x.mc_std),
                        x.paper_mc_std
                    );
                    shares.push(format!("{:.0} %", 100.0 * x.collision_share));
                }
                None => {
                    s.push_str(" | |");
                    shares.push("-".into());
                }
            }
        }
        let _ = writeln!(s, " {} |", shares.join(" / "));
    }
    s.push_str(&spending_markdown(report));
    s
}

fn percent(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

/// How each configuration spent its model-based trials, and how close its final grasps came
/// to the best safe grasp; then the robust maxima and how they were found.
fn spending_markdown(report: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\nThe model-based trials (after the initial design) of all runs: on the box boundary, \
         exact repeats of an earlier trial of the run, near repeats (within {} of one, unit \
         cube), the stagnation guard's random jumps; and the final MC mean as a share of the \
         object's robust maximum (below).\n",
        super::shares::NEAR
    );
    let _ = writeln!(
        s,
        "| | object | model-based trials | boundary | exact repeats | near repeats | random jumps | MC mean / robust maximum |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for c in &CONFIGURATIONS {
        for cell in report.cells.iter().filter(|x| x.configuration == c.key) {
            let t = &cell.shares;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                c.label,
                cell.object,
                t.model_based,
                percent(t.share(t.boundary)),
                percent(t.share(t.exact_repeats)),
                percent(t.share(t.near_repeats)),
                percent(t.share(t.random_jumps)),
                cell.share_of_robust_maximum.map_or("-".to_owned(), percent)
            );
        }
    }
    if report.robust_maxima.is_empty() {
        return s;
    }
    let e = report.robust_maxima[0].effort;
    let _ = writeln!(
        s,
        "\nRobust maxima, max_x E[q(x + eps)] with eps ~ N(0, 0.03^2 I) in the unit cube \
         (collisions count 0): a {g}^d grid over the search box (faces included), its {k} best \
         points by nominal quality re-evaluated by {m} Monte Carlo samples each (seeded by the \
         point); the best mean is the robust maximum. A maximum over many noisy means is biased \
         upwards: the {f} best were evaluated again on {m10} fresh samples (refined). The \
         grid's nominal best shows what ignoring the noise gives.\n",
        g = e.grid,
        k = e.shortlist,
        m = e.samples,
        f = e.finalists,
        m10 = 10 * e.samples,
    );
    let _ = writeln!(
        s,
        "| object | dims | robust maximum | at (mm) | refined | grid's nominal best | its MC mean |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for r in &report.robust_maxima {
        let o = r.offset;
        let _ = writeln!(
            s,
            "| {} | {} | {:.4} | {:.1}, {:.1}, {:.1} | {:.4} | {:.4} | {:.4} |",
            r.object,
            r.dims,
            r.expected_quality,
            o.dx,
            o.dy,
            o.dz,
            r.refined,
            r.nominal_best,
            r.nominal_best_expected
        );
    }
    s
}

/// Mean over runs and 95 % band per iteration of one series.
fn band(label: &str, color: RGBColor, runs: &[&RunTrace], pick: fn(&RunTrace) -> &[f64]) -> Band {
    let len = runs.iter().map(|t| pick(t).len()).max().unwrap_or(0);
    let (mut mean, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..len {
        let e = estimate(runs.iter().filter_map(|t| pick(t).get(i).copied()));
        let h = if e.half_width.is_finite() {
            e.half_width
        } else {
            0.0
        };
        mean.push(e.mean);
        lo.push(e.mean - h);
        hi.push(e.mean + h);
    }
    Band {
        label: label.to_owned(),
        color,
        mean,
        lo,
        hi,
    }
}

/// The paper's three comparisons: (file, title, configuration A, configuration B).
const FIGURES: [(&str, &str, &str, &str); 3] = [
    (
        "fig2-cp-vs-nocp.png",
        "Fig. 2: CP vs no CP (UBO 3D)",
        "3d-ubo-cp",
        "3d-ubo-nocp",
    ),
    (
        "fig3-2d-vs-3d.png",
        "Fig. 3: 2D vs 3D (UBO CP)",
        "3d-ubo-cp",
        "2d-ubo-cp",
    ),
    (
        "fig4-ubo-vs-bo.png",
        "Fig. 4: UBO vs BO (3D CP)",
        "3d-ubo-cp",
        "3d-bo-cp",
    ),
];

const COLOR_A: RGBColor = RGBColor(31, 119, 180);
const COLOR_B: RGBColor = RGBColor(214, 39, 40);

fn figures(out: &Path, traces: &[RunTrace]) -> Result<()> {
    for (file, title, a, b) in FIGURES {
        let (Some(ca), Some(cb)) = (super::configuration(a), super::configuration(b)) else {
            continue;
        };
        let mut panels = Vec::new();
        for object in ObjectKind::ALL {
            let (ra, rb) = (group(traces, ca, object), group(traces, cb, object));
            if ra.is_empty() && rb.is_empty() {
                continue;
            }
            for (what, pick) in [
                (
                    "MC mean of the true quality",
                    (|t: &RunTrace| &t.mc_mean[..]) as fn(&RunTrace) -> &[f64],
                ),
                ("MC std of the true quality", |t: &RunTrace| &t.mc_std[..]),
            ] {
                let mut bands = Vec::new();
                for (c, runs, color) in [(ca, &ra, COLOR_A), (cb, &rb, COLOR_B)] {
                    if !runs.is_empty() {
                        let label = format!("{} ({} runs)", c.label, runs.len());
                        bands.push(band(&label, color, runs, pick));
                    }
                }
                panels.push(Panel {
                    title: format!("{object}: {what}"),
                    y_label: what.to_owned(),
                    bands,
                });
            }
        }
        if !panels.is_empty() {
            figure(&out.join(file), title, &panels, 2)?;
        }
    }
    Ok(())
}

/// For every configuration and object, the run whose final MC mean is highest: its final
/// incumbent drawn by [`crate::render::render_grasp`].
fn best_grasps(out: &Path, traces: &[RunTrace], measure: Measure) -> Result<()> {
    let mut best: BTreeMap<(&str, ObjectKind), &RunTrace> = BTreeMap::new();
    for t in traces {
        let score = |t: &RunTrace| t.mc_mean.last().copied().unwrap_or(f64::NAN);
        if t.incumbent.is_none() || !score(t).is_finite() {
            continue;
        }
        let slot = best
            .entry((t.spec.configuration.key, t.spec.object))
            .or_insert(t);
        if score(t) > score(slot) {
            *slot = t;
        }
    }
    for ((key, object), t) in best {
        let (offset, _) = t.incumbent.expect("filtered above");
        let sim = simulator(object, measure);
        let outcome = sim.trial(offset, 0);
        crate::render::render_grasp(
            &sim,
            &outcome,
            &out.join(format!("best-{key}-{object}.png")),
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_interval_of_a_known_sample() {
        // 1, 2, 3, 4, 5: mean 3, sd sqrt(2.5), t(4) = 2.776
        let e = estimate([1.0, 2.0, 3.0, 4.0, 5.0, f64::NAN]);
        assert_eq!(e.runs, 5);
        assert!((e.mean - 3.0).abs() < 1e-12);
        let expected = 2.776 * (2.5f64 / 5.0).sqrt();
        assert!((e.half_width - expected).abs() < 1e-12);
        assert!(estimate([1.0]).half_width.is_nan());
    }

    #[test]
    fn run_names_round_trip() {
        for c in &CONFIGURATIONS {
            for object in ObjectKind::ALL {
                let spec = RunSpec {
                    configuration: c,
                    object,
                    run: 17,
                };
                assert_eq!(RunSpec::parse(&spec.name()), Some(spec));
            }
        }
        assert_eq!(RunSpec::parse("3d-ubo-cp-spoon-run1"), None);
    }
}
