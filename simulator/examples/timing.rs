//! Ad-hoc timing of a few trials and of Qhull options on their wrench points.
use grasp_sim::quality::{QualityParams, hull6_with, reduce_exact, wrench_points};
use grasp_sim::{ObjectKind, Offset, Simulator};
fn main() {
    let sim = Simulator::new(ObjectKind::Glass);
    let _ = sim.ows();
    for off in [
        Offset::new(0.0, 0.0, 10.0),
        Offset::new(-30.0, 0.0, 2.0),
        Offset::new(-10.0, 0.0, 10.0),
    ] {
        let t = std::time::Instant::now();
        let o = sim.trial(off, 0);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let t = std::time::Instant::now();
        let _ = sim.grasp_geometry(off);
        let gms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "{off:?}: {ms:.2} ms (geometry {gms:.2} ms), contacts {}, q {:.4}",
            o.contacts.len(),
            o.quality
        );
        let wc = sim.wrench_contacts(&o.contacts);
        let pts = reduce_exact(&wrench_points(
            &wc,
            sim.object.lambda(),
            &QualityParams::default(),
        ));
        for opts in [
            vec!["QJ", "FA"],
            vec!["Qt", "FA"],
            vec!["FA"],
            vec!["QJ", "Qt", "FA"],
            vec!["Qx", "FA"],
        ] {
            let t = std::time::Instant::now();
            let h = hull6_with(&pts, &opts);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            match h {
                Ok(h) => println!(
                    "   {opts:?}: {ms:.2} ms vol {:.6e} facets {}",
                    h.volume,
                    h.facets.len()
                ),
                Err(e) => println!("   {opts:?}: {ms:.2} ms err {e}"),
            }
        }
    }
}
