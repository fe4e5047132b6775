//! Issue-5 tests of the simulator. Every assertion compares computed values with
//! analytic ones or with another computation; none repeats a stored result.

use grasp_sim::hand::closing::{CloseParams, HandWorld, Obstacle};
use grasp_sim::hand::{HandModel, JOINTS};
use grasp_sim::quality::{
    self, ConeModel, QualityParams, WrenchContact, cone_edges, grasp_quality, hull6, reduce_exact,
    wrench_points,
};
use grasp_sim::{ObjectKind, Offset, SimConfig, Simulator};
use parry3d::math::{Pose, Vector};
use parry3d::shape::Cylinder;

#[test]
fn cross_polytope_hull_volume_and_offsets() {
    let mut pts = Vec::new();
    for i in 0..6 {
        for s in [-1.0, 1.0] {
            let mut p = [0.0; 6];
            p[i] = s;
            pts.push(p);
        }
    }
    let h = hull6(&pts).unwrap();
    let exact = 64.0 / 720.0; // 2^6 / 6!
    assert!(
        (h.volume - exact).abs() < 1e-6 * exact,
        "volume {}",
        h.volume
    );
    assert_eq!(h.facets.len(), 64);
    let off = h.min_offset_from(&[0.0; 6]);
    assert!((off - 1.0 / 6f64.sqrt()).abs() < 1e-6, "offset {off}");
    assert!(h.contains_origin(1e-9));
    // shifted so the origin is outside: not force closure
    let moved: Vec<_> = pts
        .iter()
        .map(|p| {
            let mut q = *p;
            q[0] += 2.0;
            q
        })
        .collect();
    assert!(!hull6(&moved).unwrap().contains_origin(1e-9));
}

#[test]
fn cone_edges_have_the_documented_half_angle() {
    let n = [0.3f64, -0.4, 0.866_025_4];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let n = [n[0] / l, n[1] / l, n[2] / l];
    for (cone, want) in [
        (ConeModel::Simox, 45f64.to_radians()),
        (ConeModel::True, 0.35f64.atan()),
    ] {
        let q = QualityParams {
            cone,
            ..QualityParams::default()
        };
        let e = cone_edges(n, &q);
        assert_eq!(e.len(), 8);
        for v in e {
            let c = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
            assert!(
                (c.acos() - want).abs() < 1e-9,
                "{cone:?}: {} vs {}",
                c.acos(),
                want
            );
        }
    }
}

/// One hinge (the index finger's proximal joint, the other phalanges shrunk to nothing)
/// closes onto a cylinder; it must stop at the analytic first-contact angle.
#[test]
fn hinge_closes_onto_cylinder_at_analytic_angle() {
    let mut hand = HandModel::icub();
    // move every other chain far away, shrink the index's stub and distal phalanges
    for (c, ch) in hand.chains.iter_mut().enumerate() {
        if c != 1 {
            ch.base += Vector::new(0.0, 5000.0 * c as f32, 0.0);
        }
    }
    let l1 = 40.0f32;
    hand.chains[1].base = Vector::new(100.0, 0.0, 0.0);
    hand.chains[1].first_offset = 1e-3;
    hand.chains[1].phalanges = [l1, 1e-3, 1e-3];
    let r = hand.radius;
    let hinge = hand.chains[1].base + hand.chains[1].stub_dir * 1e-3;
    // cylinder along y, centre (cx, cz) relative to the hinge
    let (cx, cz, rad) = (20.0f32, 30.0f32, 8.0f32);
    let cyl = Cylinder::new(200.0, rad);
    let center = hinge + Vector::new(cx, 0.0, cz);
    fn obstacle(cyl: &Cylinder, center: Vector) -> Obstacle<'_> {
        Obstacle {
            shape: cyl,
            pose: Pose::from_translation(center),
            center,
            radius: 210.0,
        }
    }
    // analytic: distance from the axis to the link's line equals rad + r
    let d = (cx * cx + cz * cz).sqrt() as f64;
    let phi = (cz as f64).atan2(cx as f64) - ((rad + r) as f64 / d).asin();
    let q0 = [[0.0; JOINTS]; 5];

    let w = HandWorld::new(&hand, Pose::IDENTITY, obstacle(&cyl, center));
    let c = w.close(q0, &CloseParams::default());
    let q = c.q[1][0] as f64;
    assert!(
        q <= phi + 1e-4 && q > phi - 0.02 - 1e-4,
        "stepped: {q} vs {phi}"
    );
    assert!(c.touched[grasp_sim::hand::Part::Phalanx { chain: 1, joint: 0 }.index()]);

    let w = HandWorld::new(&hand, Pose::IDENTITY, obstacle(&cyl, center));
    let c = w.close(
        q0,
        &CloseParams {
            bisect: Some(12),
            ..CloseParams::default()
        },
    );
    let qb = c.q[1][0] as f64;
    assert!((qb - phi).abs() < 2e-4, "bisected: {qb} vs {phi}");
}

