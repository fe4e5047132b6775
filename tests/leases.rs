//! Trial leases over real HTTP against the real binary: a vanished client's trials expire (out
//! of the fantasies and the budget, shown in the counts and the metrics), a heartbeating client
//! keeps its trial, a late tell is accepted, and a lease survives a restart.

#[macro_use]
mod common;

use std::time::Duration;

use common::{Backend, Binary};
use serde_json::{Value, json};
use ubo::wire::{AskResponse, Progress, Study, Trial, TrialState};

fn study(name: &str, lease_seconds: u32) -> Value {
    json!({
        "name": name,
        "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
        "initial_design": 2, "budget": 10, "seed": 21, "lease_seconds": lease_seconds,
        "hyperparameters": {"mode": "fixed", "length_scales": [0.3, 0.3], "signal_variance": 1.0}
    })
}

fn objective(x: &[f64]) -> f64 {
    (4.0 * x[0]).sin() + x[1]
}

/// Creates a study, asks and tells its two design points.
async fn started(server: &Binary, name: &str, lease_seconds: u32) -> Study {
    let s: Study = server.post("/v1/studies", study(name, lease_seconds)).await;
    let asked: AskResponse = server
        .post(&format!("/v1/studies/{}/ask", s.id), json!({"count": 2}))
        .await;
    for t in &asked.trials {
        let _: Trial = server
            .post(
                &format!("/v1/studies/{}/trials/{}/tell", s.id, t.id),
                json!({"outcome": {"kind": "quality", "value": objective(&t.unit)}}),
            )
            .await;
    }
    s
}

async fn ask(server: &Binary, study: i64, body: Value) -> AskResponse {
    server.post(&format!("/v1/studies/{study}/ask"), body).await
}

async fn metric(server: &Binary, line: &str) -> String {
    let text = server.client.metrics().await.unwrap();
    text.lines()
        .find(|l| l.starts_with(line))
        .unwrap_or_else(|| panic!("no {line} in the metrics"))
        .to_owned()
}

on_both_backends!(a_vanished_clients_trials_expire_and_leave_the_model_and_the_budget, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

async fn a_vanished_clients_trials_expire_and_leave_the_model_and_the_budget(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    // Three studies alike: one whose client vanishes holding three trials (1 s leases); one
    // that abandons three trials (never fantasies either); one that keeps three pending.
    let vanished = started(&server, "vanished", 1).await;
    let abandoned = started(&server, "abandoned", 1).await;
    let held = started(&server, "held", 600).await;
    let gone = ask(
        &server,
        vanished.id,
        json!({"count": 3, "client_id": "robot"}),
    )
    .await;
    for t in &ask(&server, abandoned.id, json!({"count": 3})).await.trials {
        let _: Trial = server
            .post(
                &format!("/v1/studies/{}/trials/{}/tell", abandoned.id, t.id),
                json!({"outcome": {"kind": "abandoned"}}),
            )
            .await;
    }
    let _ = ask(&server, held.id, json!({"count": 3})).await;
    let progress: Progress = server
        .get(&format!("/v1/studies/{}/progress", vanished.id))
        .await;
    assert_eq!((progress.pending, progress.budget_left), (3, Some(5)));

    tokio::time::sleep(Duration::from_millis(1300)).await;
    // The list of studies, read first, counts them expired too.
    let list: Value = server.get("/v1/studies").await;
    let listed = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == vanished.id)
        .unwrap();
    assert_eq!(
        (
            &listed["progress"]["pending"],
            &listed["progress"]["expired"]
        ),
        (&json!(0), &json!(3)),
        "{listed}"
    );
    let progress: Progress = server
        .get(&format!("/v1/studies/{}/progress", vanished.id))
        .await;
    assert_eq!(
        (progress.pending, progress.expired, progress.budget_left),
        (0, 3, Some(8)),
        "expired, and counted back into the budget"
    );
    let trials: Value = server
        .get(&format!("/v1/studies/{}/trials?state=expired", vanished.id))
        .await;
    assert_eq!(trials["total"], 3);
    assert_eq!(
        metric(&server, "ubo_trials{state=\"expired\"}").await,
        "ubo_trials{state=\"expired\"} 3"
    );
    // The next suggestion is the one a study without those fantasies gives, not the one with.
    let next = ask(&server, vanished.id, json!({})).await.trials.remove(0);
    let without = ask(&server, abandoned.id, json!({})).await.trials.remove(0);
    let with = ask(&server, held.id, json!({})).await.trials.remove(0);
    assert_eq!(
        next.unit, without.unit,
        "the expired trials are no fantasies"
    );
    assert_ne!(
        next.unit, with.unit,
        "pending fantasies do change the suggestion"
    );
    // The vanished client's id holds nothing any more: asking again gets a fresh trial.
    let again = ask(&server, vanished.id, json!({"client_id": "robot"})).await;
    assert!(!again.resumed);
    assert!(gone.trials.iter().all(|t| t.id != again.trials[0].id));
}

