#![cfg(feature = "local-server")]
//! The whole chain: `grasp-sim experiment --quick` (every configuration and object, 3 runs of
//! 20 + 40 trials) against an in-process server over HTTP, split into two shards, then resumed.

use grasp_sim::ObjectKind;
use grasp_sim::experiment::{self, CONFIGURATIONS};

#[test]
fn quick_experiment_in_two_shards_then_resumed() {
    let out = tempfile::tempdir().unwrap();
    let mut args = experiment::Args::new(out.path());
    args.quick = true;
    args.quiet = true;
    let all = CONFIGURATIONS.len() * ObjectKind::ALL.len() * 3;

    args.shard = "1/2".parse().unwrap();
    let first = experiment::run(&args).expect("shard 1/2");
    assert_eq!((first.ran, first.skipped), (all / 2, 0));
    // the report so far covers shard 1's runs only
    let runs_so_far: usize = first.report.cells.iter().map(|c| c.mc_mean.runs).sum();
    assert_eq!(runs_so_far, all / 2);

    args.shard = "2/2".parse().unwrap();
    let second = experiment::run(&args).expect("shard 2/2");
    assert_eq!((second.ran, second.skipped), (all / 2, 0));

    let report = &second.report;
    assert_eq!(report.trials_per_run, 60);
    assert_eq!(
        report.cells.len(),
        CONFIGURATIONS.len() * ObjectKind::ALL.len()
    );
    for c in &report.cells {
        assert_eq!(c.mc_mean.runs, 3, "{c:?}");
        assert!((0.0..=1.0).contains(&c.mc_mean.mean), "{c:?}");
        assert!(
            c.mc_std.mean >= 0.0 && c.mc_mean.half_width.is_finite(),
            "{c:?}"
        );
        assert!((0.0..=1.0).contains(&c.collision_share), "{c:?}");
    }

    let dir = out.path();
    let csvs = std::fs::read_dir(dir.join("runs")).unwrap().count();
    assert_eq!(csvs, all, "one CSV per run, no partial files left");
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    for c in &CONFIGURATIONS {
        assert!(table.contains(&format!("| {} |", c.label)), "{table}");
    }
    assert!(table.contains("paper 0.4867"), "{table}");
    for file in [
        "fig2-cp-vs-nocp.png",
        "fig3-2d-vs-3d.png",
        "fig4-ubo-vs-bo.png",
        "summary.json",
    ] {
        let len = std::fs::metadata(dir.join(file)).unwrap().len();
        assert!(len > 1000, "{file}: {len} bytes");
    }
    let pictures = std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name().into_string().unwrap();
            name.starts_with("best-") && name.ends_with(".png")
        })
        .count();
    assert_eq!(pictures, report.cells.len());

    // everything is complete: a rerun of the whole experiment runs nothing
    args.shard = "1/1".parse().unwrap();
    let again = experiment::run(&args).expect("resume");
    assert_eq!((again.ran, again.skipped), (0, all));

    // The directory's runs were made with these settings: others are refused, not reported
    // under the new options (the same trial count split otherwise included).
    let mut epsilon = args.clone();
    epsilon.measure = grasp_sim::Measure::Epsilon;
    let mut split = args.clone();
    (split.init, split.iterations) = (Some(30), Some(30));
    let mut paper = args.clone();
    paper.engine.paper = true;
    for other in [epsilon, split, paper] {
        let refused = experiment::run(&other).unwrap_err().to_string();
        assert!(refused.contains("other settings"), "{refused}");
    }
}

#[test]
fn a_configuration_or_object_named_twice_is_run_once() {
    let mut args = experiment::Args::new("unused");
    args.runs = Some(2);
    args.configurations = Some(vec![
        "3d-ubo-cp".into(),
        "3d-bo-cp".into(),
        "3d-ubo-cp".into(),
    ]);
    args.objects = Some(vec![ObjectKind::Mug, ObjectKind::Mug]);
    let names: Vec<String> = experiment::plan(&args)
        .unwrap()
        .iter()
        .map(|r| r.name())
        .collect();
    assert_eq!(
        names,
        [
            "3d-ubo-cp-mug-run1",
            "3d-bo-cp-mug-run1",
            "3d-ubo-cp-mug-run2",
            "3d-bo-cp-mug-run2"
        ]
    );
}

/// A directory with runs but no record of how they were made (written before the record
/// existed) is refused before anything runs: nothing says which options its runs had.
#[test]
fn runs_without_their_settings_are_refused() {
    let out = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(out.path().join("runs")).unwrap();
    std::fs::write(out.path().join("runs/3d-ubo-cp-mug-run1.csv"), "old").unwrap();
    let mut args = experiment::Args::new(out.path());
    args.runs = Some(1);
    args.configurations = Some(vec!["3d-ubo-cp".into()]);
    args.objects = Some(vec![ObjectKind::Mug]);
    args.quiet = true;
    let refused = experiment::run(&args).unwrap_err().to_string();
    assert!(refused.contains("no experiment.json"), "{refused}");
    assert!(!out.path().join("experiment.json").exists());
}