#[test]
fn far_hand_has_no_collision_and_zero_quality() {
    let sim = Simulator::new(ObjectKind::Glass);
    let o = sim.trial(Offset::new(0.0, 0.0, 400.0), 1);
    assert!(!o.collision);
    assert_eq!(o.n_j, 0);
    assert!(o.contacts.is_empty());
    assert_eq!(o.quality, 0.0);
    assert!(o.measure.unwrap().reason.is_some());
    // the hand closed exactly as in empty space (only its own palm and fingers stop it)
    let farther = sim.trial(Offset::new(10.0, -20.0, 2000.0), 1);
    assert_eq!(o.joints, farther.joints);
    assert!(
        o.joints.iter().flatten().any(|&q| q > 1.0),
        "the hand did close"
    );
}

#[test]
fn pushed_in_hand_collides_and_does_not_close() {
    for kind in ObjectKind::ALL {
        let sim = Simulator::new(kind);
        let o = sim.trial(Offset::new(0.0, 0.0, -25.0), 1);
        assert!(o.collision, "{kind}");
        assert!(o.n_j > 0 && o.n_j == o.colliding.len());
        assert!(
            o.colliding.iter().any(|p| p == "palm"),
            "{kind}: {:?}",
            o.colliding
        );
        assert!(o.joints.iter().flatten().all(|&q| q == 0.0), "no closing");
        assert!(o.contacts.is_empty() && o.measure.is_none() && o.quality == 0.0);
    }
    // deeper is not fewer collisions
    let sim = Simulator::new(ObjectKind::Glass);
    let a = sim.trial(Offset::new(0.0, 0.0, -5.0), 0).n_j;
    let b = sim.trial(Offset::new(0.0, 0.0, -40.0), 0).n_j;
    assert!(b >= a && a > 0, "{a} {b}");
}

#[test]
fn centred_glass_grasp_is_force_closure() {
    let sim = Simulator::new(ObjectKind::Glass);
    let z = sim.z_2d();
    let b = sim.bounds();
    assert!(z >= b.z[0] && z <= b.z[1]);
    // centred in x and y, retreated 10 mm: clear of the thumb, fingers wrapping the glass
    let o = sim.trial(Offset::new(0.0, 0.0, 10.0), 0);
    assert!(!o.collision);
    let m = o.measure.clone().unwrap();
    assert!(m.force_closure, "{o:?}");
    assert!(o.quality > 0.0 && m.epsilon > 0.0 && m.epsilon_origin > 0.0);
    assert!(o.contacts.len() >= 3);
    // contacts lie on the glass surface, normals radial
    for c in &o.contacts {
        let r = (c.point[0].powi(2) + c.point[2].powi(2)).sqrt();
        assert!((r - 33.0).abs() < 0.05, "contact off the surface: {c:?}");
        assert!(c.normal[1].abs() < 1e-3);
        assert!(c.gap <= 4.0);
    }
}

#[test]
fn glass_landscape_is_mirror_symmetric_about_its_axis() {
    // Reflecting the world through the plane X = 0 (the glass's axis and the approach
    // direction) maps the glass onto itself and the right hand at (dx, dy) onto its mirror
    // image at (-dx, dy); the mirrored hand must see the mirrored landscape.
    let right = Simulator::new(ObjectKind::Glass);
    let left = Simulator::with_hand(
        ObjectKind::Glass,
        SimConfig::default(),
        HandModel::icub().mirrored_x(),
    );
    let z = right.z_2d();
    let b = right.bounds();
    let (mut n, mut agree, mut qmax) = (0, 0, 0.0f64);
    let mut pairs = Vec::new();
    for i in 0..9 {
        for j in 0..5 {
            let dx = b.x[0] + (b.x[1] - b.x[0]) * i as f64 / 8.0;
            let dy = b.y[0] + (b.y[1] - b.y[0]) * (j as f64 + 0.5) / 5.0;
            let a = right.trial(Offset::new(dx, dy, z), 0);
            let m = left.trial(Offset::new(-dx, dy, z), 0);
            qmax = qmax.max(a.quality);
            pairs.push((a, m));
        }
    }
    for (a, m) in &pairs {
        n += 1;
        let same = a.collision == m.collision
            && a.contacts.len() == m.contacts.len()
            && (a.quality - m.quality).abs() <= 0.03 * qmax + 1e-9;
        if same {
            agree += 1;
        }
    }
    assert!(qmax > 0.0);
    assert!(
        agree * 100 >= n * 95,
        "{agree} of {n} cells mirror-symmetric"
    );
    // and the landscape is not trivially flat
    let distinct = pairs
        .iter()
        .filter(|(a, _)| (a.quality - qmax).abs() > 0.1 * qmax)
        .count();
    assert!(distinct > 0);
}

