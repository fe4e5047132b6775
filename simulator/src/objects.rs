//! The three test objects of the paper (glass, bottle, mug), built from parry primitives
//! because no meshes are available (reference `grasp-simulator.md`, "Objects and search
//! space"). Sizes are typical ones within the reference's ranges (mm):
//!
//! | object | shape |
//! |---|---|
//! | glass | cylinder, diameter 66, height 110 |
//! | bottle | body diameter 68, 0-150; shoulder cone to diameter 28 at 180; neck diameter 28 up to 220 |
//! | mug | body diameter 80, height 92; C-shaped handle of 6 mm radius capsules, 56 tall, protruding 30 on the searched facet |
//!
//! Object frame: `+Y` up along the axis, bottom at `y = 0`, axis at `x = z = 0`; the searched
//! facet faces `+Z` (the mug's handle points to `+Z`, so it lies inside the 3-D search
//! space, as in the paper's Sec. 6.1).

use crate::quality::WrenchContact;
use crate::rng::SplitMix64;
use parry3d::math::{Pose, Vector};
use parry3d::shape::{Capsule, Compound, Cone, Cylinder, Shape, SharedShape};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// The objects.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum ObjectKind {
    /// A drinking glass.
    Glass,
    /// A bottle with a neck.
    Bottle,
    /// A mug with its handle on the searched facet.
    Mug,
}

impl ObjectKind {
    /// All objects.
    pub const ALL: [ObjectKind; 3] = [ObjectKind::Glass, ObjectKind::Bottle, ObjectKind::Mug];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Glass => "glass",
            ObjectKind::Bottle => "bottle",
            ObjectKind::Mug => "mug",
        }
    }
}

impl std::str::FromStr for ObjectKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "glass" => Ok(ObjectKind::Glass),
            "bottle" => Ok(ObjectKind::Bottle),
            "mug" => Ok(ObjectKind::Mug),
            o => Err(format!("unknown object {o:?} (glass, bottle, mug)")),
        }
    }
}

impl std::fmt::Display for ObjectKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A primitive of an object, in the object frame.
#[derive(Clone, Debug)]
pub enum Primitive {
    /// Cylinder along `Y`: centre, half height, radius.
    Cylinder {
        /// Centre.
        center: Vector,
        /// Half height.
        half_height: f32,
        /// Radius.
        radius: f32,
    },
    /// Cone along `Y`, apex up: centre, half height, base radius.
    Cone {
        /// Centre (half way between base and apex).
        center: Vector,
        /// Half height.
        half_height: f32,
        /// Base radius.
        radius: f32,
    },
    /// Capsule between two points.
    Capsule {
        /// First end.
        a: Vector,
        /// Second end.
        b: Vector,
        /// Radius.
        radius: f32,
    },
}

impl Primitive {
    /// Parry pose and shape.
    pub fn shape(&self) -> (Pose, SharedShape) {
        match *self {
            Primitive::Cylinder {
                center,
                half_height,
                radius,
            } => (
                Pose::from_translation(center),
                SharedShape::new(Cylinder::new(half_height, radius)),
            ),
            Primitive::Cone {
                center,
                half_height,
                radius,
            } => (
                Pose::from_translation(center),
                SharedShape::new(Cone::new(half_height, radius)),
            ),
            Primitive::Capsule { a, b, radius } => {
                (Pose::IDENTITY, SharedShape::new(Capsule::new(a, b, radius)))
            }
        }
    }

    /// Centroid of the primitive's surface.
    fn surface_centroid(&self) -> [f64; 3] {
        let v = |p: Vector| [p.x as f64, p.y as f64, p.z as f64];
        match *self {
            Primitive::Cylinder { center, .. } => v(center),
            Primitive::Capsule { a, b, .. } => v((a + b) * 0.5),
            Primitive::Cone {
                center,
                half_height,
                radius,
            } => {
                let (h, r) = (2.0 * half_height as f64, radius as f64);
                let lat = std::f64::consts::PI * r * (r * r + h * h).sqrt();
                let base = std::f64::consts::PI * r * r;
                let y0 = center.y as f64 - half_height as f64;
                // lateral surface centroid at h/3 above the base
                let y = (lat * (y0 + h / 3.0) + base * y0) / (lat + base);
                [center.x as f64, y, center.z as f64]
            }
        }
    }

