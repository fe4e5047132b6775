//! Compares Simox's 45-degree cone with the true friction cone over an x-y grid per object:
//! how often each says force closure, the mean quality ratio, and how many of each cone's
//! force-closure grasps the rapier lift check holds.
use grasp_sim::{ConeModel, ObjectKind, Offset, SimConfig, Simulator};
fn main() {
    for kind in ObjectKind::ALL {
        let mk = |cone| {
            let mut c = SimConfig {
                lift: true,
                ..SimConfig::default()
            };
            c.quality.cone = cone;
            Simulator::with_config(kind, c)
        };
        let (s, t) = (mk(ConeModel::Simox), mk(ConeModel::True));
        let b = s.bounds();
        let (mut n, mut fs, mut ft, mut hs, mut ht, mut ratio, mut nr) = (0, 0, 0, 0, 0, 0.0, 0);
        for dz in [s.z_2d(), 0.5 * (b.z[0] + b.z[1])] {
            for i in 0..9 {
                for j in 0..9 {
                    let off = Offset::new(
                        b.x[0] + (b.x[1] - b.x[0]) * (i as f64 + 0.5) / 9.0,
                        b.y[0] + (b.y[1] - b.y[0]) * (j as f64 + 0.5) / 9.0,
                        dz,
                    );
                    let (a, c) = (s.trial(off, 0), t.trial(off, 0));
                    if a.collision {
                        continue;
                    }
                    n += 1;
                    let held = a.lift.as_ref().is_some_and(|l| l.held);
                    if a.measure.as_ref().is_some_and(|m| m.force_closure) {
                        fs += 1;
                        hs += held as usize;
                    }
                    if c.measure.as_ref().is_some_and(|m| m.force_closure) {
                        ft += 1;
                        ht += held as usize;
                    }
                    if a.quality > 0.0 && c.quality > 0.0 {
                        ratio += a.quality / c.quality;
                        nr += 1;
                    }
                }
            }
        }
        println!(
            "{kind}: {n} non-colliding; force closure simox {fs} (lift holds {hs}), true {ft} (lift holds {ht}); mean simox/true quality {:.2}",
            ratio / nr.max(1) as f64
        );
    }
}
