//! Convergence figures: panels of per-iteration curves, each a mean line over a shaded band
//! (plotters, PNG). Used by the experiment's Figures 2-4 and by `grasp-sim demo`.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

/// One curve: `mean[i]` at iteration i + 1 over the band `lo[i]..hi[i]` (NaN: no value yet).
#[derive(Debug, Clone)]
pub struct Band {
    pub label: String,
    pub color: RGBColor,
    pub mean: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

/// One chart of a figure.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub bands: Vec<Band>,
}

/// Contiguous runs of iterations with finite values, as (iteration, lo, mean, hi).
fn segments(b: &Band) -> Vec<Vec<(f64, f64, f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64, f64, f64)>> = vec![Vec::new()];
    for i in 0..b.mean.len() {
        let (m, lo, hi) = (b.mean[i], b.lo[i], b.hi[i]);
        if m.is_finite() && lo.is_finite() && hi.is_finite() {
            out.last_mut()
                .expect("non-empty")
                .push(((i + 1) as f64, lo, m, hi));
        } else if !out.last().expect("non-empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

/// Draws `panels` in a grid of `columns` under `title` to the PNG at `path`.
pub fn figure(path: &Path, title: &str, panels: &[Panel], columns: usize) -> Result<()> {
    let rows = panels.len().div_ceil(columns);
    let root = BitMapBackend::new(path, (700 * columns as u32, 60 + 380 * rows as u32))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(60);
    head.draw(&Text::new(
        title.to_owned(),
        (20, 16),
        ("sans-serif", 28).into_font(),
    ))?;
    for (area, panel) in body.split_evenly((rows, columns)).iter().zip(panels) {
        draw_panel(area, panel)?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<()> {
    let all: Vec<(f64, f64, f64, f64)> = panel.bands.iter().flat_map(segments).flatten().collect();
    let x_max = all.iter().map(|p| p.0).fold(1.0, f64::max);
    let (mut y_lo, mut y_hi) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.3))
        });
    if !y_lo.is_finite() {
        (y_lo, y_hi) = (0.0, 1.0);
    }
    let pad = ((y_hi - y_lo) * 0.05).max(1e-6);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(1.0..x_max, (y_lo - pad)..(y_hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc(&panel.y_label)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for b in &panel.bands {
        let fill = b.color.mix(0.2).filled();
        for seg in segments(b) {
            let mut poly: Vec<(f64, f64)> = seg.iter().map(|p| (p.0, p.3)).collect();
            poly.extend(seg.iter().rev().map(|p| (p.0, p.1)));
            chart.draw_series(std::iter::once(Polygon::new(poly, fill)))?;
        }
        let mut first = true;
        for seg in segments(b) {
            let line = LineSeries::new(seg.iter().map(|p| (p.0, p.2)), b.color.stroke_width(2));
            let drawn = chart.draw_series(line)?;
            if first {
                let color = b.color;
                drawn.label(b.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
                first = false;
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
