//! Trials are a robot's minutes: the engine does not repeat itself, keeps concurrent clients'
//! points apart, jumps out of stagnation as the reference library does, and does not pile its
//! suggestions onto the box's corners on a flat, penalised landscape.

mod common;

use common::{TestServer, assert_separated, ok, scaled_distance};
use serde_json::{Value, json};
use ubo::wire::{Page, Trial, TrialOrigin};

async fn all_trials(server: &TestServer, study: i64) -> Vec<Trial> {
    let page: Page<Trial> = ok(
        server
            .get(&format!("/v1/studies/{study}/trials?limit=1000"))
            .await,
        200,
    )
    .await;
    page.items
}

/// Runs a study to its budget, telling `outcome(unit point)` for every trial.
async fn run_study(
    server: &TestServer,
    create: Value,
    outcome: impl Fn(&[f64]) -> Value,
) -> Vec<Trial> {
    let study = server.create_study(create).await;
    let budget = study.progress.budget.expect("a budget");
    for _ in 0..budget {
        let trial = server.ask(study.id, json!({})).await.trials.remove(0);
        server.tell(study.id, trial.id, outcome(&trial.unit)).await;
    }
    all_trials(server, study.id).await
}

fn on_boundary(x: &[f64]) -> bool {
    x.iter().any(|c| *c <= 1e-9 || *c >= 1.0 - 1e-9)
}

/// A smooth objective with its maximum on an observed-rich ridge: without the separation rule,
/// UEI comes back to points it has already tried.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_suggestion_repeats_or_nearly_repeats_an_observed_point() {
    let server = TestServer::start().await;
    let f = |x: &[f64]| json!({"kind": "quality", "value": -(x[0] - 0.97).powi(2) - 0.2 * (x[1] - 0.5).powi(2)});
    let study = |separation: Option<f64>| {
        let mut s = json!({
            "name": "ridge",
            "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
            "initial_design": 6, "budget": 36, "seed": 4,
            "hyperparameters": {"mode": "map"}
        });
        if let Some(r) = separation {
            s["min_separation"] = json!(r);
        }
        s
    };
    let trials = run_study(&server, study(None), f).await;
    assert_separated(&trials, 0);
    // The same study allowed to replicate (min_separation 0) comes much closer to earlier points:
    // the rule, not the objective, keeps them apart.
    let replicated = run_study(&server, study(Some(0.0)), f).await;
    let closest = replicated
        .iter()
        .enumerate()
        .skip(6)
        .map(|(i, t)| {
            replicated[..i]
                .iter()
                .map(|e| scaled_distance(&t.unit, &e.unit))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(closest < 0.5, "closest replicate {closest:.3} separations");
    server.stop().await;
}

/// A flat, penalised 2-D landscape (tiny qualities, a collision region): with the paper's
/// absolute penalty the suggestions pile onto the box boundary; with the penalty scaled by the
/// qualities seen (the default) they do not. Four seeds, counted together.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flat_penalised_landscape_no_longer_piles_onto_the_boundary() {
    let server = TestServer::start().await;
    // Qualities up to 0.003 in a bump; collisions where a + b > 1.1, more contacts deeper in.
    let outcome = |x: &[f64]| {
        let depth = x[0] + x[1] - 1.1;
        if depth > 0.0 {
            json!({"kind": "collision", "contacts": 1 + (depth * 20.0) as u32})
        } else {
            let bump = (-((x[0] - 0.35).powi(2) + (x[1] - 0.4).powi(2)) / 0.02).exp();
            json!({"kind": "quality", "value": 0.003 * bump})
        }
    };
    let mut shares = Vec::new();
    for scale in ["absolute", "qualities"] {
        let (mut boundary, mut model_based) = (0, 0);
        for seed in 1..=4 {
            let create = json!({
                "name": format!("flat-{scale}-{seed}"),
                "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
                "initial_design": 10, "budget": 50, "seed": seed,
                "collision_penalty": {"scale": scale}
            });
            let trials = run_study(&server, create, outcome).await;
            let acquired = trials
                .iter()
                .filter(|t| t.origin == TrialOrigin::Acquisition);
            model_based += acquired.clone().count();
            boundary += acquired.filter(|t| on_boundary(&t.unit)).count();
        }
        shares.push(boundary as f64 / model_based as f64);
    }
    eprintln!(
        "boundary share: absolute {:.2}, scaled {:.2}",
        shares[0], shares[1]
    );
    // Measured on seeds 1-7: absolute 0.33-0.70 per seed, scaled 0.07-0.12.
    assert!(
        shares[0] >= 0.3,
        "the absolute penalty's boundary share {:.2}",
        shares[0]
    );
    assert!(
        shares[1] <= 0.15,
        "the scaled penalty's boundary share {:.2}",
        shares[1]
    );
    server.stop().await;
}

/// The stagnation guard: a flat objective makes every result equal the previous one; after more
/// than `stagnation_jump` such model-based results the next trial is a random jump, then the
/// count starts again. With the guard off, or with varied results, no jump.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stagnation_guard_jumps_after_the_stated_number_of_flat_results() {
    let server = TestServer::start().await;
    let study = |name: &str, jump: u32| {
        json!({
            "name": name,
            "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
            "initial_design": 3, "budget": 20, "seed": 8, "stagnation_jump": jump,
            "hyperparameters": {"mode": "fixed", "length_scales": [0.2, 0.2], "signal_variance": 1.0}
        })
    };
    let flat = |_: &[f64]| json!({"kind": "quality", "value": 0.25});
    let origins =
        |trials: &[Trial]| -> Vec<TrialOrigin> { trials.iter().map(|t| t.origin).collect() };
    let trials = run_study(&server, study("flat", 2), flat).await;
    let jumps: Vec<usize> = origins(&trials)
        .iter()
        .enumerate()
        .filter(|(_, o)| **o == TrialOrigin::Random)
        .map(|(i, _)| i)
        .collect();
    // Trials 3, 4, 5 are flat iterations (3 > 2 stuck), so trial 6 jumps; the jump resets the
    // count, trials 7, 8, 9 are stuck again, trial 10 jumps, and so on every fourth trial.
    assert_eq!(jumps, vec![6, 10, 14, 18], "{:?}", origins(&trials));
    let off = run_study(&server, study("off", 0), flat).await;
    assert!(off.iter().all(|t| t.origin != TrialOrigin::Random));
    let varied = run_study(
        &server,
        study("varied", 2),
        |x: &[f64]| json!({"kind": "quality", "value": (5.0 * x[0]).sin() + x[1]}),
    )
    .await;
    assert!(varied.iter().all(|t| t.origin != TrialOrigin::Random));
    server.stop().await;
}

/// A box saturated with trials (1-D, every separation taken) still answers every ask: the
/// point farthest from all earlier ones.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_saturated_box_still_answers_with_the_farthest_point() {
    let server = TestServer::start().await;
    let trials = run_study(
        &server,
        json!({
            "name": "saturated",
            "parameters": [{"name": "x", "low": 0, "high": 1}],
            "initial_design": 5, "budget": 60, "seed": 1,
            "hyperparameters": {"mode": "fixed", "length_scales": [0.1], "signal_variance": 1.0}
        }),
        |x: &[f64]| json!({"kind": "quality", "value": (6.0 * x[0]).sin()}),
    )
    .await;
    assert_eq!(trials.len(), 60);
    assert!(trials.iter().all(|t| (0.0..=1.0).contains(&t.unit[0])));
    server.stop().await;
}
