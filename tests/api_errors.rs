//! Every bad request gets an RFC 9457 problem body saying what is wrong, and changes nothing.

#[macro_use]
mod common;

use common::{Backend, TestServer, ok, problem, quick_study};
use serde_json::{Value, json};

/// One bad request and the problem it must produce.
struct Case {
    what: &'static str,
    method: &'static str,
    path: String,
    content_type: Option<&'static str>,
    body: String,
    status: u16,
    kind: &'static str,
    /// A JSON pointer that the problem's `errors` must name.
    pointer: Option<&'static str>,
}

fn case(what: &'static str, method: &'static str, path: String, body: &str) -> Case {
    Case {
        what,
        method,
        path,
        content_type: Some("application/json"),
        body: body.to_owned(),
        status: 0,
        kind: "",
        pointer: None,
    }
}

impl Case {
    fn expect(mut self, status: u16, kind: &'static str) -> Self {
        self.status = status;
        self.kind = kind;
        self
    }

    fn at(mut self, pointer: &'static str) -> Self {
        self.pointer = Some(pointer);
        self
    }

    fn content_type(mut self, content_type: Option<&'static str>) -> Self {
        self.content_type = content_type;
        self
    }
}

/// Everything the study's data looks like from outside.
async fn snapshot(server: &TestServer, study: i64) -> String {
    let study = server
        .get(&format!("/v1/studies/{study}"))
        .await
        .text()
        .await
        .unwrap();
    let trials = server
        .get("/v1/studies/1/trials?limit=1000")
        .await
        .text()
        .await
        .unwrap();
    let studies = server.get("/v1/studies").await.text().await.unwrap();
    format!("{study}\n{trials}\n{studies}")
}

