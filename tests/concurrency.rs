//! 16 concurrent clients asking and telling on one study: no duplicate point, no lost tell.

mod common;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use common::{TestServer, ok};
use serde_json::json;
use ubo::wire::{Page, Trial, TrialOrigin, TrialState};

const CLIENTS: usize = 16;
const TRIALS_PER_CLIENT: usize = 10;

fn objective(x: &[f64]) -> f64 {
    -((x[0] - 0.3).powi(2) + (x[1] - 0.6).powi(2))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_clients_get_distinct_points_and_lose_no_tell() {
    let server = Arc::new(TestServer::start().await);
    let study = server
        .create_study(json!({
            "name": "concurrent",
            "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
            // The last 60 trials come from the model, with the other clients' pending points in it.
            "initial_design": 100,
            "hyperparameters": {"mode": "fixed", "length_scales": [0.2, 0.2], "signal_variance": 1.0},
            "seed": 5
        }))
        .await;
    // The points the clients hold: added when an ask returns, removed when the tell returns, so
    // a point in here is certainly pending on the server.
    let held: Arc<Mutex<HashMap<Vec<u64>, i64>>> = Arc::default();
    let clients: Vec<_> = (0..CLIENTS)
        .map(|c| {
            let (server, held) = (server.clone(), held.clone());
            tokio::spawn(async move {
                let client_id = format!("client-{c}");
                for _ in 0..TRIALS_PER_CLIENT {
                    let asked = server.ask(study.id, json!({"client_id": client_id})).await;
                    assert!(!asked.resumed, "{client_id} held no unfinished trial");
                    let trial = &asked.trials[0];
                    let key: Vec<u64> = trial.unit.iter().map(|v| v.to_bits()).collect();
                    if let Some(other) = held.lock().unwrap().insert(key.clone(), trial.id) {
                        panic!("trial {} got the point of pending trial {other}", trial.id);
                    }
                    let value = objective(&trial.unit);
                    server
                        .tell(
                            study.id,
                            trial.id,
                            json!({"kind": "quality", "value": value}),
                        )
                        .await;
                    held.lock().unwrap().remove(&key);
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
    // Initial design points in order, then model-based points.
    let design: Vec<u32> = trials.items.iter().filter_map(|t| t.design_index).collect();
    assert_eq!(design, (0..100).collect::<Vec<u32>>());
    assert!(
        trials.items[100..]
            .iter()
            .all(|t| t.origin == TrialOrigin::Acquisition)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn points_pending_at_the_same_time_all_differ() {
    let server = Arc::new(TestServer::start().await);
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
