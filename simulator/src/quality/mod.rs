//! Grasp wrench space quality, following Simox's `GraspQualityMeasureWrenchSpace`
//! (reference `grasp-simulator.md`; paper Sec. 4, "Grasp Wrench Volume").
//!
//! * Contact: object-side point `p` relative to the object centre and the outward object
//!   normal `n`, taken at the last collision-free pose.
//! * Friction cone: `alpha = atan(mu)`, `mu = 0.35`, 8 edges
//!   `e_i = normalize(cos(alpha) n + r (cos(2 pi i/8) t1 + sin(2 pi i/8) t2))` with
//!   `r = cos(alpha)` in Simox (a quirk: a 45-degree cone whatever `mu` is) or `r = sin(alpha)`
//!   for the true Coulomb cone.
//! * Wrench of an edge: `(e, lambda p x e)`, `lambda = 2 / L`, `L` the largest side of the
//!   object's bounding box. The GWS is the hull of all edge wrenches of all contacts.
//! * Volume measure: `vol(GWS) / vol(OWS)`; the OWS is the same construction on 300 seeded
//!   random surface samples of the object (computed once per object).
//! * Epsilon: smallest facet offset measured from the hull's vertex centroid (Simox), also
//!   normalised by the OWS's; force closure: the origin strictly inside the GWS.

pub mod hull;

pub use hull::{Hull, W6, hull6, hull6_with};
use serde::{Deserialize, Serialize};

/// Which friction cone generates the wrench points.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum ConeModel {
    /// Simox's cone: radial weight `cos(atan(mu))`, a 45-degree cone for every `mu`.
    /// Default, because the paper's numbers come from Simox and the quality scale
    /// (and so the optimiser's landscape) depends on it.
    #[default]
    Simox,
    /// The Coulomb cone of half-angle `atan(mu)` (19.3 degrees for `mu = 0.35`).
    True,
}

/// Parameters of the wrench-space measure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QualityParams {
    /// Friction coefficient (Simox default 0.35).
    pub mu: f64,
    /// Number of cone edges (Simox default 8).
    pub edges: usize,
    /// Cone construction.
    pub cone: ConeModel,
}

impl Default for QualityParams {
    fn default() -> Self {
        Self {
            mu: 0.35,
            edges: 8,
            cone: ConeModel::Simox,
        }
    }
}

/// One contact for the wrench space: point relative to the object centre, outward unit normal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WrenchContact {
    /// Contact point relative to the object centre (any length unit; `lambda` must match).
    pub p: [f64; 3],
    /// Outward unit object normal.
    pub n: [f64; 3],
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / l, a[1] / l, a[2] / l]
}

/// A deterministic orthonormal tangent pair for unit `n` (Duff et al. 2017 branchless basis).
pub fn tangents(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let s = if n[2] >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (s + n[2]);
    let b = n[0] * n[1] * a;
    (
        [1.0 + s * n[0] * n[0] * a, s * b, -s * n[0]],
        [b, s + n[1] * n[1] * a, -n[1]],
    )
}

/// The friction-cone edges (unit forces) of one contact normal.
pub fn cone_edges(n: [f64; 3], q: &QualityParams) -> Vec<[f64; 3]> {
    let alpha = q.mu.atan();
    let r = match q.cone {
        ConeModel::Simox => alpha.cos(),
        ConeModel::True => alpha.sin(),
    };
    let c = alpha.cos();
    let (t1, t2) = tangents(n);
    (0..q.edges)
        .map(|i| {
            let th = std::f64::consts::TAU * i as f64 / q.edges as f64;
            let (s, co) = th.sin_cos();
            normalize([
                c * n[0] + r * (co * t1[0] + s * t2[0]),
                c * n[1] + r * (co * t1[1] + s * t2[1]),
                c * n[2] + r * (co * t1[2] + s * t2[2]),
            ])
        })
        .collect()
}

/// All edge wrenches `(e, lambda p x e)` of the contacts.
pub fn wrench_points(contacts: &[WrenchContact], lambda: f64, q: &QualityParams) -> Vec<W6> {
    let mut out = Vec::with_capacity(contacts.len() * q.edges);
    for c in contacts {
        for e in cone_edges(c.n, q) {
            let t = cross(c.p, e);
            out.push([
                e[0],
                e[1],
                e[2],
                lambda * t[0],
                lambda * t[1],
                lambda * t[2],
            ]);
        }
    }
    out
}

/// Removes wrench points that cannot change the hull: exact duplicates (bitwise, after
/// canonicalising -0.0) and all but one of a set of contacts that share point and normal.
/// Every point removed equals a kept one, so the hull (volume, facets, epsilon, force
/// closure) is unchanged; see the `reduction_keeps_measure` test.
pub fn reduce_exact(points: &[W6]) -> Vec<W6> {
    let key = |w: &W6| w.map(|x| if x == 0.0 { 0u64 } else { x.to_bits() });
    let mut seen = std::collections::HashSet::with_capacity(points.len());
    points
        .iter()
        .filter(|w| seen.insert(key(w)))
        .copied()
        .collect()
}

