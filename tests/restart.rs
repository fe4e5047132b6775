//! The `ubo` binary killed with SIGKILL in the middle of a study and started again on the same
//! database: nothing told is lost, and the study continues exactly as if it had not stopped.

#[macro_use]
mod common;

use std::process::Command;

use common::{Backend, Binary};
use serde_json::{Value, json};
use ubo::wire::{AskResponse, Id, Page, Study, Trial, TrialState};

/// Asks and tells `n` trials of a study, returning their points.
async fn run(server: &Binary, study: Id, n: usize) -> Vec<Vec<f64>> {
    let mut points = Vec::new();
    for _ in 0..n {
        let asked: AskResponse = server
            .post(&format!("/v1/studies/{study}/ask"), json!({}))
            .await;
        let trial = &asked.trials[0];
        let path = format!("/v1/studies/{study}/trials/{}/tell", trial.id);
        let outcome = json!({"outcome": {"kind": "quality", "value": objective(&trial.unit)}});
        let _: Trial = server.post(&path, outcome).await;
        points.push(trial.unit.clone());
    }
    points
}

fn objective(x: &[f64]) -> f64 {
    (6.0 * x[0]).sin() + (-(x[1] - 0.3).powi(2) * 8.0).exp()
}

fn study_body(name: &str) -> Value {
    json!({
        "name": name,
        "parameters": [{"name": "a", "low": -1, "high": 1}, {"name": "b", "low": 0, "high": 2}],
        "initial_design": 4,
        // A short MCMC chain: the restarted engine must pick it up where it stopped.
        "hyperparameters": {"mode": "mcmc", "particles": 3, "burn_in": 20, "sweeps": 2},
        "seed": 42
    })
}

on_both_backends!(a_killed_server_loses_nothing_and_continues_the_study, #[tokio::test]);

async fn a_killed_server_loses_nothing_and_continues_the_study(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;

    let first = Binary::start(&db, &[]).await;
    let reference: Study = first.post("/v1/studies", study_body("uninterrupted")).await;
    let interrupted: Study = first.post("/v1/studies", study_body("interrupted")).await;
    // The reference study makes the same calls without a restart in between.
    let mut expected = run(&first, reference.id, 6).await;
    let reference_held: AskResponse = first
        .post(
            &format!("/v1/studies/{}/ask", reference.id),
            json!({"client_id": "arm"}),
        )
        .await;
    let path = format!(
        "/v1/studies/{}/trials/{}/tell",
        reference.id, reference_held.trials[0].id
    );
    let _: Trial = first
        .post(&path, json!({"outcome": {"kind": "abandoned"}}))
        .await;
    expected.push(reference_held.trials[0].unit.clone());
    expected.extend(run(&first, reference.id, 3).await);

    let mut points = run(&first, interrupted.id, 6).await;
    // One more trial asked and left pending when the server dies.
    let held: AskResponse = first
        .post(
            &format!("/v1/studies/{}/ask", interrupted.id),
            json!({"client_id": "arm"}),
        )
        .await;
    first.kill();

    let second = Binary::start(&db, &[]).await;
    let study: Study = second.get(&format!("/v1/studies/{}", interrupted.id)).await;
    assert_eq!(
        (
            study.progress.completed,
            study.progress.pending,
            study.progress.asked
        ),
        (6, 1, 7)
    );
    let trials: Page<Trial> = second
        .get(&format!("/v1/studies/{}/trials", interrupted.id))
        .await;
    for (trial, point) in trials.items.iter().zip(&points) {
        assert_eq!(&trial.unit, point);
        assert_eq!(trial.target, Some(objective(point)), "trial {}", trial.id);
    }
    // The pending trial survived too, and its client gets it back.
    let resumed: AskResponse = second
        .post(
            &format!("/v1/studies/{}/ask", interrupted.id),
            json!({"client_id": "arm"}),
        )
        .await;
    assert!(resumed.resumed);
    assert_eq!(resumed.trials, held.trials);
    let path = format!(
        "/v1/studies/{}/trials/{}/tell",
        interrupted.id, held.trials[0].id
    );
    let abandoned: Trial = second
        .post(&path, json!({"outcome": {"kind": "abandoned"}}))
        .await;
    assert_eq!(abandoned.state, TrialState::Abandoned);

    points.push(held.trials[0].unit.clone());
    points.extend(run(&second, interrupted.id, 3).await);
    let study: Study = second.get(&format!("/v1/studies/{}", interrupted.id)).await;
    assert_eq!((study.progress.completed, study.progress.asked), (9, 10));
    // After the restart the study goes on bit for bit as the one that never stopped: the engine
    // was rebuilt from the stored settings, chain state and observations.
    assert_eq!(points, expected);
    second.kill();
}

#[tokio::test]
async fn sigterm_shuts_the_server_down_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("ubo.db");
    let mut server = Binary::start(&db, &[]).await;
    let created: Study = server.post("/v1/studies", study_body("term")).await;
    let status = Command::new("kill")
        .args(["-TERM", &server.pid().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let mut exit = None;
    for _ in 0..200 {
        if let Some(code) = server.try_wait().unwrap() {
            exit = Some(code);
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(25)).await;
    }
    let exit = exit.expect("ubo did not stop on SIGTERM");
    assert!(exit.success(), "{exit:?}");
    // The write-ahead log was checkpointed and the data is all in the database file.
    assert!(!dir.path().join("ubo.db-wal").exists());
    let again = Binary::start(&db, &[]).await;
    let study: Study = again.get(&format!("/v1/studies/{}", created.id)).await;
    assert_eq!(study.name, "term");
    again.kill();
}