#[test]
fn repeated_trials_are_bit_identical() {
    let cfg = SimConfig {
        noise: 1e-4,
        lift: true,
        ..SimConfig::default()
    };
    let a = Simulator::with_config(ObjectKind::Bottle, cfg.clone());
    let b = Simulator::with_config(ObjectKind::Bottle, cfg);
    let off = Offset::new(3.5, -12.0, 12.0);
    let x = a.trial(off, 42);
    let y = b.trial(off, 42);
    let z = a.trial(off, 42);
    assert_eq!(
        serde_json::to_string(&x).unwrap(),
        serde_json::to_string(&y).unwrap()
    );
    assert_eq!(x.quality.to_bits(), z.quality.to_bits());
    assert_eq!(x, z);
    // the noise is seeded: another seed gives another value, of the right size
    let w = a.trial(off, 43);
    assert_ne!(x.quality.to_bits(), w.quality.to_bits());
    let clean = x.measure.as_ref().unwrap().volume;
    assert!(clean > 0.0);
    assert!((x.quality - clean).abs() < 1e-3 && (w.quality - clean).abs() < 1e-3);
}

#[test]
fn a_memoised_simulator_observes_what_a_fresh_one_simulates() {
    let grasp = Offset::new(3.5, -12.0, 12.0);
    let collision = Offset::new(0.0, 0.0, -25.0);
    let fresh = Simulator::new(ObjectKind::Bottle);
    let memo = Simulator::new(ObjectKind::Bottle).with_memo();
    for off in [grasp, collision, grasp, collision] {
        let (a, b) = (fresh.observe(off, 1), memo.observe(off, 2));
        assert_eq!(a, b, "{off:?}");
        assert_eq!(a.quality.to_bits(), b.quality.to_bits());
    }
    assert!(memo.observe(collision, 0).collision && memo.observe(collision, 0).n_j > 0);
    assert!(memo.observe(grasp, 0).quality > 0.0);
    // with simulation noise the seed is part of the point: two seeds, two values
    let noisy = SimConfig {
        noise: 1e-4,
        ..SimConfig::default()
    };
    let memo = Simulator::with_config(ObjectKind::Bottle, noisy.clone()).with_memo();
    let fresh = Simulator::with_config(ObjectKind::Bottle, noisy);
    let (x, w) = (memo.observe(grasp, 42), memo.observe(grasp, 43));
    assert_ne!(x.quality.to_bits(), w.quality.to_bits());
    assert_eq!(memo.observe(grasp, 42), x);
    assert_eq!(fresh.observe(grasp, 43), w);
}

#[test]
fn wrench_point_reduction_leaves_the_measure_unchanged() {
    let sim = Simulator::new(ObjectKind::Glass);
    let o = sim.trial(Offset::new(0.0, 0.0, 10.0), 0);
    let mut wc = sim.wrench_contacts(&o.contacts);
    assert!(wc.len() >= 3);
    // two links touching at the same spot give repeated wrench points
    wc.extend(wc.clone());
    let q = QualityParams::default();
    let lambda = sim.object.lambda();
    let full = wrench_points(&wc, lambda, &q);
    let red = reduce_exact(&full);
    assert!(red.len() < full.len());
    let hf = hull6(&full).unwrap();
    let hr = hull6(&red).unwrap();
    // equal up to Qhull's joggle (QJ perturbs each input point by ~1e-11 relative, so a
    // different point count shifts the volume in the 9th digit)
    assert!(
        (hf.volume - hr.volume).abs() <= 1e-6 * hf.volume,
        "{} vs {}",
        hf.volume,
        hr.volume
    );
    let (ef, er) = (hf.min_offset_from(&[0.0; 6]), hr.min_offset_from(&[0.0; 6]));
    assert!((ef - er).abs() < 1e-6, "{ef} vs {er}");
    assert_eq!(hf.contains_origin(1e-12), hr.contains_origin(1e-12));
    // and the trial's measure (computed on reduced points) equals the unreduced hull's
    let ows = sim.ows();
    let ows = ows.as_ref().as_ref().unwrap();
    let g = grasp_quality(&wc, lambda, &q, ows);
    assert!((g.gws_volume - hf.volume).abs() <= 1e-6 * hf.volume);
    assert_eq!(g.wrench_points, red.len());
}

