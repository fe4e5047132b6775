//! Pictures a person can check: a grasp in three orthographic views, and the quality
//! landscape over the x-y search plane with collisions marked (plotters, PNG).

use crate::hand::{CHAINS, PARTS, Part};
use crate::objects::Primitive;
use crate::trial::{Offset, Simulator, TrialOutcome};
use anyhow::{Result, anyhow};
use parry3d::math::Vector;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

/// An orthographic view: horizontal and vertical world axes and the viewing depth axis.
#[derive(Clone, Copy)]
struct View {
    name: &'static str,
    h: Vector,
    v: Vector,
    /// Towards the viewer (larger = nearer, drawn later).
    toward: Vector,
    hl: &'static str,
    vl: &'static str,
}

const VIEWS: [View; 3] = [
    View {
        name: "front (from the hand, along -Z)",
        h: Vector::X,
        v: Vector::Y,
        toward: Vector::Z,
        hl: "X (mm)",
        vl: "Y up (mm)",
    },
    View {
        name: "side (along -X)",
        h: Vector::NEG_Z,
        v: Vector::Y,
        toward: Vector::X,
        hl: "-Z (mm), hand on the left",
        vl: "Y up (mm)",
    },
    View {
        name: "top (along -Y)",
        h: Vector::X,
        v: Vector::NEG_Z,
        toward: Vector::Y,
        hl: "X (mm)",
        vl: "-Z (mm), hand at the bottom",
    },
];

fn proj(v: &View, p: Vector) -> (f64, f64) {
    (p.dot(v.h) as f64, p.dot(v.v) as f64)
}

/// 2-D convex hull (monotone chain).
fn hull2(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Silhouette points of a sphere of radius `r` at `c` in view `v`.
fn disc(v: &View, c: Vector, r: f32, out: &mut Vec<(f64, f64)>) {
    let (x, y) = proj(v, c);
    for i in 0..24 {
        let t = std::f64::consts::TAU * i as f64 / 24.0;
        out.push((x + r as f64 * t.cos(), y + r as f64 * t.sin()));
    }
}

/// Points of a horizontal circle (axis Y) at `c`.
fn ring(c: Vector, r: f32, out: &mut Vec<Vector>) {
    for i in 0..48 {
        let t = std::f32::consts::TAU * i as f32 / 48.0;
        out.push(c + Vector::new(r * t.cos(), 0.0, r * t.sin()));
    }
}

struct Item {
    depth: f64,
    poly: Vec<(f64, f64)>,
    color: RGBAColor,
}

const CHAIN_COLORS: [RGBColor; CHAINS] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];