on_both_backends!(a_heartbeating_client_keeps_its_trial_and_a_late_tell_is_accepted, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

async fn a_heartbeating_client_keeps_its_trial_and_a_late_tell_is_accepted(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let s = started(&server, "heartbeats", 1).await;
    let kept = ask(&server, s.id, json!({})).await.trials.remove(0);
    let lapsed = ask(&server, s.id, json!({})).await.trials.remove(0);
    assert!(kept.lease_expires_at.is_some());
    // Three and a half lease lengths, a heartbeat every 0.3 s for one of the two trials.
    for _ in 0..12 {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let beat = server.client.heartbeat(s.id, kept.id).await.unwrap();
        assert_eq!(beat.state, ubo::wire::TrialState::Pending);
        assert!(beat.lease_expires_at > kept.lease_expires_at);
    }
    let kept_now = server.client.trial(s.id, kept.id).await.unwrap();
    let lapsed_now = server.client.trial(s.id, lapsed.id).await.unwrap();
    assert_eq!(
        (kept_now.state, lapsed_now.state),
        (TrialState::Pending, TrialState::Expired)
    );
    // A heartbeat cannot revive an expired trial: 409, which says to tell anyway.
    let e = server.client.heartbeat(s.id, lapsed.id).await.unwrap_err();
    assert_eq!((e.status(), e.kind()), (Some(409), Some("lease-expired")));
    assert!(
        e.problem()
            .unwrap()
            .detail
            .contains("late tell is accepted")
    );
    // Its point may be handed out again; the late tell is accepted all the same and its
    // observation enters the model.
    let _ = ask(&server, s.id, json!({"count": 2})).await;
    let value = objective(&lapsed.unit);
    let told = server
        .client
        .tell(s.id, lapsed.id, ubo::wire::Outcome::Quality { value })
        .await
        .unwrap();
    assert_eq!(
        (told.state, told.target),
        (TrialState::Completed, Some(value))
    );
    let told = server
        .client
        .tell(s.id, kept.id, ubo::wire::Outcome::Quality { value: 0.1 })
        .await
        .unwrap();
    assert_eq!(told.state, TrialState::Completed);
    // A heartbeat on a told trial says so, not to tell it.
    let e = server.client.heartbeat(s.id, kept.id).await.unwrap_err();
    assert_eq!((e.status(), e.kind()), (Some(409), Some("trial-finished")));
    let detail = e.problem().unwrap().detail.clone();
    assert!(detail.contains("was told already"), "{detail}");
    let best = server.client.best(s.id).await.unwrap();
    assert_eq!(
        best.observations, 4,
        "both told observations are in the model"
    );
}

on_both_backends!(leases_survive_a_restart_on_the_database_clock, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// Leases are stored with the trial, on the database's clock: one survives a restart
/// unchanged, and one that runs out while the server is down is expired when it is back.
async fn leases_survive_a_restart_on_the_database_clock(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let long = started(&server, "long", 600).await;
    let short = started(&server, "short", 1).await;
    let held = ask(&server, long.id, json!({"client_id": "arm"}))
        .await
        .trials
        .remove(0);
    let brief = ask(&server, short.id, json!({"client_id": "arm"}))
        .await
        .trials
        .remove(0);
    server.kill();
    tokio::time::sleep(Duration::from_millis(1300)).await;
    let server = Binary::start(&db, &[]).await;
    let resumed = ask(&server, long.id, json!({"client_id": "arm"})).await;
    assert!(resumed.resumed);
    assert_eq!(resumed.trials[0].lease_expires_at, held.lease_expires_at);
    let after = server.client.trial(short.id, brief.id).await.unwrap();
    assert_eq!(after.state, TrialState::Expired);
    assert_eq!(
        after.finished_at, brief.lease_expires_at,
        "expired when its lease ran out"
    );
    let fresh = ask(&server, short.id, json!({"client_id": "arm"})).await;
    assert!(!fresh.resumed, "an expired trial is not handed back");
}