#[test]
fn degenerate_grasps_give_zero_with_a_reason() {
    let q = QualityParams::default();
    let ows = quality::ObjectWrenchSpace {
        volume: 1.0,
        min_offset: 1.0,
    };
    let one = [WrenchContact {
        p: [10.0, 0.0, 0.0],
        n: [1.0, 0.0, 0.0],
    }];
    let g = grasp_quality(&one, 0.02, &q, &ows);
    assert_eq!(g.volume, 0.0);
    assert!(g.reason.unwrap().contains("degenerate"));
    let two = [
        one[0],
        WrenchContact {
            p: [-10.0, 0.0, 0.0],
            n: [-1.0, 0.0, 0.0],
        },
    ];
    let g = grasp_quality(&two, 0.02, &q, &ows);
    assert_eq!(
        g.volume, 0.0,
        "two contacts cannot resist torque about their line"
    );
}

#[test]
fn bounds_follow_the_objects() {
    for kind in ObjectKind::ALL {
        let sim = Simulator::new(kind);
        let b = sim.bounds();
        assert_eq!(b.x[1] - b.x[0], 2.0 * sim.object.half_width as f64);
        assert_eq!(b.y[1] - b.y[0], sim.object.height as f64);
        assert!(b.z[1] > 20.0, "{kind}: {b:?}");
        // beyond the far z bound nothing touches; at it, something does
        let at = sim.grasp_geometry(Offset::new(0.0, 0.0, b.z[1]));
        let past = sim.grasp_geometry(Offset::new(0.0, 0.0, b.z[1] + 2.0));
        assert!(!at.2.is_empty() && past.2.is_empty(), "{kind}");
    }
}

#[test]
fn lift_check_holds_a_force_closure_grasp_and_drops_a_loose_one() {
    let cfg = SimConfig {
        lift: true,
        ..SimConfig::default()
    };
    let sim = Simulator::with_config(ObjectKind::Glass, cfg);
    let z = 10.0;
    let good = sim.trial(Offset::new(0.0, 0.0, z), 0);
    assert!(good.measure.as_ref().unwrap().force_closure);
    let l = good.lift.clone().unwrap();
    assert!(l.held && l.slip_mm < 10.0, "{l:?}");
    assert!((l.seconds - 1.0).abs() < 1e-3);
    // no contacts at all: the object falls freely, about g t^2 / 2 = 4.9 m in one second
    let far = sim.trial(Offset::new(0.0, 0.0, 400.0), 0);
    let l = far.lift.unwrap();
    assert!(!l.held && (l.slip_mm - 4905.0).abs() < 150.0, "{l:?}");
    // the wrench-space quality is reported unchanged next to it
    let plain = Simulator::new(ObjectKind::Glass).trial(Offset::new(0.0, 0.0, z), 0);
    assert_eq!(plain.quality, good.quality);
}

#[test]
fn unit_cube_maps_onto_the_bounds() {
    let sim = Simulator::new(ObjectKind::Mug);
    let b = sim.bounds();
    let lo = sim.offset_from_unit(&[0.0, 0.0, 0.0]);
    let hi = sim.offset_from_unit(&[1.0, 1.0, 1.0]);
    assert_eq!((lo.dx, lo.dy, lo.dz), (b.x[0], b.y[0], b.z[0]));
    assert_eq!((hi.dx, hi.dy, hi.dz), (b.x[1], b.y[1], b.z[1]));
    let flat = sim.offset_from_unit(&[0.5, 0.5]);
    assert_eq!(flat.dz, sim.z_2d());
    assert_eq!(sim.observe_unit(&[0.5, 0.5], 3), sim.observe(flat, 3));
}