fn items(sim: &Simulator, out: &TrialOutcome, v: &View) -> Vec<Item> {
    let mut items = Vec::new();
    for p in &sim.object.primitives {
        let mut pts3 = Vec::new();
        let mut pts2 = Vec::new();
        let center = match *p {
            Primitive::Cylinder {
                center,
                half_height,
                radius,
            } => {
                ring(center + Vector::Y * half_height, radius, &mut pts3);
                ring(center - Vector::Y * half_height, radius, &mut pts3);
                center
            }
            Primitive::Cone {
                center,
                half_height,
                radius,
            } => {
                ring(center - Vector::Y * half_height, radius, &mut pts3);
                pts3.push(center + Vector::Y * half_height);
                center
            }
            Primitive::Capsule { a, b, radius } => {
                disc(v, a, radius, &mut pts2);
                disc(v, b, radius, &mut pts2);
                (a + b) * 0.5
            }
        };
        pts2.extend(pts3.iter().map(|&q| proj(v, q)));
        items.push(Item {
            depth: center.dot(v.toward) as f64,
            poly: hull2(pts2),
            color: RGBColor(150, 150, 150).mix(0.55),
        });
    }
    let pose = sim.hand_pose(out.offset);
    let segs = sim.hand.segments(&out.joints);
    let colliding: Vec<&String> = out.colliding.iter().collect();
    // palm box
    let (c, h) = (sim.hand.palm_center, sim.hand.palm_half);
    let mut pts = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let q = c + Vector::new(sx * h.x, sy * h.y, sz * h.z);
                pts.push(proj(v, pose.transform_point(q)));
            }
        }
    }
    let hit = |name: &str| colliding.iter().any(|n| n.as_str() == name);
    items.push(Item {
        depth: pose.transform_point(c).dot(v.toward) as f64,
        poly: hull2(pts),
        color: if hit("palm") {
            BLACK.mix(0.7)
        } else {
            RGBColor(230, 190, 150).mix(0.8)
        },
    });
    for (i, s) in segs.iter().enumerate().take(PARTS).skip(1) {
        let part = Part::from_index(i);
        let chain = match part {
            Part::Stub { chain } | Part::Phalanx { chain, .. } => chain,
            Part::Palm => 0,
        };
        let w = s.transformed(&pose);
        let mut pts = Vec::new();
        disc(v, w.a, sim.hand.radius, &mut pts);
        disc(v, w.b, sim.hand.radius, &mut pts);
        let color = if hit(&part.name()) {
            BLACK.mix(0.8)
        } else {
            CHAIN_COLORS[chain].mix(0.85)
        };
        items.push(Item {
            depth: ((w.a + w.b) * 0.5).dot(v.toward) as f64,
            poly: hull2(pts),
            color,
        });
    }
    items.sort_by(|a, b| a.depth.partial_cmp(&b.depth).unwrap());
    items
}

/// Draws the grasp of `out` (made by `sim`) in three orthographic views.
pub fn render_grasp(sim: &Simulator, out: &TrialOutcome, path: &std::path::Path) -> Result<()> {
    render_grasps(sim, &[(String::new(), out)], path)
}

