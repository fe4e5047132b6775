#![cfg(feature = "local-server")]
//! `grasp-sim optimize` against a real ubo server started in-process on a loopback port.

use std::collections::BTreeSet;
use std::process::Command;

use grasp_sim::ObjectKind;
use grasp_sim::client::Client;
use grasp_sim::local_server::LocalServer;
use grasp_sim::optimize::{self, Args, CSV_HEADER, HyperArg, OnOff};
use ubo_client::wire::{CollisionPenalty, ParameterSpec, Strategy, StudyCreate, TrialQuery};

/// A server with a fresh database; the directory lives as long as the server.
fn server() -> (LocalServer, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("temp dir");
    let server = LocalServer::start(&dir.path().join("ubo.db")).expect("server");
    (server, dir)
}

/// The CSV's rows as fields, after checking the header.
fn csv_rows(path: &std::path::Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), CSV_HEADER);
    lines
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn optimize_glass_2d_ubo_tells_every_trial() {
    let (server, _db) = server();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.csv");
    let args = Args {
        object: ObjectKind::Glass,
        strategy: Strategy::Ubo,
        dims: 2,
        penalty: OnOff::On,
        init: 5,
        iterations: 5,
        seed: 3,
        hyperparameters: HyperArg::Map,
        out: Some(out.clone()),
        quiet: true,
        ..Args::new(server.base())
    };
    let summary = optimize::run(&args).expect("the run");

    // every trial asked was told
    let client = Client::new(server.base()).unwrap();
    let progress = client
        .block(client.api().progress(summary.study_id))
        .unwrap();
    assert_eq!(progress.completed, 10, "{progress:?}");
    assert_eq!(progress.pending, 0, "{progress:?}");
    assert_eq!(progress.asked, 10, "{progress:?}");

    // one CSV row per iteration, distinct trials, MC estimates finite wherever there is an
    // incumbent, 2-D runs at the object's fixed plane
    let rows = csv_rows(&out);
    assert_eq!(rows.len(), 10);
    let z_2d = grasp_sim::Simulator::new(ObjectKind::Glass).z_2d();
    let mut trials = BTreeSet::new();
    let c = column;
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), CSV_HEADER.split(',').count(), "{r:?}");
        assert_eq!(r[c("iteration")], (i + 1).to_string());
        let id = &r[c("trial_id")];
        assert!(trials.insert(id.clone()), "trial {id} twice");
        let origin = if i < 5 {
            "initial_design"
        } else {
            "acquisition"
        };
        assert_eq!(r[c("origin")], origin, "{r:?}");
        assert_eq!(r[c("dz")].parse::<f64>().unwrap(), z_2d, "{r:?}");
        let outcome = &r[c("outcome")];
        assert!(outcome == "quality" || outcome == "collision", "{r:?}");
        assert!(r[c("target")].parse::<f64>().unwrap().is_finite(), "{r:?}");
        if !r[c("incumbent_trial_id")].is_empty() {
            let v: Vec<f64> = r[c("incumbent_dx")..=c("mc_std")]
                .iter()
                .map(|c| c.parse().unwrap())
                .collect();
            assert!(v.iter().all(|x| x.is_finite()), "{r:?}");
            let (mean, std) = (v[v.len() - 2], v[v.len() - 1]);
            assert!(mean >= 0.0 && std >= 0.0, "MC mean and std: {r:?}");
        }
    }
    assert_eq!(summary.rows.len(), 10);
    let last = summary.rows.last().unwrap();
    let incumbent = summary
        .incumbent
        .as_ref()
        .expect("an incumbent after 10 trials");
    assert_eq!(last.incumbent_trial_id, Some(incumbent.trial_id));
    assert!(
        summary
            .mc
            .is_some_and(|m| m.mean.is_finite() && m.std.is_finite())
    );
    server.stop().unwrap();
}

