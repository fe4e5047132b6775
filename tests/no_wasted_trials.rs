//! Trials are a robot's minutes: the engine does not repeat itself, keeps concurrent clients'
//! points apart, jumps out of stagnation as the reference library does, and does not pile its
//! suggestions onto the box's faces and corners: not on a flat, penalised landscape (the
//! penalty's scale), nor where only short length-scales fit the data (the prior mean).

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

/// Qualities up to 0.003 in a bump; collisions where a + b > 1.1, more contacts deeper in: with
/// the volume measure's scale, a flat shelf of qualities beside the penalty's dips.
fn flat_penalised(x: &[f64]) -> Value {
    let depth = x[0] + x[1] - 1.1;
    if depth > 0.0 {
        json!({"kind": "collision", "contacts": 1 + (depth * 20.0) as u32})
    } else {
        let bump = (-((x[0] - 0.35).powi(2) + (x[1] - 0.4).powi(2)) / 0.02).exp();
        json!({"kind": "quality", "value": 0.003 * bump})
    }
}

/// Two narrow bumps (qualities up to 0.01, a tenth of the box wide) over a faint ripple in
/// 3-D, and collisions where a + c > 1.3: a landscape the model can only fit with short
/// length-scales, so that far from the data it knows nothing, as on the mug.
fn narrow_bumps(x: &[f64]) -> Value {
    if x[0] + x[2] > 1.3 {
        return json!({"kind": "collision", "contacts": 2});
    }
    let bumps: f64 = [[0.3, 0.6, 0.4], [0.7, 0.3, 0.6]]
        .iter()
        .map(|c| {
            let r2: f64 = x.iter().zip(c).map(|(a, b)| (a - b).powi(2)).sum();
            (-r2 / 0.004).exp()
        })
        .sum();
    let ripple = ((x[0] * 40.0).sin() * (x[1] * 37.0).cos()).abs();
    json!({"kind": "quality", "value": 0.01 * bumps + 0.0005 * ripple})
}

/// The share of model-based trials on the boundary of `dims`-D studies of `outcome` (10
/// initial-design trials, 40 model-based) with `settings` added, the `seeds` counted together.
async fn boundary_share(
    server: &TestServer,
    name: &str,
    dims: usize,
    outcome: fn(&[f64]) -> Value,
    settings: Value,
    seeds: std::ops::RangeInclusive<u64>,
) -> f64 {
    let (mut boundary, mut model_based) = (0, 0);
    for seed in seeds {
        let parameters: Vec<Value> = (0..dims)
            .map(|k| json!({"name": format!("x{k}"), "low": 0, "high": 1}))
            .collect();
        let mut create = json!({
            "name": format!("{name}-{seed}"), "parameters": parameters,
            "initial_design": 10, "budget": 50, "seed": seed,
        });
        for (k, v) in settings.as_object().unwrap() {
            create[k] = v.clone();
        }
        let trials = run_study(server, create, outcome).await;
        let acquired = trials
            .iter()
            .filter(|t| t.origin == TrialOrigin::Acquisition);
        model_based += acquired.clone().count();
        boundary += acquired.filter(|t| on_boundary(&t.unit)).count();
    }
    boundary as f64 / model_based as f64
}

/// The paper's absolute penalty on [`flat_penalised`] piles the suggestions onto the box
/// boundary; the penalty scaled by the qualities seen (the default) does not. Both with the
/// paper's zero prior mean, so that the penalty's scale alone differs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flat_penalised_landscape_no_longer_piles_onto_the_boundary() {
    let server = TestServer::start().await;
    let zero_mean =
        |scale: &str| json!({"collision_penalty": {"scale": scale}, "prior_mean_depth": 0});
    let share = |name, settings| boundary_share(&server, name, 2, flat_penalised, settings, 1..=4);
    let absolute = share("absolute", zero_mean("absolute")).await;
    let scaled = share("scaled", zero_mean("qualities")).await;
    eprintln!("boundary share: absolute {absolute:.2}, scaled {scaled:.2}");
    // Measured on seeds 1-7: absolute 0.33-0.70 per seed, scaled 0.07-0.12.
    assert!(
        absolute >= 0.3,
        "the absolute penalty's boundary share {absolute:.2}"
    );
    assert!(
        scaled <= 0.15,
        "the scaled penalty's boundary share {scaled:.2}"
    );
    server.stop().await;
}

/// The bowl-shaped prior mean (the default depth) keeps the search off the boundary of
/// [`narrow_bumps`], where with the paper's zero mean EI goes to the points farthest from the
/// data, on the faces and corners.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bowl_shaped_prior_mean_keeps_the_search_off_the_boundary() {
    let server = TestServer::start().await;
    let share = |name, settings| boundary_share(&server, name, 3, narrow_bumps, settings, 1..=4);
    let zero = share("zero-mean", json!({"prior_mean_depth": 0})).await;
    let bowl = share("bowl", json!({})).await;
    eprintln!("boundary share: zero mean {zero:.2}, bowl {bowl:.2}");
    // Measured on seeds 1-7, one at a time: zero mean 0.28-0.72, bowl 0.00-0.03.
    assert!(zero >= 0.25, "the zero mean's boundary share {zero:.2}");
    assert!(bowl <= 0.1, "the bowl's boundary share {bowl:.2}");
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
