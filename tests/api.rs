//! The API's happy paths over real HTTP against a real SQLite file.

#[macro_use]
mod common;

use common::{Backend, TestServer, ok, problem, quick_study};
use serde_json::json;
use ubo::wire::{Best, Page, PredictResponse, Progress, Study, Trial, TrialOrigin, TrialState};

on_both_backends!(a_study_goes_from_create_to_best, #[tokio::test]);

async fn a_study_goes_from_create_to_best(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let study = server.create_study(quick_study("lifecycle", 3)).await;
    assert_eq!(study.settings.initial_design, 3);
    assert_eq!(study.settings.input_noise, vec![0.03]);
    assert_eq!(study.progress.total, 0);

    // Initial design first, with design indices in order.
    let asked = server.ask(study.id, json!({"count": 2})).await;
    assert!(!asked.resumed);
    assert_eq!(asked.trials.len(), 2);
    for (i, t) in asked.trials.iter().enumerate() {
        assert_eq!(t.state, TrialState::Pending);
        assert_eq!(t.origin, TrialOrigin::InitialDesign);
        assert_eq!(t.design_index, Some(i as u32));
        assert_eq!(t.parameters["x"], t.unit[0]);
    }
    for t in &asked.trials {
        let told = server
            .tell(
                study.id,
                t.id,
                json!({"kind": "quality", "value": t.unit[0]}),
            )
            .await;
        assert_eq!(told.state, TrialState::Completed);
        assert_eq!(told.target, Some(t.unit[0]));
        assert!(told.finished_at.is_some());
    }
    // Collisions are penalised below the worst quality by a share of the qualities' range
    // (the default scale), failures are kept out of the model.
    let (low, high) = (
        asked.trials[0].unit[0].min(asked.trials[1].unit[0]),
        asked.trials[0].unit[0].max(asked.trials[1].unit[0]),
    );
    let next = server.ask(study.id, json!({})).await.trials.remove(0);
    assert_eq!(next.design_index, Some(2));
    let collided = server
        .tell(
            study.id,
            next.id,
            json!({"kind": "collision", "contacts": 5}),
        )
        .await;
    let penalty = low - (high - low) * (1.0 - (-0.5f64).exp());
    assert!((collided.target.unwrap() - penalty).abs() < 1e-12);
    let failing = server.ask(study.id, json!({})).await.trials.remove(0);
    assert_ne!(failing.origin, TrialOrigin::InitialDesign);
    let failed = server
        .tell(
            study.id,
            failing.id,
            json!({"kind": "failed", "reason": "IK"}),
        )
        .await;
    assert_eq!((failed.state, failed.target), (TrialState::Failed, None));

    let best: Best = ok(
        server.get(&format!("/v1/studies/{}/best", study.id)).await,
        200,
    )
    .await;
    assert_eq!(best.observations, 3);
    let observed = best.observed.expect("an observed incumbent");
    // The two quality trials were told their own x; the collision is penalised below 0.
    let highest = asked
        .trials
        .iter()
        .max_by(|a, b| a.unit[0].total_cmp(&b.unit[0]))
        .unwrap();
    assert_eq!(observed.trial_id, highest.id);
    assert_eq!(observed.value, observed.target);
    let unscented = best.unscented.expect("an unscented incumbent");
    assert!(unscented.value.is_finite());
    assert_eq!(unscented.parameters.len(), 1);

    let predicted: PredictResponse = ok(
        server
            .post(
                &format!("/v1/studies/{}/predict", study.id),
                &json!({"points": [{"x": 0.25}, {"x": 0.75}]}),
            )
            .await,
        200,
    )
    .await;
    assert_eq!(predicted.predictions.len(), 2);
    for p in &predicted.predictions {
        assert!(p.mean.is_finite() && p.std >= 0.0 && p.ei >= 0.0 && p.uei >= 0.0);
    }

    let progress: Progress = ok(
        server
            .get(&format!("/v1/studies/{}/progress", study.id))
            .await,
        200,
    )
    .await;
    assert_eq!(
        (
            progress.completed,
            progress.failed,
            progress.pending,
            progress.asked
        ),
        (3, 1, 0, 4)
    );
    server.stop().await;
}

on_both_backends!(telling_is_idempotent_and_conflicts_are_refused, #[tokio::test]);

async fn telling_is_idempotent_and_conflicts_are_refused(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let study = server.create_study(quick_study("tell", 5)).await;
    let trial = server.ask(study.id, json!({})).await.trials.remove(0);
    let first = server
        .tell(study.id, trial.id, json!({"kind": "quality", "value": 0.5}))
        .await;
    let again = server
        .tell(study.id, trial.id, json!({"kind": "quality", "value": 0.5}))
        .await;
    assert_eq!(first, again);
    let path = format!("/v1/studies/{}/trials/{}/tell", study.id, trial.id);
    let conflict = problem(
        server
            .post(
                &path,
                &json!({"outcome": {"kind": "quality", "value": 0.7}}),
            )
            .await,
        409,
    )
    .await;
    assert!(conflict.detail.contains("0.5"), "{}", conflict.detail);
    let stored: Trial = ok(
        server
            .get(&format!("/v1/studies/{}/trials/{}", study.id, trial.id))
            .await,
        200,
    )
    .await;
    assert_eq!(stored, first);
    server.stop().await;
}

on_both_backends!(a_client_id_makes_ask_retry_safe, #[tokio::test]);

async fn a_client_id_makes_ask_retry_safe(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let study = server.create_study(quick_study("retry", 10)).await;
    let first = server
        .ask(study.id, json!({"count": 2, "client_id": "robot-1"}))
        .await;
    let retried = server
        .ask(study.id, json!({"count": 2, "client_id": "robot-1"}))
        .await;
    assert!(retried.resumed);
    assert_eq!(first.trials, retried.trials);
    // Another client gets other points.
    let other = server.ask(study.id, json!({"client_id": "robot-2"})).await;
    assert!(!other.resumed);
    assert!(first.trials.iter().all(|t| t.unit != other.trials[0].unit));
    // Once its trials are finished the client gets new ones.
    for t in &first.trials {
        server
            .tell(study.id, t.id, json!({"kind": "abandoned"}))
            .await;
    }
    let fresh = server.ask(study.id, json!({"client_id": "robot-1"})).await;
    assert!(!fresh.resumed);
    assert_eq!(fresh.trials[0].design_index, Some(3));
    assert_eq!(fresh.trials[0].client_id.as_deref(), Some("robot-1"));
    server.stop().await;
}

on_both_backends!(imports_listing_budget_and_delete, #[tokio::test]);

async fn imports_listing_budget_and_delete(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let mut body = quick_study("budget", 2);
    body["budget"] = json!(3);
    body["metadata"] = json!({"object": "mug"});
    let study = server.create_study(body).await;
    assert_eq!(study.metadata["object"], "mug");

    // Tell without ask: in the model, not asked, not counted against the budget.
    for x in [0.1, 0.2, 0.3] {
        let imported: Trial = ok(
            server
                .post(
                    &format!("/v1/studies/{}/trials", study.id),
                    &json!({"parameters": {"x": x}, "outcome": {"kind": "quality", "value": x}}),
                )
                .await,
            201,
        )
        .await;
        assert_eq!(imported.origin, TrialOrigin::Imported);
        assert_eq!(imported.state, TrialState::Completed);
    }
    let asked = server.ask(study.id, json!({"count": 3})).await;
    assert_eq!(asked.trials.len(), 3);
    let over = problem(
        server
            .post(&format!("/v1/studies/{}/ask", study.id), &json!({}))
            .await,
        409,
    )
    .await;
    assert_eq!(over.kind, "/problems/budget-exhausted");
    // Abandoned trials give their budget back.
    server
        .tell(study.id, asked.trials[0].id, json!({"kind": "abandoned"}))
        .await;
    let progress = server.study(study.id).await.progress;
    assert_eq!(progress.budget_left, Some(1));
    assert_eq!(
        (progress.total, progress.asked, progress.abandoned),
        (6, 3, 1)
    );

    let pending: Page<Trial> = ok(
        server
            .get(&format!("/v1/studies/{}/trials?state=pending", study.id))
            .await,
        200,
    )
    .await;
    assert_eq!(pending.total, 2);
    assert!(pending.items.iter().all(|t| t.state == TrialState::Pending));
    let page: Page<Trial> = ok(
        server
            .get(&format!("/v1/studies/{}/trials?limit=2&offset=1", study.id))
            .await,
        200,
    )
    .await;
    assert_eq!((page.total, page.items.len(), page.offset), (6, 2, 1));
    assert!(page.items[0].id < page.items[1].id);

    // The budget given back by the abandoned trial can be asked for once.
    let last = server.ask(study.id, json!({})).await;
    assert_eq!(last.trials.len(), 1);
    let over = problem(
        server
            .post(&format!("/v1/studies/{}/ask", study.id), &json!({}))
            .await,
        409,
    )
    .await;
    assert!(over.detail.contains("0 left"), "{}", over.detail);

    let second = server.create_study(quick_study("second", 2)).await;
    let studies: Page<Study> = ok(server.get("/v1/studies?limit=1&offset=1").await, 200).await;
    assert_eq!(studies.total, 2);
    assert_eq!(studies.items[0].id, second.id);

    server.client.delete_study(study.id).await.unwrap();
    let again = server.client.delete_study(study.id).await.unwrap_err();
    assert_eq!(
        (again.status(), again.kind()),
        (Some(404), Some("study-not-found"))
    );
    problem(server.get(&format!("/v1/studies/{}", study.id)).await, 404).await;
    let gone = server
        .post(&format!("/v1/studies/{}/ask", study.id), &json!({}))
        .await;
    assert_eq!(problem(gone, 404).await.kind, "/problems/study-not-found");
    problem(
        server
            .get(&format!(
                "/v1/studies/{}/trials/{}",
                study.id, asked.trials[1].id
            ))
            .await,
        404,
    )
    .await;
    server.stop().await;
}

on_both_backends!(health_metrics_and_openapi_answer, #[tokio::test]);

async fn health_metrics_and_openapi_answer(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let study = server.create_study(quick_study("metrics", 2)).await;
    let trial = server.ask(study.id, json!({})).await.trials.remove(0);
    server
        .tell(study.id, trial.id, json!({"kind": "quality", "value": 1.0}))
        .await;
    let _ = server.ask(study.id, json!({})).await;
    // Made-up methods are counted as "other": the metrics do not grow with what clients send.
    for i in 0..20 {
        let method = reqwest::Method::from_bytes(format!("ZZZ{i}").as_bytes()).unwrap();
        let sent = server.client.http().request(method, server.url("/healthz"));
        assert_eq!(sent.send().await.unwrap().status(), 405);
    }
    let metrics = server.get("/metrics").await;
    assert!(
        metrics.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain")
    );
    let text = metrics.text().await.unwrap();
    assert!(text.contains(
        r#"ubo_http_requests_total{route="/v1/studies/{study_id}/ask",method="POST",status="200"} 2"#
    ), "{text}");
    assert!(text.contains("ubo_ask_duration_seconds_count 2"), "{text}");
    assert!(!text.contains("ZZZ"), "{text}");
    assert!(
        text.contains(
            r#"ubo_http_requests_total{route="/healthz",method="other",status="405"} 20"#
        ),
        "{text}"
    );
    assert!(
        text.contains(r#"ubo_trials{state="completed"} 1"#),
        "{text}"
    );
    assert!(text.contains(r#"ubo_trials{state="pending"} 1"#), "{text}");
    let doc: serde_json::Value = ok(server.get("/openapi.json").await, 200).await;
    assert!(doc["paths"]["/v1/studies/{study_id}/ask"]["post"].is_object());
    server.stop().await;
}
