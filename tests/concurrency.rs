//! 16 concurrent clients asking and telling on one study: no point handed out twice or closer
//! to another than the separation rule allows, no lost tell.

#[macro_use]
mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{Backend, TestServer, ok, scaled_distance};
use serde_json::json;
use ubo::wire::{Page, Trial, TrialOrigin, TrialState};

const CLIENTS: usize = 16;
const TRIALS_PER_CLIENT: usize = 6;

fn objective(x: &[f64]) -> f64 {
    -((x[0] - 0.3).powi(2) + (x[1] - 0.6).powi(2))
}

on_both_backends!(sixteen_clients_get_separated_points_and_lose_no_tell, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// 16 robots on one UBO study with the default model (MCMC), each holding its trial a while:
/// every point a client receives keeps the separation rule from every point other clients hold,
/// and at the end no two trials of the study are closer than the rule (a pair was either
/// pending at once, or one was observed before the other was asked); every tell arrived.
async fn sixteen_clients_get_separated_points_and_lose_no_tell(backend: Backend) {
    let server = Arc::new(TestServer::start_on(backend).await);
    let study = server
        .create_study(json!({
            "name": "sixteen robots",
            "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
            "initial_design": 10,
            "seed": 5
        }))
        .await;
    // The points the robots hold: added when an ask returns, removed before the tell is sent,
    // so a point in here is certainly pending on the server.
    type Held = Vec<(i64, Vec<f64>)>;
    let held: Arc<Mutex<Held>> = Arc::default();
    let clients: Vec<_> = (0..CLIENTS)
        .map(|c| {
            let (server, held) = (server.clone(), held.clone());
            tokio::spawn(async move {
                let client_id = format!("client-{c}");
                for k in 0..TRIALS_PER_CLIENT {
                    let asked = server.ask(study.id, json!({"client_id": client_id})).await;
                    assert!(!asked.resumed, "{client_id} held no unfinished trial");
                    let trial = asked.trials[0].clone();
                    {
                        let mut held = held.lock().unwrap();
                        for (other, x) in held.iter() {
                            let d = scaled_distance(&trial.unit, x);
                            assert!(
                                d >= 1.0,
                                "trial {} within {d:.3} separations of pending trial {other}",
                                trial.id
                            );
                        }
                        held.push((trial.id, trial.unit.clone()));
                    }
                    // The robot grasps for a while.
                    let grasp = 20 + 15 * ((c + k) % 5) as u64;
                    tokio::time::sleep(Duration::from_millis(grasp)).await;
                    held.lock().unwrap().retain(|(id, _)| *id != trial.id);
                    let value = objective(&trial.unit);
                    server
                        .tell(
                            study.id,
                            trial.id,
                            json!({"kind": "quality", "value": value}),
                        )
                        .await;
                }
            })
        })
        .collect();
    for client in clients {
        client.await.unwrap();
    }

    let progress = server.study(study.id).await.progress;
    let total = (CLIENTS * TRIALS_PER_CLIENT) as u64;
    assert_eq!(
        (
            progress.completed,
            progress.pending,
            progress.asked,
            progress.total
        ),
        (total, 0, total, total)
    );
    let trials: Page<Trial> = ok(
        server
            .get(&format!("/v1/studies/{}/trials?limit=1000", study.id))
            .await,
        200,
    )
    .await;
    assert_eq!(trials.items.len(), total as usize);
    // Every tell arrived at its own trial.
    for t in &trials.items {
        assert_eq!(t.state, TrialState::Completed);
        assert_eq!(t.target, Some(objective(&t.unit)), "trial {}", t.id);
    }
    for c in 0..CLIENTS {
        let own = trials
            .items
            .iter()
            .filter(|t| t.client_id.as_deref() == Some(&format!("client-{c}")))
            .count();
        assert_eq!(own, TRIALS_PER_CLIENT);
    }
    // Initial design points in order, then model-based points (random ones while the first
    // clients still hold the whole design and nothing is modelled), all kept apart.
    let design: Vec<u32> = trials.items.iter().filter_map(|t| t.design_index).collect();
    assert_eq!(design, (0..10).collect::<Vec<u32>>());
    let later = &trials.items[10..];
    assert!(later.iter().all(|t| t.origin != TrialOrigin::InitialDesign));
    assert!(
        later
            .iter()
            .filter(|t| t.origin == TrialOrigin::Acquisition)
            .count()
            > 60
    );
    common::assert_separated(&trials.items[..], 10);
}

on_both_backends!(points_pending_at_the_same_time_all_differ, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

async fn points_pending_at_the_same_time_all_differ(backend: Backend) {
    let server = Arc::new(TestServer::start_on(backend).await);
    let study = server
        .create_study(json!({
            "name": "rounds",
            "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
            "initial_design": 8,
            "hyperparameters": {"mode": "fixed", "length_scales": [0.2, 0.2], "signal_variance": 1.0},
            "seed": 9
        }))
        .await;
    for round in 0..4 {
        // All clients ask concurrently, so all their trials are pending at once.
        let asks: Vec<_> = (0..CLIENTS)
            .map(|c| {
                let server = server.clone();
                tokio::spawn(async move {
                    let client = format!("client-{c}");
                    server.ask(study.id, json!({"client_id": client})).await
                })
            })
            .collect();
        let mut trials = Vec::new();
        for ask in asks {
            trials.push(ask.await.unwrap().trials.remove(0));
        }
        for (i, a) in trials.iter().enumerate() {
            for b in &trials[..i] {
                assert_ne!(
                    a.unit, b.unit,
                    "round {round}: trials {} and {}",
                    a.id, b.id
                );
            }
        }
        let tells: Vec<_> = trials
            .into_iter()
            .map(|t| {
                let server = server.clone();
                tokio::spawn(async move {
                    let value = objective(&t.unit);
                    server
                        .tell(study.id, t.id, json!({"kind": "quality", "value": value}))
                        .await
                })
            })
            .collect();
        for tell in tells {
            assert_eq!(tell.await.unwrap().state, TrialState::Completed);
        }
    }
    let progress = server.study(study.id).await.progress;
    assert_eq!(
        (progress.completed, progress.pending),
        (4 * CLIENTS as u64, 0)
    );
}

on_both_backends!(asks_on_more_studies_than_the_pool_has_connections_all_answer, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// 24 asks sent together, each on its own study (more than PostgreSQL's 16 connections):
/// every one answers 200 at once. Each ask holds a connection for its study lock and reads
/// through another; with every connection held by a lock, all waited for the pool's 30 s
/// acquire timeout and answered 500.
async fn asks_on_more_studies_than_the_pool_has_connections_all_answer(backend: Backend) {
    let server = Arc::new(TestServer::start_on(backend).await);
    let mut studies = Vec::new();
    for i in 0..24 {
        let body = json!({"name": format!("study {i}"), "parameters": [{"name": "a", "low": 0, "high": 1}]});
        studies.push(server.create_study(body).await.id);
    }
    let start = std::time::Instant::now();
    let mut together = tokio::task::JoinSet::new();
    for id in studies {
        let server = server.clone();
        together.spawn(async move {
            let response = server
                .post(&format!("/v1/studies/{id}/ask"), &json!({}))
                .await;
            response.status().as_u16()
        });
    }
    let statuses = together.join_all().await;
    assert!(statuses.iter().all(|s| *s == 200), "{statuses:?}");
    assert!(
        start.elapsed() < Duration::from_secs(20),
        "{:?} for 24 initial-design asks",
        start.elapsed()
    );
}

/// Asks on more studies at once than a server runs engine calls: at most
/// `MAX_RUNNING_ENGINE_CALLS` run at a time (each holds its study's model in memory, so
/// unbounded concurrent calls on many studies could exhaust it), the others wait their turn,
/// and every ask is answered; asks whose clients gave up while they waited are not counted as
/// waiting any more. The metrics show both counts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn engine_calls_beyond_the_cap_wait_their_turn() {
    use ubo::app::MAX_RUNNING_ENGINE_CALLS;
    let patient = MAX_RUNNING_ENGINE_CALLS + 4;
    let impatient = 4;
    let studies = patient + impatient;
    let server = Arc::new(TestServer::start().await);
    let mut ids = Vec::new();
    for i in 0..studies {
        // Each first ask fits 32 chains of 1500 burn-in sweeps: most of a second of CPU.
        let study = server
            .create_study(json!({
                "name": format!("slow {i}"),
                "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
                "initial_design": 0,
                "hyperparameters": {"mode": "mcmc", "particles": 32, "burn_in": 1500},
                "seed": i
            }))
            .await;
        for k in 0..10 {
            let (a, b) = (k as f64 / 10.0, ((k * 7) % 10) as f64 / 10.0);
            let r = server
                .post(
                    &format!("/v1/studies/{}/trials", study.id),
                    &json!({"parameters": {"a": a, "b": b},
                            "outcome": {"kind": "quality", "value": objective(&[a, b])}}),
                )
                .await;
            let _: Trial = ok(r, 201).await;
        }
        ids.push(study.id);
    }
    let (patient_ids, impatient_ids) = ids.split_at(patient);
    let asks: Vec<_> = patient_ids
        .iter()
        .map(|&id| {
            let server = server.clone();
            tokio::spawn(async move {
                server
                    .post(&format!("/v1/studies/{id}/ask"), &json!({}))
                    .await
            })
        })
        .collect();
    let gauge = |text: &str, state: &str| -> usize {
        let line = format!("ubo_engine_calls{{state=\"{state}\"}} ");
        text.lines()
            .find_map(|l| l.strip_prefix(&line))
            .unwrap_or_else(|| panic!("no {line} in the metrics"))
            .parse()
            .unwrap()
    };
    // Once every permit is taken, four more asks whose clients give up after 300 ms.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let hasty =
        ubo_client::Client::with_timeout(server.client.base(), Duration::from_millis(300)).unwrap();
    for &id in impatient_ids {
        let hasty = hasty.clone();
        tokio::spawn(async move { hasty.ask(id, &Default::default()).await });
    }
    let (mut most_running, mut most_waiting) = (0, 0);
    while !asks.iter().all(|a| a.is_finished()) {
        let text = server.client.metrics().await.unwrap();
        most_running = most_running.max(gauge(&text, "running"));
        most_waiting = most_waiting.max(gauge(&text, "waiting"));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for ask in asks {
        let answer = ask.await.unwrap();
        assert_eq!(
            answer.status().as_u16(),
            200,
            "{}",
            answer.text().await.unwrap()
        );
    }
    assert_eq!(
        most_running, MAX_RUNNING_ENGINE_CALLS,
        "the cap was never reached, or passed"
    );
    assert!(most_waiting > 0, "no call waited");
    let text = server.client.metrics().await.unwrap();
    assert_eq!((gauge(&text, "running"), gauge(&text, "waiting")), (0, 0));
}
