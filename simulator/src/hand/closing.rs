//! Quasi-static closing of the hand, Simox-style (`EndEffector::closeActors`, reference
//! `grasp-simulator.md`): collision checks only, no forces, no dynamics.
//!
//! * Step 0.02 rad. Each round every chain that is still moving advances each of its
//!   flexion joints by one step (the paper's power-grasp synergy: all joints share one
//!   increment per round), proximal joint first, within the 0-90 degree limits.
//! * If a phalanx moved by that joint would then hit the object, the palm or another chain,
//!   the joint goes back (optionally bisecting the last step to the closest free angle) and
//!   stops for good. A chain is done when none of its joints moves.
//! * A phalanx whose move was stopped by the object is a contact link (one contact per
//!   link); the palm and the rigid stubs never contribute contacts.
//!
//! Everything is computed in the object frame with direct parry queries, which is exact and
//! deterministic (the rapier world in [`crate::scene`] is only used for the dynamic check).

use super::{CHAINS, FLEX_MAX, HandModel, JOINTS, Joints, PARTS, Part, Segment, segment_distance2};
use parry3d::math::{Pose, Vector};
use parry3d::query;
use parry3d::shape::{Capsule, Cuboid, Shape};

/// Closing parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CloseParams {
    /// Joint increment per round (Simox: 0.02 rad).
    pub step: f32,
    /// Bisect the last step of a stopped joint (`Some(iterations)`), Simox does not.
    pub bisect: Option<u32>,
}

impl Default for CloseParams {
    fn default() -> Self {
        Self {
            step: 0.02,
            bisect: None,
        }
    }
}

/// An obstacle in the object frame with a bounding sphere for quick rejection.
pub struct Obstacle<'a> {
    /// The object's shape.
    pub shape: &'a dyn Shape,
    /// Pose of the shape in the object frame.
    pub pose: Pose,
    /// Bounding sphere centre.
    pub center: Vector,
    /// Bounding sphere radius.
    pub radius: f32,
}

impl Obstacle<'_> {
    /// Whether the capsule `seg` (object frame) of radius `r` intersects the obstacle.
    pub fn hits(&self, seg: &Segment, r: f32) -> bool {
        let d2 = point_segment_distance2(self.center, seg);
        let reach = self.radius + r;
        if d2 > reach * reach {
            return false;
        }
        let cap = Capsule::new(seg.a, seg.b, r);
        query::intersection_test(&Pose::IDENTITY, &cap, &self.pose, self.shape)
            .map(|x| x.intersecting)
            .unwrap_or(false)
    }
}