/// The index of a CSV column.
fn column(name: &str) -> usize {
    CSV_HEADER
        .split(',')
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn http_errors_carry_the_problem() {
    let (server, _db) = server();
    let client = Client::new(server.base()).unwrap();
    let err = client.block(client.api().best(999)).unwrap_err();
    assert_eq!(err.status(), Some(404), "{err}");
    assert_eq!(err.kind(), Some("study-not-found"), "{err}");
    server.stop().unwrap();
}

/// A study made over the API with parameters of its own is refused before any ask: its unit
/// points mapped onto the simulator's box would be simulated at poses it never handed out
/// (and a 1-D one crashed the simulator with a trial leased).
#[test]
fn a_study_over_other_parameters_is_refused() {
    let (server, _db) = server();
    let client = Client::new(server.base()).unwrap();
    let spec = |name: &str, low: f64, high: f64| ParameterSpec {
        name: name.into(),
        low,
        high,
    };
    for parameters in [
        vec![spec("x", 0.0, 1.0)],
        vec![spec("dx", -5.0, 5.0), spec("dy", 0.0, 10.0)],
    ] {
        let study = client
            .block(client.api().create_study(&StudyCreate {
                metadata: Some(serde_json::json!({"object": "glass"})),
                ..StudyCreate::new("not grasp-sim's", parameters)
            }))
            .unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_grasp-sim"))
            .args(["optimize", "--server", server.base(), "--quiet"])
            .args(["--study", &study.id.to_string()])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{stderr}");
        assert!(
            stderr.contains("is not a grasp study of the glass"),
            "{stderr}"
        );
        let progress = client.block(client.api().progress(study.id)).unwrap();
        assert_eq!(progress.asked, 0, "nothing asked");
    }
    server.stop().unwrap();
}

/// Two `grasp-sim optimize --study` processes work on one study until its budget is spent:
/// every trial is told exactly once, by one of them, and no point is handed out twice.
#[test]
fn two_processes_share_one_study() {
    let (server, _db) = server();
    let client = Client::new(server.base()).unwrap();
    let sim = grasp_sim::Simulator::new(ObjectKind::Glass);
    let b = sim.bounds();
    let budget = 40;
    let study = client
        .block(client.api().create_study(&StudyCreate {
            strategy: Some(Strategy::Ubo),
            initial_design: Some(8),
            budget: Some(budget),
            collision_penalty: Some(CollisionPenalty::default()),
            seed: Some(5),
            metadata: Some(serde_json::json!({"object": "glass", "dims": 2})),
            ..StudyCreate::new(
                "shared",
                vec![
                    ParameterSpec {
                        name: "dx".into(),
                        low: b.x[0],
                        high: b.x[1],
                    },
                    ParameterSpec {
                        name: "dy".into(),
                        low: b.y[0],
                        high: b.y[1],
                    },
                ],
            )
        }))
        .unwrap();

    let dir = tempfile::tempdir().unwrap();
    let csvs: Vec<_> = (0..2)
        .map(|k| dir.path().join(format!("p{k}.csv")))
        .collect();
    let children: Vec<_> = csvs
        .iter()
        .map(|csv| {
            Command::new(env!("CARGO_BIN_EXE_grasp-sim"))
                .args(["optimize", "--server", server.base(), "--quiet"])
                .args(["--study", &study.id.to_string()])
                .arg("--out")
                .arg(csv)
                .spawn()
                .expect("spawning grasp-sim")
        })
        .collect();
    for mut child in children {
        assert!(child.wait().unwrap().success());
    }

    let query = TrialQuery {
        limit: Some(1000),
        ..TrialQuery::default()
    };
    let page = client.block(client.api().trials(study.id, &query)).unwrap();
    assert_eq!(page.total, u64::from(budget));
    assert!(
        page.items
            .iter()
            .all(|t| t.outcome.is_some() && t.finished_at.is_some()),
        "every trial told"
    );
    let mut points = BTreeSet::new();
    for t in &page.items {
        let key: Vec<u64> = t.unit.iter().map(|v| v.to_bits()).collect();
        assert!(
            points.insert(key),
            "point of trial {} handed out twice",
            t.id
        );
    }

    let per_process: Vec<BTreeSet<i64>> = csvs
        .iter()
        .map(|c| csv_rows(c).iter().map(|r| r[1].parse().unwrap()).collect())
        .collect();
    assert!(
        per_process.iter().all(|p| !p.is_empty()),
        "both processes took part: {per_process:?}"
    );
    assert!(
        per_process[0].is_disjoint(&per_process[1]),
        "a trial told twice"
    );
    let told: BTreeSet<i64> = per_process.iter().flatten().copied().collect();
    let all: BTreeSet<i64> = page.items.iter().map(|t| t.id).collect();
    assert_eq!(told, all, "every trial told by one of the processes");
    server.stop().unwrap();
}

/// The CSV's rows with every column but the trial ids (the trial's and the incumbent's), which
/// depend on the other studies on the server.
fn without_trial_ids(path: &std::path::Path) -> Vec<Vec<String>> {
    csv_rows(path)
        .into_iter()
        .map(|r| {
            r.into_iter()
                .enumerate()
                .filter(|(k, _)| *k != column("trial_id") && *k != column("incumbent_trial_id"))
                .map(|(_, v)| v)
                .collect()
        })
        .collect()
}

/// The same run gives the same CSV (trial ids aside) on a server whose trial ids are shifted by
/// another study: Monte Carlo estimates do not depend on how runs share a server.
#[test]
fn a_run_does_not_depend_on_other_studies_on_the_server() {
    let run = |base: &str, out: &std::path::Path| {
        optimize::run(&Args {
            object: ObjectKind::Glass,
            dims: 2,
            init: 6,
            iterations: 6,
            seed: 9,
            hyperparameters: HyperArg::Map,
            out: Some(out.to_owned()),
            quiet: true,
            ..Args::new(base)
        })
        .expect("the run");
    };
    let dir = tempfile::tempdir().unwrap();
    let (alone, _db1) = server();
    run(alone.base(), &dir.path().join("alone.csv"));
    let (shared, _db2) = server();
    run(shared.base(), &dir.path().join("other.csv")); // takes trial ids 1-12
    run(shared.base(), &dir.path().join("shifted.csv"));
    let strip = |name: &str| without_trial_ids(&dir.path().join(name));
    let (a, b) = (strip("alone.csv"), strip("shifted.csv"));
    let mc = CSV_HEADER
        .split(',')
        .filter(|h| *h != "trial_id" && *h != "incumbent_trial_id")
        .position(|h| h == "mc_mean")
        .unwrap();
    assert!(
        a.iter().any(|r| !r[mc].is_empty()),
        "some MC estimates: {a:?}"
    );
    assert_eq!(a, b);
    alone.stop().unwrap();
    shared.stop().unwrap();
}

/// Runs that share one memoised simulator (as an experiment's runs of one object do) write the
/// CSVs of runs that simulate everything themselves: run 2 of the shared pair starts from the
/// Latin hypercube run 1 already simulated, so its initial design comes from the memo.
#[test]
fn runs_sharing_a_memoised_simulator_write_what_runs_alone_write() {
    let args = |base: &str, strategy, out: std::path::PathBuf| Args {
        object: ObjectKind::Glass,
        strategy,
        dims: 3,
        init: 6,
        iterations: 6,
        seed: 4,
        hyperparameters: HyperArg::Map,
        out: Some(out),
        quiet: true,
        ..Args::new(base)
    };
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name);
    let (alone, _db1) = server();
    for (strategy, name) in [
        (Strategy::Ubo, "ubo-alone.csv"),
        (Strategy::Bo, "bo-alone.csv"),
    ] {
        optimize::run(&args(alone.base(), strategy, path(name))).expect("a run alone");
    }
    let (shared, _db2) = server();
    let sim = optimize::simulator(ObjectKind::Glass, grasp_sim::Measure::Volume).with_memo();
    let bar = indicatif::ProgressBar::hidden();
    for (strategy, name) in [
        (Strategy::Bo, "bo-shared.csv"),
        (Strategy::Ubo, "ubo-shared.csv"),
    ] {
        optimize::run_on(&args(shared.base(), strategy, path(name)), Some(&sim), &bar)
            .expect("a run on the shared simulator");
    }
    let strip = |name: &str| without_trial_ids(&path(name));
    let design = |name: &str| -> Vec<[String; 4]> {
        csv_rows(&path(name))[..6]
            .iter()
            .map(|r| ["dx", "dy", "dz", "outcome"].map(|h| r[column(h)].clone()))
            .collect()
    };
    assert_eq!(design("bo-alone.csv"), design("ubo-alone.csv"));
    assert_eq!(strip("bo-shared.csv"), strip("bo-alone.csv"));
    assert_eq!(strip("ubo-shared.csv"), strip("ubo-alone.csv"));
    alone.stop().unwrap();
    shared.stop().unwrap();
}