on_both_backends!(bad_requests_get_problem_bodies_and_change_nothing, #[tokio::test]);

async fn bad_requests_get_problem_bodies_and_change_nothing(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let mut body = quick_study("errors", 3);
    body["parameters"] = json!([
        {"name": "x", "low": 0.0, "high": 1.0},
        {"name": "y", "low": -2.0, "high": 2.0}
    ]);
    body["hyperparameters"] =
        json!({"mode": "fixed", "length_scales": [0.2, 0.2], "signal_variance": 1.0});
    body["budget"] = json!(4);
    let study = server.create_study(body).await;
    assert_eq!(study.id, 1);
    let asked = server.ask(1, json!({"count": 2})).await;
    let (told, pending) = (asked.trials[0].id, asked.trials[1].id);
    server
        .tell(1, told, json!({"kind": "quality", "value": 1.0}))
        .await;

    let s = "/v1/studies".to_owned();
    let ask = "/v1/studies/1/ask".to_owned();
    let tell = format!("/v1/studies/1/trials/{pending}/tell");
    let import = "/v1/studies/1/trials".to_owned();
    let predict = "/v1/studies/1/predict".to_owned();
    let big = format!("{{\"name\": \"{}\"}}", "x".repeat(2 << 20));
    // {"note":"..."} one byte over the metadata's bound as compact JSON.
    let over_metadata = json!({
        "name": "a",
        "parameters": [{"name": "x", "low": 0, "high": 1}],
        "metadata": {"note": "m".repeat(ubo::app::MAX_METADATA_BYTES - 10)},
    })
    .to_string();
    let cases = vec![
        // The transport: syntax, media type, size, routes, methods.
        case("malformed JSON", "POST", ask.clone(), "{\"count\": ").expect(400, "malformed-json"),
        case("trailing garbage", "POST", ask.clone(), "{} x").expect(400, "malformed-json"),
        case(
            "nested past the bound",
            "POST",
            s.clone(),
            &format!(
                r#"{{"name": "a", "parameters": [{{"name": "x", "low": 0, "high": 1}}], "metadata": {{"a": {}1{}}}}}"#,
                "[".repeat(200),
                "]".repeat(200)
            ),
        )
        .expect(422, "invalid-request"),
        case("no content type", "POST", ask.clone(), "{}")
            .content_type(None)
            .expect(415, "unsupported-media-type"),
        case("text content type", "POST", ask.clone(), "{}")
            .content_type(Some("text/plain"))
            .expect(415, "unsupported-media-type"),
        case("body over the limit", "POST", s.clone(), &big).expect(413, "payload-too-large"),
        case("unknown route", "GET", "/v2/studies".into(), "").expect(404, "route-not-found"),
        case("wrong method", "PUT", ask.clone(), "{}").expect(405, "method-not-allowed"),
        case("wrong method on a study", "POST", "/v1/studies/1".into(), "{}")
            .expect(405, "method-not-allowed"),
        case("non-numeric id", "GET", "/v1/studies/one".into(), "").expect(400, "bad-request"),
        case("negative limit", "GET", "/v1/studies?limit=-1".into(), "").expect(400, "bad-request"),
        case("zero limit", "GET", "/v1/studies?limit=0".into(), "")
            .expect(422, "invalid-request")
            .at("limit"),
        case("unknown query parameter", "GET", "/v1/studies/1/trials?sate=pending".into(), "")
            .expect(400, "bad-request"),
        case("unknown state filter", "GET", "/v1/studies/1/trials?state=done".into(), "")
            .expect(400, "bad-request"),
        // Unknown things.
        case("unknown study", "GET", "/v1/studies/99".into(), "").expect(404, "study-not-found"),
        case("ask on unknown study", "POST", "/v1/studies/99/ask".into(), "{}")
            .expect(404, "study-not-found"),
        case("unknown trial", "GET", "/v1/studies/1/trials/999".into(), "")
            .expect(404, "trial-not-found"),
        case(
            "tell unknown trial",
            "POST",
            "/v1/studies/1/trials/999/tell".into(),
            r#"{"outcome": {"kind": "abandoned"}}"#,
        )
        .expect(404, "trial-not-found"),
        // Study definitions.
        case("no parameters", "POST", s.clone(), r#"{"name": "a", "parameters": []}"#)
            .expect(422, "invalid-request")
            .at("/parameters"),
        case(
            "inverted bounds",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 1, "high": 0}]}"#,
        )
        .expect(422, "invalid-request")
        .at("/parameters/0"),
        case(
            "missing bound",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 1}]}"#,
        )
        .expect(422, "invalid-request")
        .at("/parameters/0"),
        case(
            "infinite bound",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1e999}]}"#,
        )
        .expect(422, "invalid-request")
        .at("/parameters/0/high"),
        case(
            "negative input noise",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "input_noise": -0.1}"#,
        )
        .expect(422, "invalid-request")
        .at("/input_noise"),
        case(
            "input noise of the wrong length",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "input_noise": [0.1, 0.2]}"#,
        )
        .expect(422, "invalid-request")
        .at("/input_noise"),
        case(
            "input noise with a string in its list",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}, {"name": "y", "low": 0, "high": 1}], "input_noise": [0.1, "a"]}"#,
        )
        .expect(422, "invalid-request")
        .at("/input_noise/1"),
        case(
            "a number for a penalty scale",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "collision_penalty": {"scale": 3}}"#,
        )
        .expect(422, "invalid-request")
        .at("/collision_penalty/scale"),
        case(
            "a boolean for a strategy",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "strategy": true}"#,
        )
        .expect(422, "invalid-request")
        .at("/strategy"),
        case(
            "a number for a strategy in a broken document",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "strategy": 1"#,
        )
        .expect(400, "malformed-json"),
        case(
            "negative initial design",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "initial_design": -1}"#,
        )
        .expect(422, "invalid-request")
        .at("/initial_design"),
        case(
            "negative particle count",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "hyperparameters": {"mode": "mcmc", "particles": -1}}"#,
        )
        .expect(422, "invalid-request")
        .at("/hyperparameters/particles"),
        case(
            "length-scales not a list",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "hyperparameters": {"mode": "fixed", "length_scales": 0.5, "signal_variance": 1}}"#,
        )
        .expect(422, "invalid-request")
        .at("/hyperparameters/length_scales"),
        case(
            "unknown field",
            "POST",
            s.clone(),
            r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "budjet": 3}"#,
        )
        .expect(422, "invalid-request"),
        case("blank name", "POST", s.clone(), r#"{"name": " ", "parameters": [{"name": "x", "low": 0, "high": 1}]}"#)
            .expect(422, "invalid-request")
            .at("/name"),
        case("metadata not an object", "POST", s.clone(), r#"{"name": "a", "parameters": [{"name": "x", "low": 0, "high": 1}], "metadata": [1]}"#)
            .expect(422, "invalid-request")
            .at("/metadata"),
        case("metadata over its bound", "POST", s.clone(), &over_metadata)
            .expect(422, "invalid-request")
            .at("/metadata"),
        // Ask.
        case("negative count", "POST", ask.clone(), r#"{"count": -1}"#)
            .expect(422, "invalid-request")
            .at("/count"),
        case("zero count", "POST", ask.clone(), r#"{"count": 0}"#)
            .expect(422, "invalid-request")
            .at("/count"),
        case("count beyond the budget", "POST", ask.clone(), r#"{"count": 3}"#)
            .expect(409, "budget-exhausted"),
        case("count as a string", "POST", ask.clone(), r#"{"count": "2"}"#)
            .expect(422, "invalid-request")
            .at("/count"),
        // Tell.
        case("outcome missing", "POST", tell.clone(), "{}").expect(422, "invalid-request"),
        case("unknown outcome kind", "POST", tell.clone(), r#"{"outcome": {"kind": "great"}}"#)
            .expect(422, "invalid-request")
            .at("/outcome/kind"),
        case("outcome kind not a string", "POST", tell.clone(), r#"{"outcome": {"kind": 1, "value": 1}}"#)
            .expect(422, "invalid-request")
            .at("/outcome/kind"),
        case("quality missing its value", "POST", tell.clone(), r#"{"outcome": {"kind": "quality"}}"#)
            .expect(422, "invalid-request")
            .at("/outcome"),
        case("infinite quality", "POST", tell.clone(), r#"{"outcome": {"kind": "quality", "value": -1e999}}"#)
            .expect(422, "invalid-request")
            .at("/outcome/value"),
        case("quality as a string", "POST", tell.clone(), r#"{"outcome": {"kind": "quality", "value": "NaN"}}"#)
            .expect(422, "invalid-request")
            .at("/outcome/value"),
        case("negative contacts", "POST", tell.clone(), r#"{"outcome": {"kind": "collision", "contacts": -2}}"#)
            .expect(422, "invalid-request")
            .at("/outcome/contacts"),
        case("a NUL in a failure reason", "POST", tell.clone(), r#"{"outcome": {"kind": "failed", "reason": "gripper\u0000jam"}}"#)
            .expect(422, "invalid-request")
            .at("/outcome/reason"),
        case(
            "a different outcome for a told trial",
            "POST",
            format!("/v1/studies/1/trials/{told}/tell"),
            r#"{"outcome": {"kind": "quality", "value": 2.0}}"#,
        )
        .expect(409, "outcome-conflict"),
        // Tell without ask, and predict.
        case("parameter out of bounds", "POST", import.clone(), r#"{"parameters": {"x": 0.5, "y": 2.5}, "outcome": {"kind": "quality", "value": 1}}"#)
            .expect(422, "invalid-request")
            .at("/parameters/y"),
        case("parameter missing", "POST", import.clone(), r#"{"parameters": {"x": 0.5}, "outcome": {"kind": "quality", "value": 1}}"#)
            .expect(422, "invalid-request")
            .at("/parameters/y"),
        case("unknown parameter", "POST", import.clone(), r#"{"parameters": {"x": 0.5, "y": 0, "z": 1}, "outcome": {"kind": "quality", "value": 1}}"#)
            .expect(422, "invalid-request")
            .at("/parameters/z"),
        case("infinite parameter", "POST", import.clone(), r#"{"parameters": {"x": 1e400, "y": 0}, "outcome": {"kind": "quality", "value": 1}}"#)
            .expect(422, "invalid-request")
            .at("/parameters/x"),
        case("predict no points", "POST", predict.clone(), r#"{"points": []}"#)
            .expect(422, "invalid-request")
            .at("/points"),
        case("predict out of bounds", "POST", predict.clone(), r#"{"points": [{"x": 0.5, "y": 0}, {"x": -1, "y": 0}]}"#)
            .expect(422, "invalid-request")
            .at("/points/1/x"),
    ];

    let before = snapshot(&server, 1).await;
    let mut failures = Vec::new();
    for case in &cases {
        if let Err(e) = check(&server, case).await {
            failures.push(format!("{}: {e}", case.what));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(
        before,
        snapshot(&server, 1).await,
        "a bad request changed stored data"
    );
    server.stop().await;
}

/// Sends a case's request and checks its problem body.
async fn check(server: &TestServer, case: &Case) -> Result<(), String> {
    let method = reqwest::Method::from_bytes(case.method.as_bytes()).unwrap();
    let mut request = server.client.http().request(method, server.url(&case.path));
    if let Some(content_type) = case.content_type {
        request = request.header("content-type", content_type);
    }
    if !case.body.is_empty() {
        request = request.body(case.body.clone());
    }
    let response = request.send().await.map_err(|e| e.to_string())?;
    let status = response.status().as_u16();
    let content_type = response
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_owned();
    let text = response.text().await.map_err(|e| e.to_string())?;
    if status != case.status || content_type != "application/problem+json" {
        return Err(format!("got {status} {content_type}: {text}"));
    }
    let p: ubo::wire::Problem = serde_json::from_str(&text).map_err(|e| format!("{e}: {text}"))?;
    let expected = format!("/problems/{}", case.kind);
    if p.kind != expected || p.status != status || p.detail.is_empty() || p.instance.is_none() {
        return Err(format!("expected {expected}, got {text}"));
    }
    if let Some(pointer) = case.pointer
        && !p.errors.iter().any(|e| e.pointer == pointer)
    {
        return Err(format!("expected an error at {pointer}, got {text}"));
    }
    Ok(())
}

on_both_backends!(predict_before_any_observation_is_a_conflict, #[tokio::test]);

async fn predict_before_any_observation_is_a_conflict(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let study = server.create_study(quick_study("empty", 2)).await;
    let path = format!("/v1/studies/{}/predict", study.id);
    let p = problem(
        server.post(&path, &json!({"points": [{"x": 0.5}]})).await,
        409,
    )
    .await;
    assert_eq!(p.kind, "/problems/no-observations");
    server.stop().await;
}

/// A refused import or predict lists every value at fault, not the first only.
#[tokio::test]
async fn every_bad_value_of_a_point_is_listed() {
    let server = TestServer::start().await;
    let study = server
        .create_study(json!({"name": "two", "parameters": [
            {"name": "x", "low": 0, "high": 1}, {"name": "y", "low": 0, "high": 1}]}))
        .await;
    let import = format!("/v1/studies/{}/trials", study.id);
    let body =
        json!({"parameters": {"x": 2.0, "y": -1.0}, "outcome": {"kind": "quality", "value": 1.0}});
    let p = problem(server.post(&import, &body).await, 422).await;
    let pointers: Vec<&str> = p.errors.iter().map(|e| e.pointer.as_str()).collect();
    assert_eq!(pointers, ["/parameters/x", "/parameters/y"], "{p:?}");
    let good =
        json!({"parameters": {"x": 0.2, "y": 0.3}, "outcome": {"kind": "quality", "value": 1.0}});
    let _: Value = ok(server.post(&import, &good).await, 201).await;
    let points = json!({"points": [{"x": 2.0, "y": 0.5}, {"x": 0.5, "y": 0.5}, {"x": 0.5, "y": -1.0}, {"x": 0.5}]});
    let predict = format!("/v1/studies/{}/predict", study.id);
    let p = problem(server.post(&predict, &points).await, 422).await;
    let pointers: Vec<&str> = p.errors.iter().map(|e| e.pointer.as_str()).collect();
    assert_eq!(
        pointers,
        ["/points/0/x", "/points/2/y", "/points/3/y"],
        "{p:?}"
    );
    server.stop().await;
}

on_both_backends!(a_study_asked_for_before_it_exists_is_served_once_created, #[tokio::test]);

/// Asking, or reading the best of, a study id before it exists answers 404, and does not keep
/// the id marked missing: once the study is created, both work.
async fn a_study_asked_for_before_it_exists_is_served_once_created(backend: Backend) {
    let server = TestServer::start_on(backend).await;
    let p = problem(server.post("/v1/studies/1/ask", &json!({})).await, 404).await;
    assert_eq!(p.kind, "/problems/study-not-found");
    let p = problem(server.get("/v1/studies/1/best").await, 404).await;
    assert_eq!(p.kind, "/problems/study-not-found");
    let study = server.create_study(quick_study("late", 2)).await;
    assert_eq!(study.id, 1);
    let asked = server.ask(study.id, json!({})).await;
    assert_eq!(asked.trials.len(), 1);
    ok::<Value>(server.get("/v1/studies/1/best").await, 200).await;
    server.stop().await;
}

/// Metadata of exactly its bound (as compact JSON) is kept whole; one byte more is refused
/// above.
#[tokio::test]
async fn metadata_at_its_bound_is_kept() {
    let server = TestServer::start().await;
    let note = "m".repeat(ubo::app::MAX_METADATA_BYTES - 11);
    let mut body = quick_study("labelled", 2);
    body["metadata"] = json!({ "note": note });
    let study = server.create_study(body).await;
    assert_eq!(
        serde_json::to_vec(&study.metadata).unwrap().len(),
        ubo::app::MAX_METADATA_BYTES
    );
    assert_eq!(study.metadata["note"], json!(note));
    server.stop().await;
}