    fn area(&self) -> f64 {
        match *self {
            Primitive::Cylinder {
                half_height,
                radius,
                ..
            } => {
                let (h, r) = (half_height as f64, radius as f64);
                TAU * r * 2.0 * h + TAU * r * r
            }
            Primitive::Cone {
                half_height,
                radius,
                ..
            } => {
                let (h, r) = (2.0 * half_height as f64, radius as f64);
                std::f64::consts::PI * r * (r * r + h * h).sqrt() + std::f64::consts::PI * r * r
            }
            Primitive::Capsule { a, b, radius } => {
                let (l, r) = ((b - a).length() as f64, radius as f64);
                TAU * r * l + 2.0 * TAU * r * r
            }
        }
    }

    /// A random surface point and its outward normal (area-uniform), in the object frame.
    fn sample(&self, g: &mut SplitMix64) -> ([f64; 3], [f64; 3]) {
        match *self {
            Primitive::Cylinder {
                center,
                half_height,
                radius,
            } => {
                let (h, r) = (half_height as f64, radius as f64);
                let c = [center.x as f64, center.y as f64, center.z as f64];
                let side = TAU * r * 2.0 * h;
                let cap = std::f64::consts::PI * r * r;
                let u = g.uniform() * (side + 2.0 * cap);
                if u < side {
                    let th = g.uniform() * TAU;
                    let y = (g.uniform() * 2.0 - 1.0) * h;
                    (
                        [c[0] + r * th.cos(), c[1] + y, c[2] + r * th.sin()],
                        [th.cos(), 0.0, th.sin()],
                    )
                } else {
                    let top = u >= side + cap;
                    let s = if top { 1.0 } else { -1.0 };
                    let rr = r * g.uniform().sqrt();
                    let th = g.uniform() * TAU;
                    (
                        [c[0] + rr * th.cos(), c[1] + s * h, c[2] + rr * th.sin()],
                        [0.0, s, 0.0],
                    )
                }
            }
            Primitive::Cone {
                center,
                half_height,
                radius,
            } => {
                let (h, r) = (2.0 * half_height as f64, radius as f64);
                let c = [center.x as f64, center.y as f64, center.z as f64];
                let base_y = c[1] - half_height as f64;
                let slant = (r * r + h * h).sqrt();
                let lat = std::f64::consts::PI * r * slant;
                let base = std::f64::consts::PI * r * r;
                let th = g.uniform() * TAU;
                if g.uniform() * (lat + base) < lat {
                    // distance from apex uniform in area: t = sqrt(u)
                    let t = g.uniform().sqrt();
                    let rr = r * t;
                    let y = base_y + h * (1.0 - t);
                    let (nr, ny) = (h / slant, r / slant);
                    (
                        [c[0] + rr * th.cos(), y, c[2] + rr * th.sin()],
                        [nr * th.cos(), ny, nr * th.sin()],
                    )
                } else {
                    let rr = r * g.uniform().sqrt();
                    (
                        [c[0] + rr * th.cos(), base_y, c[2] + rr * th.sin()],
                        [0.0, -1.0, 0.0],
                    )
                }
            }
            Primitive::Capsule { a, b, radius } => {
                let r = radius as f64;
                let a3 = [a.x as f64, a.y as f64, a.z as f64];
                let d = b - a;
                let l = d.length() as f64;
                let axis = {
                    let n = d.normalize();
                    [n.x as f64, n.y as f64, n.z as f64]
                };
                let (t1, t2) = crate::quality::tangents(axis);
                let side = TAU * r * l;
                let sph = 2.0 * TAU * r * r;
                if g.uniform() * (side + sph) < side {
                    let th = g.uniform() * TAU;
                    let s = g.uniform() * l;
                    let n: [f64; 3] = std::array::from_fn(|k| th.cos() * t1[k] + th.sin() * t2[k]);
                    (std::array::from_fn(|k| a3[k] + s * axis[k] + r * n[k]), n)
                } else {
                    // uniform direction on the sphere, placed on the matching end
                    let z = 2.0 * g.uniform() - 1.0;
                    let th = g.uniform() * TAU;
                    let q = (1.0 - z * z).sqrt();
                    let n = [q * th.cos(), q * th.sin(), z];
                    let along: f64 = n.iter().zip(&axis).map(|(x, y)| x * y).sum();
                    let base = if along > 0.0 { l } else { 0.0 };
                    (
                        std::array::from_fn(|k| a3[k] + base * axis[k] + r * n[k]),
                        n,
                    )
                }
            }
        }
    }
}

