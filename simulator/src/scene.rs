//! The scene as a rapier3d world, and the `--lift` dynamic check.
//!
//! The quality of the paper is the quasi-static wrench-space measure of [`crate::quality`];
//! this check is shown next to it, never instead of it. After closing, the hand is frozen
//! (one fixed body carrying the palm, stubs and phalanges as colliders), the object becomes
//! a dynamic body (density of water, friction `mu` = the measure's 0.35), gravity acts along
//! the object's `-Y` for one simulated second (240 steps of 1/240 s), and we report how far
//! the object's centre moved. Simox's closing stops each link one step before touching, so
//! a rigid frozen hand would not squeeze; to stand in for the grip force, each contact link
//! is pushed `GRIP_MM` into the object along the contact normal before the object is
//! released, and rapier's contact solver turns that overlap into normal forces.
//! Units: millimetres, kilograms, seconds.

use crate::hand::{Joints, PARTS, Part};
use crate::trial::{ContactReport, LiftReport, Offset, Simulator};
use rapier3d::prelude::*;

/// Preload of each contact link into the object (mm).
pub const GRIP_MM: f32 = 1.0;
/// Displacement under which the object counts as held (mm).
pub const HELD_MM: f64 = 10.0;

/// A rapier world with the frozen hand and the object.
pub struct Scene {
    /// The world.
    pub world: PhysicsWorld,
    /// The object's body.
    pub object: RigidBodyHandle,
    /// The hand's (fixed) body.
    pub hand: RigidBodyHandle,
}

/// Builds the scene for a closed hand (`q`) at offset `off`.
pub fn build(
    sim: &Simulator,
    off: Offset,
    q: &Joints,
    contacts: &[(Part, ContactReport)],
) -> Scene {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, -9810.0, 0.0);
    world.integration_parameters.dt = 1.0 / 240.0;
    world.integration_parameters.length_unit = 100.0;
    let mu = sim.config.quality.mu as f32;

    let object = world.insert_body(RigidBodyBuilder::dynamic().ccd_enabled(true));
    for p in &sim.object.primitives {
        let (pose, shape) = p.shape();
        world.insert_collider(
            ColliderBuilder::new(shape)
                .position(pose)
                .density(1e-6)
                .friction(mu),
            Some(object),
        );
    }

    let hand = world.insert_body(RigidBodyBuilder::fixed());
    let pose = sim.hand_pose(off);
    world.insert_collider(
        ColliderBuilder::cuboid(
            sim.hand.palm_half.x,
            sim.hand.palm_half.y,
            sim.hand.palm_half.z,
        )
        .position(pose * sim.hand.palm_pose())
        .friction(mu),
        Some(hand),
    );
    let segs = sim.hand.segments(q);
    for i in 1..PARTS {
        let part = Part::from_index(i);
        let mut s = segs[i].transformed(&pose);
        if let Some((_, c)) = contacts.iter().find(|(p, _)| *p == part) {
            let n = Vector::new(c.normal[0] as f32, c.normal[1] as f32, c.normal[2] as f32);
            let push = -n * (GRIP_MM + c.gap.max(0.0) as f32);
            s.a += push;
            s.b += push;
        }
        world.insert_collider(
            ColliderBuilder::capsule_from_endpoints(s.a, s.b, sim.hand.radius).friction(mu),
            Some(hand),
        );
    }
    Scene {
        world,
        object,
        hand,
    }
}

/// Runs the dynamic check (module rules).
pub fn lift_check(
    sim: &Simulator,
    off: Offset,
    q: &Joints,
    contacts: &[(Part, ContactReport)],
) -> LiftReport {
    let mut scene = build(sim, off, q, contacts);
    let c0 = Vector::new(
        sim.object.center[0] as f32,
        sim.object.center[1] as f32,
        sim.object.center[2] as f32,
    );
    let steps = 240;
    for _ in 0..steps {
        scene.world.step();
    }
    let body = &scene.world.bodies[scene.object];
    let p = body.position();
    let c1 = p.transform_point(c0);
    let slip = (c1 - c0).length() as f64;
    let mut angle = p.rotation.to_axis_angle().1.abs() as f64;
    if angle > std::f64::consts::PI {
        angle = std::f64::consts::TAU - angle;
    }
    LiftReport {
        held: slip < HELD_MM,
        slip_mm: slip,
        rotation_deg: angle.to_degrees(),
        seconds: steps as f64 * scene.world.integration_parameters.dt as f64,
    }
}