/// Rank of a 6-D point set after centring (Gaussian elimination with full pivoting,
/// relative tolerance `1e-9`). A GWS whose rank is below 6 has zero volume.
pub fn affine_rank(points: &[W6]) -> usize {
    if points.is_empty() {
        return 0;
    }
    let n = points.len() as f64;
    let mut mean = [0.0; 6];
    for p in points {
        for k in 0..6 {
            mean[k] += p[k] / n;
        }
    }
    let mut m = [[0.0f64; 6]; 6];
    for p in points {
        let d: Vec<f64> = (0..6).map(|k| p[k] - mean[k]).collect();
        for i in 0..6 {
            for j in 0..6 {
                m[i][j] += d[i] * d[j];
            }
        }
    }
    let scale = (0..6).map(|i| m[i][i]).fold(0.0, f64::max);
    if scale <= 0.0 {
        return 0;
    }
    let mut rank = 0;
    let mut used = [false; 6];
    for _ in 0..6 {
        // pick the largest remaining diagonal pivot (m is symmetric PSD)
        let mut best = None;
        for i in 0..6 {
            if !used[i] && best.is_none_or(|b: usize| m[i][i] > m[b][b]) {
                best = Some(i);
            }
        }
        let Some(pv) = best else { break };
        if m[pv][pv] <= 1e-9 * scale {
            break;
        }
        used[pv] = true;
        rank += 1;
        let piv = m[pv][pv];
        let row = m[pv];
        for i in 0..6 {
            let f = m[i][pv] / piv;
            for j in 0..6 {
                m[i][j] -= f * row[j];
            }
        }
    }
    rank
}

/// Measures of one grasp.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspQuality {
    /// `vol(GWS) / vol(OWS)`: the paper's metric (0 when the hull is degenerate).
    pub volume: f64,
    /// `vol(GWS)` before normalisation.
    pub gws_volume: f64,
    /// Simox's epsilon: min facet offset from the GWS vertex centroid / same for the OWS.
    pub epsilon: f64,
    /// Min facet offset from the origin (the classical epsilon), 0 without force closure.
    pub epsilon_origin: f64,
    /// Origin strictly inside the GWS.
    pub force_closure: bool,
    /// Wrench points given to Qhull (after exact reduction).
    pub wrench_points: usize,
    /// Why the quality is 0, when it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl GraspQuality {
    /// A zero quality with its reason.
    pub fn zero(reason: impl Into<String>, points: usize) -> Self {
        Self {
            volume: 0.0,
            gws_volume: 0.0,
            epsilon: 0.0,
            epsilon_origin: 0.0,
            force_closure: false,
            wrench_points: points,
            reason: Some(reason.into()),
        }
    }
}

/// The reference (object) wrench space a GWS is normalised by.
#[derive(Clone, Debug)]
pub struct ObjectWrenchSpace {
    /// `vol(OWS)`.
    pub volume: f64,
    /// Simox's min offset of the OWS from its vertex centroid.
    pub min_offset: f64,
}

impl ObjectWrenchSpace {
    /// OWS of surface samples (points relative to the centre, outward normals).
    pub fn new(samples: &[WrenchContact], lambda: f64, q: &QualityParams) -> Result<Self, String> {
        let pts = reduce_exact(&wrench_points(samples, lambda, q));
        let h = hull6(&pts)?;
        Ok(Self {
            volume: h.volume,
            min_offset: h.min_offset_from(&h.vertex_centroid),
        })
    }
}

/// Quality of the contacts, normalised by `ows`.
pub fn grasp_quality(
    contacts: &[WrenchContact],
    lambda: f64,
    q: &QualityParams,
    ows: &ObjectWrenchSpace,
) -> GraspQuality {
    let pts = reduce_exact(&wrench_points(contacts, lambda, q));
    if contacts.is_empty() {
        return GraspQuality::zero("no contacts", 0);
    }
    let rank = affine_rank(&pts);
    if rank < 6 {
        return GraspQuality::zero(
            format!(
                "degenerate GWS: {} contact(s) span only {rank} of 6 wrench dimensions",
                contacts.len()
            ),
            pts.len(),
        );
    }
    match hull6(&pts) {
        Err(e) => GraspQuality::zero(e, pts.len()),
        Ok(h) => {
            let fc = h.contains_origin(1e-12);
            GraspQuality {
                volume: h.volume / ows.volume,
                gws_volume: h.volume,
                epsilon: h.min_offset_from(&h.vertex_centroid) / ows.min_offset,
                epsilon_origin: if fc {
                    h.min_offset_from(&[0.0; 6])
                } else {
                    0.0
                },
                force_closure: fc,
                wrench_points: pts.len(),
                reason: None,
            }
        }
    }
}