/// Squared distance from `p` to segment `s`.
pub fn point_segment_distance2(p: Vector, s: &Segment) -> f32 {
    let d = s.b - s.a;
    let l2 = d.length_squared();
    let t = if l2 > 0.0 {
        ((p - s.a).dot(d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (s.a + d * t - p).length_squared()
}

/// The result of closing.
#[derive(Clone, Debug)]
pub struct Closing {
    /// Final joint angles.
    pub q: Joints,
    /// Parts stopped by the object (contact links), indexed by [`Part::index`].
    pub touched: [bool; PARTS],
    /// Rounds until every chain was done.
    pub rounds: usize,
}

/// Checks a hand configuration against everything; used by placement and closing.
pub struct HandWorld<'a> {
    /// The hand.
    pub hand: &'a HandModel,
    /// Hand frame to object frame.
    pub pose: Pose,
    /// The object.
    pub object: Obstacle<'a>,
    palm: Cuboid,
}

impl<'a> HandWorld<'a> {
    /// A hand at `pose` (hand frame to object frame) next to `object`.
    pub fn new(hand: &'a HandModel, pose: Pose, object: Obstacle<'a>) -> Self {
        Self {
            hand,
            pose,
            object,
            palm: Cuboid::new(hand.palm_half),
        }
    }

    /// Whether the palm intersects the object.
    pub fn palm_hits_object(&self) -> bool {
        let palm_pose = self.pose * self.hand.palm_pose();
        let c = palm_pose.translation;
        let reach = self.object.radius + self.hand.palm_half.length();
        if (c - self.object.center).length_squared() > reach * reach {
            return false;
        }
        query::intersection_test(&palm_pose, &self.palm, &self.object.pose, self.object.shape)
            .map(|x| x.intersecting)
            .unwrap_or(false)
    }

    /// Parts intersecting the object at configuration `q` (the collision count `n_j`
    /// of the paper's penalty counts them, palm included).
    pub fn colliding_parts(&self, q: &Joints) -> Vec<Part> {
        let segs = self.hand.segments(q);
        let mut out = Vec::new();
        if self.palm_hits_object() {
            out.push(Part::Palm);
        }
        for (i, s) in segs.iter().enumerate().skip(1) {
            if self
                .object
                .hits(&s.transformed(&self.pose), self.hand.radius)
            {
                out.push(Part::from_index(i));
            }
        }
        out
    }

    fn hits_palm(&self, seg: &Segment) -> bool {
        let r = self.hand.radius;
        let face = self.hand.palm_face_z();
        if seg.a.z > face + r && seg.b.z > face + r {
            return false;
        }
        let cap = Capsule::new(seg.a, seg.b, r);
        query::intersection_test(&Pose::IDENTITY, &cap, &self.hand.palm_pose(), &self.palm)
            .map(|x| x.intersecting)
            .unwrap_or(false)
    }

    /// Whether phalanx `joint` of `chain` (hand-frame segment `seg`) hits another chain.
    fn hits_other_chain(&self, chain: usize, seg: &Segment, segs: &[Segment; PARTS]) -> bool {
        // Fingers move in parallel planes at least 15.4 mm apart (> 2 radii), so only the
        // thumb can meet another chain; it can reach the index and the middle finger.
        let others: &[usize] = match chain {
            0 => &[1, 2],
            1 | 2 => &[0],
            _ => return false,
        };
        let lim = 4.0 * self.hand.radius * self.hand.radius;
        others
            .iter()
            .any(|&o| (0..4).any(|k| segment_distance2(seg, &segs[1 + o * 4 + k]) < lim))
    }

    /// Checks the phalanges `from..3` of `chain`; returns (any collision, object hits).
    fn check_chain(&self, chain: usize, from: usize, q: &Joints) -> (bool, [bool; JOINTS]) {
        let segs = self.hand.segments(q);
        let mut any = false;
        let mut obj = [false; JOINTS];
        for k in from..JOINTS {
            let s = segs[2 + chain * 4 + k];
            if self
                .object
                .hits(&s.transformed(&self.pose), self.hand.radius)
            {
                any = true;
                obj[k] = true;
            } else if (k >= 1 && self.hits_palm(&s)) || self.hits_other_chain(chain, &s, &segs) {
                any = true;
            }
        }
        (any, obj)
    }

    /// Closes the hand from `q0` with the power-grasp synergy (module rules).
    pub fn close(&self, q0: Joints, params: &CloseParams) -> Closing {
        let mut q = q0;
        let mut stopped = [[false; JOINTS]; CHAINS];
        let mut done = [false; CHAINS];
        let mut touched = [false; PARTS];
        let mut rounds = 0;
        while done.iter().any(|d| !d) {
            rounds += 1;
            for c in 0..CHAINS {
                if done[c] {
                    continue;
                }
                let mut moved = false;
                for j in 0..JOINTS {
                    if stopped[c][j] {
                        continue;
                    }
                    let old = q[c][j];
                    let new = (old + params.step).min(FLEX_MAX);
                    if new <= old {
                        stopped[c][j] = true;
                        continue;
                    }
                    q[c][j] = new;
                    let (hit, obj) = self.check_chain(c, j, &q);
                    if hit {
                        q[c][j] = old;
                        if let Some(iters) = params.bisect {
                            let (mut lo, mut hi) = (old, new);
                            for _ in 0..iters {
                                let mid = 0.5 * (lo + hi);
                                q[c][j] = mid;
                                if self.check_chain(c, j, &q).0 {
                                    hi = mid;
                                } else {
                                    lo = mid;
                                }
                            }
                            q[c][j] = lo;
                        }
                        stopped[c][j] = true;
                        for (k, &o) in obj.iter().enumerate() {
                            if o {
                                touched[Part::Phalanx { chain: c, joint: k }.index()] = true;
                            }
                        }
                    } else {
                        moved = true;
                        if new >= FLEX_MAX {
                            stopped[c][j] = true;
                        }
                    }
                }
                if !moved {
                    done[c] = true;
                }
            }
        }
        Closing { q, touched, rounds }
    }
}
