//! One grasp trial (paper Sec. 5, "Implementation"): place the hand at the canonical pose
//! plus an offset; if the palm or any link intersects the object, report a collision with
//! `n_j` colliding parts and do not close; otherwise close with the power-grasp synergy,
//! collect the contacts and compute the wrench-space quality.
//!
//! Canonical pose (paper Sec. 5): the palm parallel to the searched facet (`+Z` side of the
//! object), fingers along `+X` wrapping round the object's vertical axis, the thumb towards
//! the neighbouring top facet (hand `-y` = object `+Y`). The hand's grasp centre
//! (`x = 60`, `y = -4.3`, on the palm face: between the thumb's and the fingers' first joints,
//! mid-way across the chains) sits on the facet plane `z = facet_z` at the object's axis and
//! mid-height. Offsets are in the object frame: `dx` along `X`, `dy` along `Y` (up), `dz`
//! retreat along `+Z`.
//!
//! Deterministic: the same inputs and seed give a bit-identical outcome (no threads, no
//! clocks, Qhull's joggle is seeded); the optional simulation noise is seeded by `seed`.

use crate::hand::closing::{CloseParams, HandWorld, Obstacle};
use crate::hand::{HandModel, JOINTS, Joints, PARTS, Part};
use crate::objects::{Bounds, GraspObject, ObjectKind};
use crate::quality::{
    GraspQuality, ObjectWrenchSpace, QualityParams, WrenchContact, grasp_quality,
};
use crate::rng::{SplitMix64, mix};
use parry3d::math::{Pose, Rotation, Vector};
use parry3d::query;
use parry3d::shape::Capsule;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Gap between the palm face and the facet plane at `dz = 0` (so the pose touches without
/// intersecting), mm.
pub const FACET_CLEARANCE: f32 = 0.1;
/// A touched link's contact is taken with this prediction distance (mm).
pub const CONTACT_PREDICTION: f32 = 4.0;

/// A hand offset from the canonical pose (mm, object frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Offset {
    /// Along the facet, across the axis.
    pub dx: f64,
    /// Along the object's axis (up).
    pub dy: f64,
    /// Retreat from the facet along the approach direction.
    pub dz: f64,
}

impl Offset {
    /// An offset.
    pub fn new(dx: f64, dy: f64, dz: f64) -> Self {
        Self { dx, dy, dz }
    }
}

impl std::str::FromStr for Offset {
    type Err = String;
    /// `dx,dy` (dz = 0) or `dx,dy,dz`, mm, each finite.
    fn from_str(s: &str) -> Result<Self, String> {
        let v: Result<Vec<f64>, _> = s.split(',').map(|t| t.trim().parse::<f64>()).collect();
        let v = v.map_err(|e| format!("offset {s:?}: {e}"))?;
        if v.iter().any(|c| !c.is_finite()) {
            return Err(format!(
                "offset {s:?}: every coordinate must be a finite number of mm"
            ));
        }
        match v.as_slice() {
            [x, y] => Ok(Offset::new(*x, *y, 0.0)),
            [x, y, z] => Ok(Offset::new(*x, *y, *z)),
            _ => Err(format!("offset {s:?}: expected dx,dy or dx,dy,dz")),
        }
    }
}

/// Which number of the wrench-space measure a trial reports as its quality `f`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Measure {
    /// `vol(GWS) / vol(OWS)`: the Grasp Wrench Volume the paper names (Sec. 4) and
    /// Simox's `getVolumeGraspMeasure()`. Default.
    #[default]
    Volume,
    /// `minOffset(GWS) / minOffset(OWS)`: what Simox's `getGraspQuality()` returns.
    Epsilon,
}

/// Simulator settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SimConfig {
    /// Wrench-space measure.
    pub quality: QualityParams,
    /// Closing.
    pub close: CloseParams,
    /// Standard deviation of the seeded additive quality noise (paper: `sigma_eta = 1e-4`);
    /// 0 turns noise off (the default).
    pub noise: f64,
    /// Run the rapier lift check after closing.
    pub lift: bool,
    /// The number reported as `quality`.
    pub measure: Measure,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            quality: QualityParams::default(),
            close: CloseParams::default(),
            noise: 0.0,
            lift: false,
            measure: Measure::Volume,
        }
    }
}

/// A contact of the closed hand.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactReport {
    /// The link, e.g. `index.2`.
    pub link: String,
    /// Object-side point (object frame, mm).
    pub point: [f64; 3],
    /// Outward object normal.
    pub normal: [f64; 3],
    /// Gap between link and object (mm, <= 0 touching).
    pub gap: f64,
}

