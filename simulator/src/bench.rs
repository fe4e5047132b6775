//! `grasp-sim bench`: the cost of one trial (placement, closing, contacts, quality) per
//! object over a grid of offsets covering the 3-D search box, one thread, the object wrench
//! space computed beforehand (it is a once-per-object cost, reported separately).

use crate::objects::ObjectKind;
use crate::trial::{Offset, SimConfig, Simulator};
use serde::Serialize;
use std::time::Instant;

/// Timing of one object.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    /// Object.
    pub object: ObjectKind,
    /// `box` (3-D grid) or `plane` (2-D grid at `z_2d`).
    pub grid: &'static str,
    /// Trials timed.
    pub trials: usize,
    /// Trials that collided at placement.
    pub collisions: usize,
    /// Median trial cost (ms).
    pub median_ms: f64,
    /// 95th percentile (ms).
    pub p95_ms: f64,
    /// Maximum (ms).
    pub max_ms: f64,
    /// Median cost of the non-colliding trials (ms).
    pub median_closed_ms: f64,
    /// Mean number of contacts of the non-colliding trials.
    pub mean_contacts: f64,
    /// One-time object-wrench-space hull (ms).
    pub ows_ms: f64,
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let i = ((v.len() - 1) as f64 * p).round() as usize;
    v[i]
}

/// Times `n x n x n` trials over the search box of `kind` (`plane = false`), or `n x n`
/// trials over the x-y bounds at the 2-D plane `z_2d`, where contacts are many (`plane`).
pub fn bench_object(kind: ObjectKind, config: &SimConfig, n: usize, plane: bool) -> BenchRow {
    let sim = Simulator::with_config(kind, config.clone());
    let t = Instant::now();
    let _ = sim.ows();
    let ows_ms = t.elapsed().as_secs_f64() * 1e3;
    let b = sim.bounds();
    let lin = |r: [f64; 2], i: usize| r[0] + (r[1] - r[0]) * (i as f64 + 0.5) / n as f64;
    let mut all = Vec::new();
    let mut closed = Vec::new();
    let mut collisions = 0;
    let mut contacts = 0usize;
    let z2 = sim.z_2d();
    let nz = if plane { 1 } else { n };
    for i in 0..n {
        for j in 0..n {
            for k in 0..nz {
                let dz = if plane { z2 } else { lin(b.z, k) };
                let off = Offset::new(lin(b.x, i), lin(b.y, j), dz);
                let t = Instant::now();
                let o = sim.trial(off, 0);
                let ms = t.elapsed().as_secs_f64() * 1e3;
                all.push(ms);
                if o.collision {
                    collisions += 1;
                } else {
                    closed.push(ms);
                    contacts += o.contacts.len();
                }
            }
        }
    }
    let trials = all.len();
    let nclosed = closed.len().max(1);
    BenchRow {
        object: kind,
        grid: if plane { "plane" } else { "box" },
        trials,
        collisions,
        median_ms: pct(&mut all, 0.5),
        p95_ms: pct(&mut all, 0.95),
        max_ms: pct(&mut all, 1.0),
        median_closed_ms: pct(&mut closed, 0.5),
        mean_contacts: contacts as f64 / nclosed as f64,
        ows_ms,
    }
}
