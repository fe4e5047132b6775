//! An iCub-like right hand: palm, thumb with its opposition preset, four fingers, three
//! flexion joints per finger, links as capsules (reference `grasp-simulator.md`, iCub right
//! hand in Simox; lengths in millimetres).
//!
//! Hand frame (mm): origin at the wrist end of the palm, `x` from the wrist towards the
//! knuckles, `y` across the palm from the index (-) to the little finger (+), `z` out of the
//! palm on the grasping side. The palm is a 65 x 52 x 20 mm box whose grasping face is the
//! plane `z = -1` (flush with the top of the finger capsules).
//!
//! Each chain is `base --(first offset, rigid "stub")--> J1 --L1--> J2 --L2--> J3 --L3--> tip`,
//! the three phalanx lengths being the table's "J2 / J3 / tip" columns. A phalanx with
//! cumulative flexion `phi` points along `cos(phi) u + sin(phi) w`:
//! * fingers: the stub and `u` along `+x`, `w = +z` (they curl over the palm), abduction 0;
//! * thumb: the stub along `-y` (to the radial side of the palm), `u = -x`, and the
//!   opposition preset `theta = 1.3 rad` tilts its flexion plane: `w = (0, cos theta, sin theta)`
//!   (`theta = 0`: the thumb sweeps in the palm plane; `pi/2`: it opposes the fingers in their
//!   own plane). This stand-in replaces Simox's meshes and exact thumb kinematics, which are
//!   not available here; the dimensions are the table's.

pub mod closing;

use parry3d::math::{Pose, Vector};
use serde::{Deserialize, Serialize};

/// Number of chains (thumb, index, middle, ring, little).
pub const CHAINS: usize = 5;
/// Flexion joints per chain.
pub const JOINTS: usize = 3;
/// Parts: palm + per chain a stub and three phalanges.
pub const PARTS: usize = 1 + CHAINS * (1 + JOINTS);
/// Flexion limit (Simox iCub: 0-90 degrees).
pub const FLEX_MAX: f32 = std::f32::consts::FRAC_PI_2;
/// Opposition preset of the thumb (rad).
pub const THUMB_OPPOSITION: f32 = 1.3;

/// Names of the chains.
pub const CHAIN_NAMES: [&str; CHAINS] = ["thumb", "index", "middle", "ring", "little"];

/// One part of the hand: the palm, a rigid stub, or a phalanx (`joint` 0..3, proximal first).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "part", rename_all = "snake_case")]
pub enum Part {
    /// The palm box.
    Palm,
    /// The rigid segment from a chain's base to its first flexion joint.
    Stub {
        /// Chain index (0 thumb .. 4 little).
        chain: usize,
    },
    /// The phalanx moved by flexion joint `joint` of `chain`.
    Phalanx {
        /// Chain index (0 thumb .. 4 little).
        chain: usize,
        /// Joint index (0 proximal .. 2 distal).
        joint: usize,
    },
}

impl Part {
    /// Dense index `0..PARTS`.
    pub fn index(self) -> usize {
        match self {
            Part::Palm => 0,
            Part::Stub { chain } => 1 + chain * 4,
            Part::Phalanx { chain, joint } => 2 + chain * 4 + joint,
        }
    }

    /// Inverse of [`Part::index`].
    pub fn from_index(i: usize) -> Part {
        if i == 0 {
            Part::Palm
        } else {
            let chain = (i - 1) / 4;
            match (i - 1) % 4 {
                0 => Part::Stub { chain },
                j => Part::Phalanx {
                    chain,
                    joint: j - 1,
                },
            }
        }
    }

    /// Human-readable name, e.g. `index.2`.
    pub fn name(self) -> String {
        match self {
            Part::Palm => "palm".into(),
            Part::Stub { chain } => format!("{}.stub", CHAIN_NAMES[chain]),
            Part::Phalanx { chain, joint } => format!("{}.{}", CHAIN_NAMES[chain], joint + 1),
        }
    }
}

/// Geometry of one chain.
#[derive(Clone, Debug)]
pub struct ChainSpec {
    /// Base in the hand frame (mm).
    pub base: Vector,
    /// Direction of the rigid first offset.
    pub stub_dir: Vector,
    /// First offset (base to J1), mm.
    pub first_offset: f32,
    /// Phalanx lengths (J1-J2, J2-J3, J3-tip), mm.
    pub phalanges: [f32; 3],
    /// Phalanx direction at zero flexion.
    pub u: Vector,
    /// Direction the chain curls towards.
    pub w: Vector,
}

/// The hand model.
#[derive(Clone, Debug)]
pub struct HandModel {
    /// Thumb, index, middle, ring, little.
    pub chains: [ChainSpec; CHAINS],
    /// Capsule radius of stubs and phalanges (mm).
    pub radius: f32,
    /// Palm box centre in the hand frame.
    pub palm_center: Vector,
    /// Palm box half extents.
    pub palm_half: Vector,
    /// The grasp centre on the palm face (hand frame `x`, `y`) that the canonical pose puts
    /// on the facet: between the thumb's and the fingers' first joints, mid-way across the
    /// chains.
    pub grasp_center: (f32, f32),
}