/// The search box of an object (mm), offsets from the canonical pose in the object frame:
/// `dx` along `X` (across the facet), `dy` along `Y` (the axis), `dz` along `+Z` (retreat
/// from the facet along the approach direction).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// `[lo, hi]` of `dx`.
    pub x: [f64; 2],
    /// `[lo, hi]` of `dy`.
    pub y: [f64; 2],
    /// `[lo, hi]` of `dz`.
    pub z: [f64; 2],
}

/// An object with everything the simulator needs.
pub struct GraspObject {
    /// Which object.
    pub kind: ObjectKind,
    /// Its primitives.
    pub primitives: Vec<Primitive>,
    /// Pose of [`GraspObject::shape`] in the object frame.
    pub shape_pose: Pose,
    /// The collision shape (a single primitive or a compound).
    pub shape: SharedShape,
    /// Bounding sphere (centre, radius), object frame.
    pub bsphere: (Vector, f32),
    /// Axis-aligned bounds (min, max), object frame.
    pub aabb: (Vector, Vector),
    /// Wrench-space centre: area-weighted centroid of the primitives' surfaces (Simox: mean
    /// of the mesh vertices, which for an even tessellation is the surface centroid).
    pub center: [f64; 3],
    /// Largest bounding-box side `L` (torque scale `2 / L`).
    pub l_max: f64,
    /// Object-wrench-space samples (point relative to the centre, outward normal).
    pub ows_samples: Vec<WrenchContact>,
    /// `z` of the searched facet's surface (the body, not the mug's handle).
    pub facet_z: f32,
    /// Half the body's width (x bound).
    pub half_width: f32,
    /// Height (y bounds are +-height/2 about mid-height).
    pub height: f32,
}

/// Number of object-wrench-space samples (Simox: up to 300).
pub const OWS_SAMPLES: usize = 300;