/// Result of the optional dynamic check (see [`crate::scene`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiftReport {
    /// The object stayed in the hand (moved less than 10 mm).
    pub held: bool,
    /// Displacement of the object's centre after one simulated second (mm).
    pub slip_mm: f64,
    /// Rotation of the object (degrees).
    pub rotation_deg: f64,
    /// Simulated time (s).
    pub seconds: f64,
}

/// The outcome of one trial: serialisable for the HTTP client.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialOutcome {
    /// Object name.
    pub object: ObjectKind,
    /// Offset tried.
    pub offset: Offset,
    /// Seed used for the noise.
    pub seed: u64,
    /// The hand intersected the object at placement (no closing done).
    pub collision: bool,
    /// Number of colliding parts (links and palm) at placement, the paper's `n_j`.
    pub n_j: usize,
    /// The colliding parts.
    pub colliding: Vec<String>,
    /// The paper's quality `f` (the configured [`Measure`], volume by default, plus noise if
    /// enabled; 0 for collisions and degenerate grasps).
    pub quality: f64,
    /// Details of the wrench-space measure (absent for collisions).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measure: Option<GraspQuality>,
    /// Contacts after closing.
    pub contacts: Vec<ContactReport>,
    /// Final joint angles (rad), thumb..little, proximal first.
    pub joints: Joints,
    /// Optional dynamic check.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lift: Option<LiftReport>,
}

/// What the optimisation client tells the server of a trial, and all the Monte Carlo estimate
/// reads of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The hand intersected the object at placement.
    pub collision: bool,
    /// Colliding parts, the paper's `n_j`.
    pub n_j: usize,
    /// The trial's quality (0 for a collision).
    pub quality: f64,
}

impl Observation {
    fn of(outcome: &TrialOutcome) -> Self {
        Self {
            collision: outcome.collision,
            n_j: outcome.n_j,
            quality: outcome.quality,
        }
    }
}

/// A memo of observations by offset (and seed, when the simulation is noisy): a trial is a
/// pure function of them (module doc), so an observation found here has the bits a new
/// simulation would give. One entry per distinct point simulated, never evicted: for a
/// process with a bounded plan, such as an experiment.
type ObservationMemo = Mutex<HashMap<[u64; 4], Observation>>;

type OwsKey = (ObjectKind, u64, usize, crate::quality::ConeModel);

type OwsCache = Mutex<HashMap<OwsKey, Arc<Result<ObjectWrenchSpace, String>>>>;

fn ows_cache() -> &'static OwsCache {
    static C: OnceLock<OwsCache> = OnceLock::new();
    C.get_or_init(Default::default)
}

/// A simulator for one object.
pub struct Simulator {
    /// The object.
    pub object: GraspObject,
    /// The hand.
    pub hand: HandModel,
    /// Settings.
    pub config: SimConfig,
    bounds: OnceLock<Bounds>,
    z2d: OnceLock<f64>,
    memo: Option<ObservationMemo>,
}

impl Simulator {
    /// Reported contacts as wrench-space input: points relative to the object centre (Simox's
    /// object frame), outward normals.
    pub fn wrench_contacts(&self, contacts: &[ContactReport]) -> Vec<WrenchContact> {
        contacts
            .iter()
            .map(|c| WrenchContact {
                p: std::array::from_fn(|k| c.point[k] - self.object.center[k]),
                n: c.normal,
            })
            .collect()
    }

    /// A simulator with default settings.
    pub fn new(kind: ObjectKind) -> Self {
        Self::with_config(kind, SimConfig::default())
    }

    /// A simulator with `config`.
    pub fn with_config(kind: ObjectKind, config: SimConfig) -> Self {
        Self::with_hand(kind, config, HandModel::icub())
    }

    /// A simulator with another hand model.
    pub fn with_hand(kind: ObjectKind, config: SimConfig, hand: HandModel) -> Self {
        Self {
            object: GraspObject::new(kind),
            hand,
            config,
            bounds: OnceLock::new(),
            z2d: OnceLock::new(),
            memo: None,
        }
    }

    /// This simulator remembering every [`Simulator::observe`] result, so that a point
    /// simulated again costs a look-up. An experiment's paired runs share one per object:
    /// run `r` of each 3-D configuration starts from the same Latin hypercube, their
    /// incumbents often coincide, and with them their Monte Carlo samples, which are seeded
    /// by the point.
    pub fn with_memo(mut self) -> Self {
        self.memo = Some(Mutex::default());
        self
    }