/// Flexion angles, `q[chain][joint]` in radians.
pub type Joints = [[f32; JOINTS]; CHAINS];

/// A capsule segment (hand or object frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start point.
    pub a: Vector,
    /// End point.
    pub b: Vector,
}

impl Segment {
    /// Maps both ends by `pose`.
    pub fn transformed(&self, pose: &Pose) -> Segment {
        Segment {
            a: pose.transform_point(self.a),
            b: pose.transform_point(self.b),
        }
    }
}

impl Default for HandModel {
    fn default() -> Self {
        Self::icub()
    }
}

impl HandModel {
    /// The iCub right hand (Simox dimensions, reference table).
    pub fn icub() -> Self {
        let x = Vector::X;
        let z = Vector::Z;
        let finger = |bx, by, bz, off, l: [f32; 3]| ChainSpec {
            base: Vector::new(bx, by, bz),
            stub_dir: x,
            first_offset: off,
            phalanges: l,
            u: x,
            w: z,
        };
        let th = THUMB_OPPOSITION;
        let thumb = ChainSpec {
            base: Vector::new(39.0, -12.0, 2.5),
            stub_dir: -Vector::Y,
            first_offset: 21.1,
            phalanges: [26.0, 22.0, 18.0],
            u: -x,
            w: Vector::new(0.0, th.cos(), th.sin()),
        };
        Self {
            chains: [
                thumb,
                finger(64.25, -26.22, -6.7, 14.8, [25.9, 22.0, 18.0]),
                finger(65.0, -9.77, -7.6, 15.3, [25.8, 25.8, 18.0]),
                finger(64.13, 5.65, -7.0, 14.8, [25.9, 22.0, 18.0]),
                finger(62.11, 24.54, -6.0, 14.8, [21.9, 19.0, 18.0]),
            ],
            radius: 6.0,
            palm_center: Vector::new(32.5, 0.0, -11.0),
            palm_half: Vector::new(32.5, 26.0, 10.0),
            grasp_center: (60.0, -4.3),
        }
    }

    /// The mirror image of this hand through its `y-z` plane (`x -> -x`): a left hand whose
    /// fingers point along `-x`. Used to check the landscape's mirror symmetry.
    pub fn mirrored_x(&self) -> Self {
        let m = |v: Vector| Vector::new(-v.x, v.y, v.z);
        let mut h = self.clone();
        for c in &mut h.chains {
            c.base = m(c.base);
            c.stub_dir = m(c.stub_dir);
            c.u = m(c.u);
            c.w = m(c.w);
        }
        h.palm_center = m(h.palm_center);
        h.grasp_center.0 = -h.grasp_center.0;
        h
    }

    /// The z of the palm's grasping face in the hand frame.
    pub fn palm_face_z(&self) -> f32 {
        self.palm_center.z + self.palm_half.z
    }

    /// Forward kinematics of one chain: stub and the three phalanx segments.
    pub fn chain_segments(&self, chain: usize, q: &[f32; JOINTS]) -> [Segment; 4] {
        let c = &self.chains[chain];
        let j1 = c.base + c.stub_dir * c.first_offset;
        let mut out = [Segment { a: c.base, b: j1 }; 4];
        let mut p = j1;
        let mut phi = 0.0f32;
        for k in 0..JOINTS {
            phi += q[k];
            let d = c.u * phi.cos() + c.w * phi.sin();
            let np = p + d * c.phalanges[k];
            out[k + 1] = Segment { a: p, b: np };
            p = np;
        }
        out
    }

    /// All capsule parts (index `1..PARTS`; entry 0, the palm, is a zero segment).
    pub fn segments(&self, q: &Joints) -> [Segment; PARTS] {
        let mut out = [Segment {
            a: Vector::ZERO,
            b: Vector::ZERO,
        }; PARTS];
        for c in 0..CHAINS {
            let s = self.chain_segments(c, &q[c]);
            for (k, seg) in s.into_iter().enumerate() {
                out[1 + c * 4 + k] = seg;
            }
        }
        out
    }

    /// Palm pose in the hand frame (axis aligned box).
    pub fn palm_pose(&self) -> Pose {
        Pose::from_translation(self.palm_center)
    }
}

/// Squared distance between segments `p1q1` and `p2q2` (Ericson, Real-Time Collision
/// Detection, 5.1.9).
pub fn segment_distance2(s1: &Segment, s2: &Segment) -> f32 {
    let d1 = s1.b - s1.a;
    let d2 = s2.b - s2.a;
    let r = s1.a - s2.a;
    let a = d1.dot(d1);
    let e = d2.dot(d2);
    let f = d2.dot(r);
    let eps = 1e-9;
    let (s, t);
    if a <= eps && e <= eps {
        return r.dot(r);
    }
    if a <= eps {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= eps {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let mut ss = if denom > eps {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut tt = (b * ss + f) / e;
            if tt < 0.0 {
                tt = 0.0;
                ss = (-c / a).clamp(0.0, 1.0);
            } else if tt > 1.0 {
                tt = 1.0;
                ss = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = ss;
            t = tt;
        }
    }
    let c1 = s1.a + d1 * s;
    let c2 = s2.a + d2 * t;
    (c1 - c2).length_squared()
}