/// Draws several grasps on one object, one row of three orthographic views each, every row
/// headed by its label.
pub fn render_grasps(
    sim: &Simulator,
    grasps: &[(String, &TrialOutcome)],
    path: &std::path::Path,
) -> Result<()> {
    let rows = grasps.len().max(1) as u32;
    let root = BitMapBackend::new(path, (1500, 620 * rows)).into_drawing_area();
    root.fill(&WHITE)?;
    for (area, (label, out)) in root.split_evenly((grasps.len(), 1)).iter().zip(grasps) {
        draw_grasp(area, sim, label, out)?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// One grasp's row: a heading (label, offset, outcome) and three views.
fn draw_grasp(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    sim: &Simulator,
    label: &str,
    out: &TrialOutcome,
) -> Result<()> {
    let (title, body) = area.split_vertically(70);
    let status = if out.collision {
        format!(
            "COLLISION at placement: n_j = {} ({})",
            out.n_j,
            out.colliding.join(", ")
        )
    } else {
        let m = out.measure.as_ref();
        format!(
            "quality {:.4}  epsilon {:.4}  force closure {}  contacts {}{}{}",
            out.quality,
            m.map(|m| m.epsilon).unwrap_or(0.0),
            m.map(|m| m.force_closure).unwrap_or(false),
            out.contacts.len(),
            m.and_then(|m| m.reason.clone())
                .map(|r| format!("  ({r})"))
                .unwrap_or_default(),
            out.lift
                .as_ref()
                .map(|l| format!("  | lift: held {} slip {:.1} mm", l.held, l.slip_mm))
                .unwrap_or_default()
        )
    };
    title.draw(&Text::new(
        format!(
            "{label}{}{}  offset dx {:.1} dy {:.1} dz {:.1} mm  ({:?} cone)",
            if label.is_empty() { "" } else { ": " },
            out.object,
            out.offset.dx,
            out.offset.dy,
            out.offset.dz,
            sim.config.quality.cone
        ),
        (10, 8),
        ("sans-serif", 22).into_font(),
    ))?;
    title.draw(&Text::new(status, (10, 38), ("sans-serif", 18).into_font()))?;
    let panels = body.split_evenly((1, 3));
    // common extent: object plus hand
    let pose = sim.hand_pose(out.offset);
    let segs = sim.hand.segments(&out.joints);
    let mut pts: Vec<Vector> = segs
        .iter()
        .skip(1)
        .flat_map(|s| [pose.transform_point(s.a), pose.transform_point(s.b)])
        .collect();
    pts.push(pose.transform_point(sim.hand.palm_center));
    let (omin, omax) = sim.object.aabb;
    for (panel, v) in panels.iter().zip(VIEWS.iter()) {
        let mut lo = (f64::INFINITY, f64::INFINITY);
        let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut grow = |p: Vector| {
            let (x, y) = proj(v, p);
            lo = (lo.0.min(x), lo.1.min(y));
            hi = (hi.0.max(x), hi.1.max(y));
        };
        for &p in &pts {
            grow(p);
        }
        for sx in [omin.x, omax.x] {
            for sy in [omin.y, omax.y] {
                for sz in [omin.z, omax.z] {
                    grow(Vector::new(sx, sy, sz));
                }
            }
        }
        let pad = 20.0;
        let span = (hi.0 - lo.0).max(hi.1 - lo.1) + 2.0 * pad;
        let cx = 0.5 * (lo.0 + hi.0);
        let cy = 0.5 * (lo.1 + hi.1);
        let mut chart = ChartBuilder::on(panel)
            .caption(v.name, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(
                (cx - span / 2.0)..(cx + span / 2.0),
                (cy - span / 2.0)..(cy + span / 2.0),
            )?;
        chart
            .configure_mesh()
            .x_desc(v.hl)
            .y_desc(v.vl)
            .light_line_style(WHITE)
            .draw()?;
        for it in items(sim, out, v) {
            chart.draw_series(std::iter::once(Polygon::new(it.poly, it.color.filled())))?;
        }
        for c in &out.contacts {
            let p = Vector::new(c.point[0] as f32, c.point[1] as f32, c.point[2] as f32);
            let n = Vector::new(c.normal[0] as f32, c.normal[1] as f32, c.normal[2] as f32);
            let a = proj(v, p);
            let b = proj(v, p + n * 15.0);
            chart.draw_series(std::iter::once(PathElement::new(
                vec![a, b],
                RED.stroke_width(2),
            )))?;
            chart.draw_series(std::iter::once(Circle::new(a, 4, RED.filled())))?;
        }
    }
    Ok(())
}

/// A grid of trials over the x-y search plane at a fixed `dz`.
pub struct Scan {
    /// `dx` of the columns.
    pub xs: Vec<f64>,
    /// `dy` of the rows.
    pub ys: Vec<f64>,
    /// Outcomes, row-major (`ys` outer).
    pub outcomes: Vec<TrialOutcome>,
    /// The fixed `dz`.
    pub dz: f64,
}

/// Runs a scan (in parallel over rows; the result does not depend on the thread count).
pub fn scan(sim: &Simulator, dz: f64, nx: usize, ny: usize) -> Scan {
    use rayon::prelude::*;
    let b = sim.bounds();
    let lin = |r: [f64; 2], n: usize, i: usize| {
        if n == 1 {
            0.5 * (r[0] + r[1])
        } else {
            r[0] + (r[1] - r[0]) * i as f64 / (n - 1) as f64
        }
    };
    let xs: Vec<f64> = (0..nx).map(|i| lin(b.x, nx, i)).collect();
    let ys: Vec<f64> = (0..ny).map(|j| lin(b.y, ny, j)).collect();
    let _ = sim.ows();
    let outcomes = (0..nx * ny)
        .into_par_iter()
        .map(|k| sim.trial(Offset::new(xs[k % nx], ys[k / nx], dz), 0))
        .collect();
    Scan {
        xs,
        ys,
        outcomes,
        dz,
    }
}

/// Draws a scan: quality as colour, collisions in greys by `n_j` with a cross.
pub fn render_scan(sim: &Simulator, s: &Scan, path: &std::path::Path) -> Result<()> {
    let root = BitMapBackend::new(path, (900, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let (main, legend) = root.split_horizontally(780);
    let qmax = s
        .outcomes
        .iter()
        .map(|o| o.quality)
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let dx = if s.xs.len() > 1 {
        s.xs[1] - s.xs[0]
    } else {
        1.0
    };
    let dy = if s.ys.len() > 1 {
        s.ys[1] - s.ys[0]
    } else {
        1.0
    };
    let ncoll = s.outcomes.iter().filter(|o| o.collision).count();
    let mut chart = ChartBuilder::on(&main)
        .caption(
            format!(
                "{}: quality over x-y at dz = {:.1} mm (max {:.4}; {} of {} collide)",
                sim.object.kind,
                s.dz,
                qmax,
                ncoll,
                s.outcomes.len()
            ),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(
            (s.xs[0] - dx / 2.0)..(s.xs[s.xs.len() - 1] + dx / 2.0),
            (s.ys[0] - dy / 2.0)..(s.ys[s.ys.len() - 1] + dy / 2.0),
        )?;
    chart
        .configure_mesh()
        .x_desc("dx (mm, across the facet)")
        .y_desc("dy (mm, along the axis, up)")
        .disable_mesh()
        .draw()?;
    let nx = s.xs.len();
    for (k, o) in s.outcomes.iter().enumerate() {
        let (x, y) = (s.xs[k % nx], s.ys[k / nx]);
        let rect = [(x - dx / 2.0, y - dy / 2.0), (x + dx / 2.0, y + dy / 2.0)];
        let color: RGBColor = if o.collision {
            let g = (200.0 - 150.0 * (o.n_j as f64 / 8.0).min(1.0)) as u8;
            RGBColor(g, g, g)
        } else if o.quality <= 0.0 {
            RGBColor(255, 255, 255)
        } else {
            ViridisRGB.get_color((o.quality / qmax) as f32)
        };
        chart.draw_series(std::iter::once(Rectangle::new(rect, color.filled())))?;
        if o.collision {
            let c = [(x - dx / 4.0, y - dy / 4.0), (x + dx / 4.0, y + dy / 4.0)];
            let d = [(x - dx / 4.0, y + dy / 4.0), (x + dx / 4.0, y - dy / 4.0)];
            chart.draw_series([
                PathElement::new(c.to_vec(), BLACK.stroke_width(1)),
                PathElement::new(d.to_vec(), BLACK.stroke_width(1)),
            ])?;
        }
    }
    // legend: colour bar
    let bar = legend.margin(60, 200, 10, 30);
    let (w, h) = bar.dim_in_pixel();
    for i in 0..h {
        let t = 1.0 - i as f32 / h as f32;
        bar.draw(&Rectangle::new(
            [(0, i as i32), (24, i as i32 + 1)],
            ViridisRGB.get_color(t).filled(),
        ))?;
    }
    let _ = w;
    bar.draw(&Text::new(
        format!("{qmax:.3}"),
        (28, 0),
        ("sans-serif", 14),
    ))?;
    bar.draw(&Text::new("0", (28, h as i32 - 14), ("sans-serif", 14)))?;
    legend.draw(&Text::new("grey + x:", (5, 830), ("sans-serif", 14)))?;
    legend.draw(&Text::new("collision", (5, 848), ("sans-serif", 14)))?;
    legend.draw(&Text::new("(darker:", (5, 866), ("sans-serif", 14)))?;
    legend.draw(&Text::new("more n_j)", (5, 884), ("sans-serif", 14)))?;
    legend.draw(&Text::new("white: 0", (5, 912), ("sans-serif", 14)))?;
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}