impl GraspObject {
    /// Builds an object.
    pub fn new(kind: ObjectKind) -> Self {
        let v = Vector::new;
        let (prims, half_width, height) = match kind {
            ObjectKind::Glass => (
                vec![Primitive::Cylinder {
                    center: v(0.0, 55.0, 0.0),
                    half_height: 55.0,
                    radius: 33.0,
                }],
                33.0,
                110.0,
            ),
            ObjectKind::Bottle => (
                vec![
                    Primitive::Cylinder {
                        center: v(0.0, 75.0, 0.0),
                        half_height: 75.0,
                        radius: 34.0,
                    },
                    // base r 34 at y 150, r 14 at y 180, apex at y 201
                    Primitive::Cone {
                        center: v(0.0, 175.5, 0.0),
                        half_height: 25.5,
                        radius: 34.0,
                    },
                    Primitive::Cylinder {
                        center: v(0.0, 198.5, 0.0),
                        half_height: 21.5,
                        radius: 14.0,
                    },
                ],
                34.0,
                220.0,
            ),
            ObjectKind::Mug => {
                let mut p = vec![Primitive::Cylinder {
                    center: v(0.0, 46.0, 0.0),
                    half_height: 46.0,
                    radius: 40.0,
                }];
                // C-shaped handle in the plane x = 0, (y, z) polyline, radius 6
                let pts = [
                    (68.0, 36.0),
                    (68.0, 58.0),
                    (60.0, 64.0),
                    (32.0, 64.0),
                    (24.0, 58.0),
                    (24.0, 36.0),
                ];
                for w in pts.windows(2) {
                    p.push(Primitive::Capsule {
                        a: v(0.0, w[0].0, w[0].1),
                        b: v(0.0, w[1].0, w[1].1),
                        radius: 6.0,
                    });
                }
                (p, 40.0, 92.0)
            }
        };
        let parts: Vec<(Pose, SharedShape)> = prims.iter().map(|p| p.shape()).collect();
        let (shape_pose, shape) = if parts.len() == 1 {
            parts[0].clone()
        } else {
            (
                Pose::IDENTITY,
                SharedShape::new(Compound::new(parts.clone())),
            )
        };
        let aabb = shape.compute_aabb(&shape_pose);
        let (mn, mx) = (aabb.mins, aabb.maxs);
        let bs_c = (mn + mx) * 0.5;
        let bs_r = (mx - mn).length() * 0.5;
        let ext = mx - mn;
        let l_max = ext.x.max(ext.y).max(ext.z) as f64;

        // surface samples on the outer surface: reject a sample if a point 0.5 mm outside it
        // is inside another primitive (internal faces of the compound)
        let areas: Vec<f64> = prims.iter().map(|p| p.area()).collect();
        let total: f64 = areas.iter().sum();
        let mut g = SplitMix64::new(0x0B5_u64 ^ kind as u64);
        let draw = |count: usize, g: &mut SplitMix64| {
            let mut out = Vec::with_capacity(count);
            while out.len() < count {
                let mut u = g.uniform() * total;
                let mut i = 0;
                while i + 1 < prims.len() && u >= areas[i] {
                    u -= areas[i];
                    i += 1;
                }
                let (p, n) = prims[i].sample(g);
                let probe = Vector::new(
                    (p[0] + 0.5 * n[0]) as f32,
                    (p[1] + 0.5 * n[1]) as f32,
                    (p[2] + 0.5 * n[2]) as f32,
                );
                let internal = parts
                    .iter()
                    .enumerate()
                    .any(|(j, (ps, s))| j != i && s.contains_point(ps, probe));
                if !internal {
                    out.push((p, n));
                }
            }
            out
        };
        // centre: area-weighted surface centroid of the primitives (exact for the glass)
        let mut center = [0.0; 3];
        for (p, a) in prims.iter().zip(&areas) {
            let c = p.surface_centroid();
            for k in 0..3 {
                center[k] += a * c[k] / total;
            }
        }
        let ows_samples = draw(OWS_SAMPLES, &mut g)
            .into_iter()
            .map(|(p, n)| WrenchContact {
                p: std::array::from_fn(|k| p[k] - center[k]),
                n,
            })
            .collect();
        let facet_z = half_width;
        Self {
            kind,
            primitives: prims,
            shape_pose,
            shape,
            bsphere: (bs_c, bs_r),
            aabb: (mn, mx),
            center,
            l_max,
            ows_samples,
            facet_z,
            half_width,
            height,
        }
    }

    /// Torque scale `lambda = 2 / L` (Simox).
    pub fn lambda(&self) -> f64 {
        2.0 / self.l_max
    }

    /// Mid-height of the object (the canonical pose's `y`).
    pub fn y_mid(&self) -> f32 {
        0.5 * self.height
    }

    /// Shape as `&dyn Shape` with its pose.
    pub fn shape_ref(&self) -> (&Pose, &dyn Shape) {
        (&self.shape_pose, &*self.shape)
    }
}
