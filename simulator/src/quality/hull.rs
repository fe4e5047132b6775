//! Convex hulls in 6-D with Qhull (the `qhull` crate, bundling Qhull's C sources).
//!
//! Rules (reference `grasp-simulator.md`, measured with qhull 0.4): options `QJ FA`, the
//! volume is Qhull's `totvol`, facet offsets give the epsilon measure, runs are
//! bit-identical (QJ's joggle is seeded). A failed hull is an error the caller turns
//! into quality 0 with a reason.

use qhull::Qh;

/// Dimension of wrench space.
pub const DIM: usize = 6;

/// A 6-D point (force, scaled torque).
pub type W6 = [f64; DIM];

/// The result of a hull computation.
#[derive(Clone, Debug)]
pub struct Hull {
    /// Qhull's total volume (`totvol`).
    pub volume: f64,
    /// Outward unit facet normals and offsets: `n . x + offset = 0` on the facet, `< 0` inside.
    pub facets: Vec<(W6, f64)>,
    /// Mean of the hull's vertices (Simox measures epsilon from this point).
    pub vertex_centroid: W6,
    /// Number of hull vertices.
    pub vertices: usize,
}

impl Hull {
    /// Smallest distance from `x` to a facet plane, positive when `x` is inside.
    pub fn min_offset_from(&self, x: &W6) -> f64 {
        self.facets
            .iter()
            .map(|(n, off)| -(dot(n, x) + off))
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether the origin is strictly inside (every facet offset below `-tol`).
    pub fn contains_origin(&self, tol: f64) -> bool {
        !self.facets.is_empty() && self.facets.iter().all(|(_, off)| *off < -tol)
    }
}

fn dot(a: &W6, b: &W6) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Hull of `points` with the given Qhull options (default `QJ FA`, see [`hull6`]).
pub fn hull6_with(points: &[W6], options: &[&str]) -> Result<Hull, String> {
    if points.len() < DIM + 1 {
        return Err(format!(
            "{} wrench points: a 6-D hull needs at least 7",
            points.len()
        ));
    }
    let coords: Vec<f64> = points.iter().flatten().copied().collect();
    let mut args = vec!["qhull"];
    args.extend_from_slice(options);
    let qh = Qh::builder()
        .capture_stdout(true)
        .capture_stderr(true)
        .qhull_args(args.iter().skip(1))
        .map_err(|e| format!("qhull arguments: {e:?}"))?
        .build_managed(DIM, coords)
        .map_err(|e| format!("qhull failed: {}", first_line(&format!("{e:?}"))))?;
    // SAFETY: `qh` is alive; we only read two plain numeric fields of the qhT struct.
    let volume = unsafe { (*Qh::raw_ptr(&qh)).totvol };
    let mut facets = Vec::new();
    for f in qh.facets() {
        let Some(n) = f.normal() else { continue };
        let mut nn = [0.0; DIM];
        nn.copy_from_slice(&n[..DIM]);
        facets.push((nn, f.offset()));
    }
    let mut centroid = [0.0; DIM];
    let mut count = 0usize;
    for v in qh.vertices() {
        if let Some(p) = v.point() {
            for (c, x) in centroid.iter_mut().zip(p) {
                *c += x;
            }
            count += 1;
        }
    }
    if count > 0 {
        for c in &mut centroid {
            *c /= count as f64;
        }
    }
    if !(volume.is_finite() && volume > 0.0) || facets.is_empty() {
        return Err(format!("degenerate hull (volume {volume})"));
    }
    Ok(Hull {
        volume,
        facets,
        vertex_centroid: centroid,
        vertices: count,
    })
}

/// Hull with Simox's options `QJ FA`.
pub fn hull6(points: &[W6]) -> Result<Hull, String> {
    hull6_with(points, &["QJ", "FA"])
}

fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or("").chars().take(200).collect()
}