    /// The object's wrench space (computed once per object and measure, process-wide).
    pub fn ows(&self) -> Arc<Result<ObjectWrenchSpace, String>> {
        let q = &self.config.quality;
        let key = (self.object.kind, q.mu.to_bits(), q.edges, q.cone);
        if let Some(v) = ows_cache().lock().unwrap().get(&key) {
            return v.clone();
        }
        let v = Arc::new(ObjectWrenchSpace::new(
            &self.object.ows_samples,
            self.object.lambda(),
            q,
        ));
        ows_cache().lock().unwrap().insert(key, v.clone());
        v
    }

    /// Hand frame to object frame for an offset.
    pub fn hand_pose(&self, off: Offset) -> Pose {
        let rot = Rotation::from_rotation_x(std::f32::consts::PI);
        let (gx, gy) = self.hand.grasp_center;
        let c = Vector::new(gx, gy, self.hand.palm_face_z());
        let target = Vector::new(
            off.dx as f32,
            self.object.y_mid() + off.dy as f32,
            self.object.facet_z + FACET_CLEARANCE + off.dz as f32,
        );
        Pose::from_parts(target - rot * c, rot)
    }

    fn world(&self, pose: Pose) -> HandWorld<'_> {
        let (sp, s) = self.object.shape_ref();
        HandWorld::new(
            &self.hand,
            pose,
            Obstacle {
                shape: s,
                pose: *sp,
                center: self.object.bsphere.0,
                radius: self.object.bsphere.1,
            },
        )
    }

    /// Placement and closing without the quality: (colliding parts, final joints, contacts).
    pub fn grasp_geometry(&self, off: Offset) -> (Vec<Part>, Joints, Vec<(Part, ContactReport)>) {
        let w = self.world(self.hand_pose(off));
        let q0 = [[0.0; JOINTS]; 5];
        let coll = w.colliding_parts(&q0);
        if !coll.is_empty() {
            return (coll, q0, Vec::new());
        }
        let closing = w.close(q0, &self.config.close);
        let segs = self.hand.segments(&closing.q);
        let (sp, s) = self.object.shape_ref();
        let mut contacts = Vec::new();
        for i in 0..PARTS {
            if !closing.touched[i] {
                continue;
            }
            let seg = segs[i].transformed(&w.pose);
            let cap = Capsule::new(seg.a, seg.b, self.hand.radius);
            if let Ok(Some(c)) = query::contact(&Pose::IDENTITY, &cap, sp, s, CONTACT_PREDICTION) {
                let part = Part::from_index(i);
                contacts.push((
                    part,
                    ContactReport {
                        link: part.name(),
                        point: [c.point2.x as f64, c.point2.y as f64, c.point2.z as f64],
                        normal: [c.normal2.x as f64, c.normal2.y as f64, c.normal2.z as f64],
                        gap: c.dist as f64,
                    },
                ));
            }
        }
        (Vec::new(), closing.q, contacts)
    }

    /// One trial (module rules).
    pub fn trial(&self, off: Offset, seed: u64) -> TrialOutcome {
        let (coll, q, contacts) = self.grasp_geometry(off);
        let mut out = TrialOutcome {
            object: self.object.kind,
            offset: off,
            seed,
            collision: !coll.is_empty(),
            n_j: coll.len(),
            colliding: coll.iter().map(|p| p.name()).collect(),
            quality: 0.0,
            measure: None,
            contacts: contacts.iter().map(|(_, c)| c.clone()).collect(),
            joints: q,
            lift: None,
        };
        if out.collision {
            return out;
        }
        let wc = self.wrench_contacts(&out.contacts);
        let m = match &*self.ows() {
            Ok(ows) => grasp_quality(&wc, self.object.lambda(), &self.config.quality, ows),
            Err(e) => GraspQuality::zero(format!("object wrench space: {e}"), 0),
        };
        let mut f = match self.config.measure {
            Measure::Volume => m.volume,
            Measure::Epsilon => m.epsilon.max(0.0),
        };
        if self.config.noise > 0.0 {
            let bits = off.dx.to_bits()
                ^ off.dy.to_bits().rotate_left(21)
                ^ off.dz.to_bits().rotate_left(42);
            let mut g = SplitMix64::new(mix(seed, bits));
            f = (f + self.config.noise * g.normal()).max(0.0);
        }
        out.quality = f;
        out.measure = Some(m);
        if self.config.lift {
            out.lift = Some(crate::scene::lift_check(self, off, &q, &contacts));
        }
        out
    }

    /// What a trial at `off` tells the optimiser: [`Simulator::trial`]'s collision, part
    /// count and quality, from the memo when this simulator has one
    /// ([`Simulator::with_memo`]) and has simulated the point before.
    pub fn observe(&self, off: Offset, seed: u64) -> Observation {
        let Some(memo) = &self.memo else {
            return Observation::of(&self.trial(off, seed));
        };
        let noise_seed = if self.config.noise > 0.0 { seed } else { 0 };
        let key = [
            off.dx.to_bits(),
            off.dy.to_bits(),
            off.dz.to_bits(),
            noise_seed,
        ];
        if let Some(o) = memo.lock().expect("observation memo").get(&key) {
            return *o;
        }
        let o = Observation::of(&self.trial(off, seed));
        memo.lock().expect("observation memo").insert(key, o);
        o
    }

    /// Search bounds (module doc of [`crate::objects::Bounds`]): `x` and `y` from the
    /// object's dimensions, `z` from the facet (0) to the farthest retreat, found by a 1 mm
    /// scan at `dx = dy = 0`, at which the closed hand still touches the object.
    pub fn bounds(&self) -> Bounds {
        *self.bounds.get_or_init(|| {
            let mut zmax = 0.0;
            let mut dz = 0.0;
            while dz <= 200.0 {
                let (coll, _, contacts) = self.grasp_geometry(Offset::new(0.0, 0.0, dz));
                if coll.is_empty() && !contacts.is_empty() {
                    zmax = dz;
                }
                dz += 1.0;
            }
            let hw = self.object.half_width as f64;
            let hh = 0.5 * self.object.height as f64;
            Bounds {
                x: [-hw, hw],
                y: [-hh, hh],
                z: [0.0, zmax],
            }
        })
    }

    /// The fixed `dz` of 2-D runs, "the plane where the best grasp should be" (paper
    /// Sec. 6.2): the retreat (2 mm steps over the z bounds) whose best quality over a 5 x 5
    /// grid of `(dx, dy)` across the x-y bounds is highest. (A centred-only scan would put
    /// the mug's plane beyond its handle, where nothing good is left.)
    pub fn z_2d(&self) -> f64 {
        *self.z2d.get_or_init(|| {
            let b = self.bounds();
            let _ = self.ows();
            let lin = |r: [f64; 2], i: usize| r[0] + (r[1] - r[0]) * (i as f64 + 0.5) / 5.0;
            let mut best = (f64::NEG_INFINITY, b.z[0]);
            let mut dz = b.z[0];
            while dz <= b.z[1] {
                let mut q = 0.0f64;
                for i in 0..5 {
                    for j in 0..5 {
                        let t = self.trial(Offset::new(lin(b.x, i), lin(b.y, j), dz), 0);
                        q = q.max(t.quality);
                    }
                }
                if q > best.0 {
                    best = (q, dz);
                }
                dz += 2.0;
            }
            best.1
        })
    }

    /// [`Simulator::observe`] at a point of the unit cube (see
    /// [`Simulator::offset_from_unit`]): what the Monte Carlo estimate samples.
    pub fn observe_unit(&self, u: &[f64], seed: u64) -> Observation {
        self.observe(self.offset_from_unit(u), seed)
    }

    /// The inverse of [`Simulator::offset_from_unit`]: an offset as a point of the unit cube
    /// of a `dims`-D study (2: `dz` dropped).
    pub fn unit_from_offset(&self, o: Offset, dims: usize) -> Vec<f64> {
        let b = self.bounds();
        let u = |r: [f64; 2], v: f64| (v - r[0]) / (r[1] - r[0]);
        [u(b.x, o.dx), u(b.y, o.dy), u(b.z, o.dz)][..dims].to_vec()
    }

    /// Maps a point of the unit cube (`[0,1]^2` with `z = z_2d`, or `[0,1]^3`) to an offset.
    pub fn offset_from_unit(&self, u: &[f64]) -> Offset {
        let b = self.bounds();
        let m = |r: [f64; 2], t: f64| r[0] + t * (r[1] - r[0]);
        match u {
            [x, y] => Offset::new(m(b.x, *x), m(b.y, *y), self.z_2d()),
            [x, y, z] => Offset::new(m(b.x, *x), m(b.y, *y), m(b.z, *z)),
            _ => panic!("unit point must have 2 or 3 coordinates"),
        }
    }
}
