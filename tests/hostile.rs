//! Requests a hostile or careless client sends, against the real binary: none kills, hangs or
//! poisons the server. Each gets a 4xx problem body, changes nothing stored, and leaves the
//! server answering `/healthz`.

#[macro_use]
mod common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use common::{Backend, Binary};
use serde_json::{Value, json};
use ubo::study::space::MAX_NAME;
use ubo::study::text::{MAX_CLIENT_ID, MAX_TEXT};
use ubo::wire::{Problem, Study};
use ubo_client::Client;

/// A raw request's status and problem body (if any), with extra headers.
async fn send(
    server: &Binary,
    method: &str,
    path: &str,
    body: Option<&str>,
    headers: &[(&str, &str)],
) -> (u16, Option<Problem>) {
    let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
    let mut request = server
        .client
        .http()
        .request(method, server.client.url(path));
    if let Some(body) = body {
        request = request
            .header("content-type", "application/json")
            .body(body.to_owned());
    }
    for (k, v) in headers {
        request = request.header(*k, *v);
    }
    let response = request.send().await.expect("an answer");
    let status = response.status().as_u16();
    let problem = response
        .text()
        .await
        .ok()
        .and_then(|t| serde_json::from_str::<Problem>(&t).ok());
    (status, problem)
}

/// The refusal a request must get: its status, problem type and, for a 422, a pointer.
async fn refused(
    server: &Binary,
    path: &str,
    body: &str,
    status: u16,
    kind: &str,
    pointer: Option<&str>,
) -> Problem {
    let (got, problem) = send(server, "POST", path, Some(body), &[]).await;
    let problem = problem.unwrap_or_else(|| panic!("no problem body for {body:.200}"));
    assert_eq!(got, status, "{body:.200}: {problem:?}");
    assert_eq!(problem.kind, format!("/problems/{kind}"), "{body:.200}");
    if let Some(pointer) = pointer {
        assert!(
            problem.errors.iter().any(|e| e.pointer == pointer),
            "{body:.200}: no error at {pointer}: {:?}",
            problem.errors
        );
    }
    problem
}

/// Everything stored, as the API shows it.
async fn snapshot(server: &Binary) -> String {
    let studies: Value = server.get("/v1/studies?limit=1000").await;
    let mut all = studies.to_string();
    for s in studies["items"].as_array().unwrap() {
        let trials: Value = server
            .get(&format!("/v1/studies/{}/trials?limit=1000", s["id"]))
            .await;
        all.push_str(&trials.to_string());
    }
    all
}

async fn alive(server: &Binary) {
    let health = server.client.health().await.expect("/healthz answers");
    assert_eq!(health.status, "ok");
}

fn study(extra: Value) -> String {
    let mut s = json!({"name": "s", "parameters": [{"name": "x", "low": 0, "high": 1}]});
    for (k, v) in extra.as_object().unwrap() {
        s[k] = v.clone();
    }
    s.to_string()
}

/// A server on a fresh database of `backend` holding one study of [`study`]`(extra)`; the
/// directory (a SQLite database's) must outlive the server.
async fn serving_one_study(backend: Backend, extra: Value) -> (tempfile::TempDir, Binary, Study) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let created: Study = server
        .post("/v1/studies", serde_json::from_str(&study(extra)).unwrap())
        .await;
    (dir, server, created)
}

on_both_backends!(unbounded_settings_names_and_bodies_are_refused_and_change_nothing, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// Cases 1 to 3 and 6: settings, bounds, names and bodies beyond what the server takes.
async fn unbounded_settings_names_and_bodies_are_refused_and_change_nothing(backend: Backend) {
    let (_dir, server, kept) = serving_one_study(backend, json!({"initial_design": 2})).await;
    let before = snapshot(&server).await;
    let s = "/v1/studies";
    let cases: Vec<(Value, &str)> = vec![
        (
            json!({"initial_design": 4_294_967_295u64}),
            "/initial_design",
        ),
        (json!({"initial_design": 1_000_001}), "/initial_design"),
        (
            json!({"hyperparameters": {"mode": "mcmc", "burn_in": 4_000_000_000u64}}),
            "/hyperparameters/burn_in",
        ),
        (
            json!({"hyperparameters": {"mode": "mcmc", "particles": 4_000_000_000u64}}),
            "/hyperparameters/particles",
        ),
        (
            json!({"hyperparameters": {"mode": "mcmc", "particles": 0}}),
            "/hyperparameters/particles",
        ),
        (
            json!({"hyperparameters": {"mode": "mcmc", "sweeps": 4_000_000_000u64}}),
            "/hyperparameters/sweeps",
        ),
        (json!({"budget": 4_000_000_000u64}), "/budget"),
        (json!({"input_noise": 2.0}), "/input_noise"),
        (json!({"sigma_point_k": 1e9}), "/sigma_point_k"),
        (json!({"observation_noise": 1e200}), "/observation_noise"),
        (
            json!({"collision_penalty": {"lambda": 1e9}}),
            "/collision_penalty/lambda",
        ),
        (json!({"min_separation": 1e9}), "/min_separation"),
        (json!({"prior_mean_depth": 1e300}), "/prior_mean_depth"),
        (
            json!({"stagnation_jump": 4_000_000_000u64}),
            "/stagnation_jump",
        ),
        (
            json!({"parameters": [{"name": "x", "low": -1e308, "high": 1e308}]}),
            "/parameters/0",
        ),
        (
            json!({"parameters": [{"name": "x", "low": 1e10, "high": 1e10 + 1e-3}]}),
            "/parameters/0",
        ),
        (
            json!({"parameters": [{"name": "a\u{0}b", "low": 0, "high": 1}]}),
            "/parameters/0/name",
        ),
        (
            json!({"parameters": [{"name": "x".repeat(100_000), "low": 0, "high": 1}]}),
            "/parameters/0/name",
        ),
        (json!({"name": "s\u{0}"}), "/name"),
    ];
    for (extra, pointer) in cases {
        refused(
            &server,
            s,
            &study(extra),
            422,
            "invalid-request",
            Some(pointer),
        )
        .await;
        alive(&server).await;
    }
    let ask = format!("/v1/studies/{}/ask", kept.id);
    // A JSON array is not a request body, however its items line up with the fields.
    refused(
        &server,
        &ask,
        r#"[1, "c"]"#,
        422,
        "invalid-request",
        Some(""),
    )
    .await;
    refused(&server, &ask, r#""ask""#, 422, "invalid-request", Some("")).await;
    refused(
        &server,
        &ask,
        r#"{"count": 0}"#,
        422,
        "invalid-request",
        Some("/count"),
    )
    .await;
    refused(
        &server,
        &ask,
        r#"{"client_id": "a\u0000"}"#,
        422,
        "invalid-request",
        Some("/client_id"),
    )
    .await;
    // Text bounds count characters; one past the client id's bound is refused.
    // Four-byte characters (CJK Extension B) in an order no compression shortens.
    let widest = |n: usize| -> String {
        (0..n)
            .map(|i| char::from_u32(0x2_0000 + (i as u32 * 7919) % 40_000).unwrap())
            .collect()
    };
    let too_long = json!({"client_id": widest(MAX_CLIENT_ID + 1)}).to_string();
    refused(
        &server,
        &ask,
        &too_long,
        422,
        "invalid-request",
        Some("/client_id"),
    )
    .await;
    let (status, problem) = send(&server, "GET", "/v1/studies?limit=0", None, &[]).await;
    assert_eq!(
        (status, problem.unwrap().kind.as_str()),
        (422, "/problems/invalid-request")
    );
    assert_eq!(
        snapshot(&server).await,
        before,
        "a refused request changed nothing"
    );
    // The bounds themselves are accepted.
    let edge = study(json!({
        "initial_design": 1000, "budget": 1000, "seed": u64::MAX,
        "hyperparameters": {"mode": "mcmc", "particles": 64, "burn_in": 2000, "sweeps": 100},
        "parameters": [{"name": "x".repeat(128), "low": -1e300, "high": 1e300}]
    }));
    let (status, _) = send(&server, "POST", s, Some(&edge), &[]).await;
    assert_eq!(status, 201);
    // At the bound in four-byte characters, the most bytes a bounded text takes, every backend
    // stores it (a 1000-character client id once overflowed PostgreSQL's index entry: a 500).
    let widest_name = json!({"name": widest(MAX_TEXT), "parameters": [{"name": widest(MAX_NAME), "low": 0, "high": 1}]});
    let (status, problem) = send(&server, "POST", s, Some(&widest_name.to_string()), &[]).await;
    assert_eq!(status, 201, "{problem:?}");
    let at_bound = json!({"client_id": widest(MAX_CLIENT_ID)}).to_string();
    let (status, problem) = send(&server, "POST", &ask, Some(&at_bound), &[]).await;
    assert_eq!(status, 200, "{problem:?}");
    alive(&server).await;
}

/// A study stored before the bounds existed, with settings beyond them (written straight into
/// the database, as an older server would have): engine calls on it are refused with a 409
/// that says why; its trials stay readable and tellable; the server lives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_study_beyond_the_bounds_is_refused_not_run() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("ubo.db");
    {
        let server = Binary::start(&db, &[]).await;
        let _: Study = server
            .post(
                "/v1/studies",
                serde_json::from_str(&study(json!({"initial_design": 2}))).unwrap(),
            )
            .await;
        server.kill();
    }
    let pool = sqlx::SqlitePool::connect(&format!("sqlite:{}", db.display()))
        .await
        .unwrap();
    for (field, value) in [
        ("initial_design", "4294967295"),
        ("hyperparameters.burn_in", "4000000000"),
    ] {
        sqlx::query(
            "INSERT INTO studies (name, parameters, settings)
             SELECT 'old ' || ?, parameters, json_set(settings, '$.' || ?, json(?)) FROM studies WHERE id = 1",
        )
        .bind(field)
        .bind(field)
        .bind(value)
        .execute(&pool)
        .await
        .unwrap();
    }
    pool.close().await;
    let server = Binary::start(&db, &[]).await;
    for id in [2, 3] {
        refused(
            &server,
            &format!("/v1/studies/{id}/ask"),
            "{}",
            409,
            "settings-out-of-bounds",
            None,
        )
        .await;
        let (status, problem) =
            send(&server, "GET", &format!("/v1/studies/{id}/best"), None, &[]).await;
        assert_eq!(
            status, 200,
            "no observation: best needs no engine {problem:?}"
        );
        let import = r#"{"parameters": {"x": 0.5}, "outcome": {"kind": "quality", "value": 1.0}}"#;
        let (status, _) = send(
            &server,
            "POST",
            &format!("/v1/studies/{id}/trials"),
            Some(import),
            &[],
        )
        .await;
        assert_eq!(status, 201, "a told observation is never lost");
        let (status, problem) =
            send(&server, "GET", &format!("/v1/studies/{id}/best"), None, &[]).await;
        assert_eq!(status, 409, "{problem:?}");
        let problem = problem.unwrap();
        assert_eq!(problem.kind, "/problems/settings-out-of-bounds");
        assert!(problem.detail.contains("from 0 to"), "{}", problem.detail);
        alive(&server).await;
    }
}

on_both_backends!(qualities_the_model_cannot_represent_are_refused, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// Case 4: qualities whose squares overflow are refused with the usable range; nothing stored
/// moves, and the model stays finite.
async fn qualities_the_model_cannot_represent_are_refused(backend: Backend) {
    let (_dir, server, s) = serving_one_study(backend, json!({"initial_design": 3})).await;
    let asked: Value = server
        .post(&format!("/v1/studies/{}/ask", s.id), json!({"count": 3}))
        .await;
    let before = snapshot(&server).await;
    for (i, value) in ["1e200", "2e200", "-3e101"].iter().enumerate() {
        let trial = &asked["trials"][i]["id"];
        let body = format!(r#"{{"outcome": {{"kind": "quality", "value": {value}}}}}"#);
        let problem = refused(
            &server,
            &format!("/v1/studies/{}/trials/{trial}/tell", s.id),
            &body,
            422,
            "invalid-request",
            Some("/outcome/value"),
        )
        .await;
        assert!(
            problem.detail.contains("1e100"),
            "the usable range: {}",
            problem.detail
        );
    }
    let import = r#"{"parameters": {"x": 0.5}, "outcome": {"kind": "quality", "value": 1e200}}"#;
    refused(
        &server,
        &format!("/v1/studies/{}/trials", s.id),
        import,
        422,
        "invalid-request",
        Some("/outcome/value"),
    )
    .await;
    assert_eq!(snapshot(&server).await, before);
    // At the bound the model is finite.
    for (i, value) in [1e100, -1e100, 5e99].iter().enumerate() {
        let trial = asked["trials"][i]["id"].as_i64().unwrap();
        let _: Value = server
            .post(
                &format!("/v1/studies/{}/trials/{trial}/tell", s.id),
                json!({"outcome": {"kind": "quality", "value": value}}),
            )
            .await;
    }
    let predicted: Value = server
        .post(
            &format!("/v1/studies/{}/predict", s.id),
            json!({"points": [{"x": 0.3}]}),
        )
        .await;
    let p = &predicted["predictions"][0];
    for key in ["mean", "std", "ei", "uei"] {
        assert!(p[key].as_f64().is_some_and(f64::is_finite), "{key}: {p}");
    }
    let best: Value = server.get(&format!("/v1/studies/{}/best", s.id)).await;
    assert!(
        best["unscented"]["value"]
            .as_f64()
            .is_some_and(f64::is_finite),
        "{best}"
    );
    alive(&server).await;
}

on_both_backends!(problem_bodies_keep_their_type_at_any_size, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// Case 5: a 422 whose list of errors would be huge keeps its type; the list is cut with a
/// count.
async fn problem_bodies_keep_their_type_at_any_size(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let long = "d".repeat(100_000);
    let body = json!({"name": "d", "parameters": [
        {"name": long, "low": 0, "high": 1}, {"name": long, "low": 0, "high": 1}]});
    refused(
        &server,
        "/v1/studies",
        &body.to_string(),
        422,
        "invalid-request",
        Some("/parameters/0/name"),
    )
    .await;
    let s: Study = server
        .post(
            "/v1/studies",
            serde_json::from_str(&study(json!({}))).unwrap(),
        )
        .await;
    let mut parameters: serde_json::Map<String, Value> =
        (0..60_000).map(|i| (format!("p{i}"), json!(0.5))).collect();
    parameters.insert("x".into(), json!(0.5));
    let import = json!({"parameters": parameters, "outcome": {"kind": "abandoned"}});
    let problem = refused(
        &server,
        &format!("/v1/studies/{}/trials", s.id),
        &import.to_string(),
        422,
        "invalid-request",
        None,
    )
    .await;
    assert_eq!(problem.errors.len(), 51, "50 errors and a count");
    assert!(
        problem.errors[50].detail.contains("59950 more"),
        "{:?}",
        problem.errors[50]
    );
    alive(&server).await;
}

/// A TCP connection that sends the start of a request and then nothing.
fn half_sent(port: u16) -> TcpStream {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .write_all(b"POST /v1/studies HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Ty")
        .unwrap();
    stream
}

on_both_backends!(slow_clients_foreign_hosts_and_other_origins_are_refused, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// Case 7: half-sent requests are cut off after the header timeout (and do not hold the
/// connection slots), a foreign Host is refused on a loopback server, and a cross-origin call
/// is refused unless its origin is named.
async fn slow_clients_foreign_hosts_and_other_origins_are_refused(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let mut server = Binary::start(
        &db,
        &[
            "--header-timeout",
            "1",
            "--max-connections",
            "3",
            "--allowed-host",
            "lab-pc",
            "--cors-origin",
            "http://dash.example:3000",
        ],
    )
    .await;
    let port: u16 = server
        .client
        .base()
        .rsplit(':')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // Three half-sent requests take every connection slot, until the header timeout ends them.
    let mut slow: Vec<TcpStream> = (0..3).map(|_| half_sent(port)).collect();
    let start = Instant::now();
    alive(&server).await;
    let waited = start.elapsed();
    assert!(waited < Duration::from_secs(5), "served after {waited:?}");
    for stream in &mut slow {
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut buf = Vec::new();
        let _ = stream.read_to_end(&mut buf);
        let text = String::from_utf8_lossy(&buf);
        assert!(
            text.is_empty() || text.starts_with("HTTP/1.1 408"),
            "{text}"
        );
    }
    assert!(start.elapsed() < Duration::from_secs(5));
    // The server closes a connection idle for its header timeout (1 s here, below the client's
    // pool idle timeout), so the pooled connection of the health check may be closing just as
    // the next call is sent on it. A fresh client starts with an empty pool.
    server.client = Client::new(server.client.base()).unwrap();

    let s: Study = server
        .post(
            "/v1/studies",
            serde_json::from_str(&study(json!({}))).unwrap(),
        )
        .await;
    let before = snapshot(&server).await;
    let path = format!("/v1/studies/{}", s.id);
    for host in ["evil.example", "evil.example:80", "127.0.0.1.evil.example"] {
        let (status, problem) = send(&server, "GET", "/v1/studies", None, &[("host", host)]).await;
        assert_eq!(
            (status, problem.unwrap().kind.as_str()),
            (403, "/problems/host-not-allowed"),
            "{host}"
        );
    }
    let (status, _) = send(
        &server,
        "GET",
        "/v1/studies",
        None,
        &[("host", "lab-pc:8080")],
    )
    .await;
    assert_eq!(status, 200, "an allowed host");
    for origin in ["http://evil.example", "null"] {
        let (status, problem) = send(&server, "DELETE", &path, None, &[("origin", origin)]).await;
        assert_eq!(
            (status, problem.unwrap().kind.as_str()),
            (403, "/problems/origin-not-allowed"),
            "{origin}"
        );
    }
    assert_eq!(snapshot(&server).await, before, "nothing deleted");
    // The named origin gets a preflight answer and CORS headers.
    let dash = "http://dash.example:3000";
    let preflight = server
        .client
        .http()
        .request(reqwest::Method::OPTIONS, server.client.url(&path))
        .header("origin", dash)
        .header("access-control-request-method", "DELETE")
        .send()
        .await
        .unwrap();
    assert_eq!(preflight.status().as_u16(), 204);
    assert_eq!(preflight.headers()["access-control-allow-origin"], dash);
    let (status, _) = send(&server, "GET", &path, None, &[("origin", dash)]).await;
    assert_eq!(status, 200);
    alive(&server).await;
}

on_both_backends!(long_engine_calls_stop_at_their_limit_and_at_sigterm, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// A 2-D study whose first model fit (64 chains, a burn-in of 2,000 sweeps each, on 40
/// imported observations) takes far longer than a second.
async fn heavy_study(server: &Binary) -> Study {
    let heavy = json!({
        "name": "heavy", "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
        "initial_design": 0,
        "hyperparameters": {"mode": "mcmc", "particles": 64, "burn_in": 2000, "sweeps": 100}
    });
    let s: Study = server.post("/v1/studies", heavy).await;
    import_observations(server, s.id).await;
    s
}

/// Imports 40 observations of a smooth function of (a, b) into a study.
async fn import_observations(server: &Binary, study: i64) {
    for i in 0..40 {
        let (a, b) = ((i as f64 * 0.37) % 1.0, (i as f64 * 0.61) % 1.0);
        let import = json!({"parameters": {"a": a, "b": b}, "outcome": {"kind": "quality", "value": (6.0 * a).sin() + b}});
        let _: Value = server
            .post(&format!("/v1/studies/{study}/trials"), import)
            .await;
    }
}

/// The chain sweeps a 503 engine-timeout's detail says the stored fit still owes.
fn sweeps_owed(detail: &str) -> usize {
    let (before, _) = detail
        .split_once(" chain sweeps still to run")
        .expect(detail);
    before.rsplit('(').next().unwrap().parse().expect(detail)
}

/// Case 2 at run time: an engine call past the server's limit stops and answers 503 (no trial
/// stored, the server free; the fit's sweeps kept, so that the next ask owes fewer); and
/// SIGTERM stops the server within 5 s while an engine call runs.
async fn long_engine_calls_stop_at_their_limit_and_at_sigterm(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &["--engine-timeout", "1"]).await;
    let s = heavy_study(&server).await;
    let before = snapshot(&server).await;
    let ask = format!("/v1/studies/{}/ask", s.id);
    let stopped_ask = || refused(&server, &ask, "{}", 503, "engine-timeout", None);
    let start = Instant::now();
    let problem = stopped_ask().await;
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "stopped after {:?}",
        start.elapsed()
    );
    assert!(
        problem.detail.contains("no trial was stored"),
        "{}",
        problem.detail
    );
    assert_eq!(snapshot(&server).await, before);
    // The stopped fit's sweeps were kept: asking again continues it rather than starting over.
    let again = stopped_ask().await;
    let (first, second) = (sweeps_owed(&problem.detail), sweeps_owed(&again.detail));
    assert!(
        second < first && first < 64 * 2000,
        "sweeps owed: {first}, then {second}"
    );
    // A burn-in of several times one call's work finishes over repeated asks (restarting it
    // each time, none would).
    let moderate = json!({
        "name": "moderate", "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
        "initial_design": 0,
        "hyperparameters": {"mode": "mcmc", "particles": 64, "burn_in": (5 * (64 * 2000 - first) / 64).min(2000), "sweeps": 1}
    });
    let m: Study = server.post("/v1/studies", moderate).await;
    import_observations(&server, m.id).await;
    let ask_moderate = format!("/v1/studies/{}/ask", m.id);
    let mut tries = 1;
    while server
        .client
        .http()
        .post(server.client.url(&ask_moderate))
        .json(&json!({}))
        .send()
        .await
        .unwrap()
        .status()
        == 503
    {
        tries += 1;
        assert!(tries <= 60, "the burn-in did not finish in 60 tries");
    }
    eprintln!("the moderate burn-in finished on try {tries}");
    let url = server.client.url(&format!("/v1/studies/{}", m.id));
    let deleted = server.client.http().delete(url).send().await.unwrap();
    assert_eq!(deleted.status(), 204);
    assert_eq!(snapshot(&server).await, before);
    alive(&server).await;
    server.kill();

    // The same study on a server with a long limit: SIGTERM while the engine runs.
    let mut server = Binary::start(&db, &["--engine-timeout", "600"]).await;
    let client = server.client.clone();
    let id = s.id;
    let ask = tokio::spawn(async move { client.ask(id, &ubo::wire::AskRequest::default()).await });
    tokio::time::sleep(Duration::from_millis(500)).await;
    let start = Instant::now();
    let status = std::process::Command::new("kill")
        .args(["-TERM", &server.pid().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    loop {
        if server.try_wait().unwrap().is_some() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "still running 5 s after SIGTERM"
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let answered = ask.await.unwrap();
    assert!(
        answered.is_err(),
        "the interrupted ask did not succeed: {answered:?}"
    );
    // Nothing was lost: the study and its 40 observations are there after a restart.
    let again = Binary::start(&db, &[]).await;
    assert_eq!(snapshot(&again).await, before);
}

on_both_backends!(engine_calls_stop_within_the_request_timeout, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// An engine call stops by its request's own limit too (`--request-timeout` here shorter than
/// `--engine-timeout`, as for a request that waited behind the study's other calls): two asks
/// sent together on a heavy study both answer 503 engine-timeout in time, the first keeping
/// its fit's progress, the second, whose time ran out while it waited for the first, without
/// running; a request cut off by the request timeout's own answer would keep nothing.
async fn engine_calls_stop_within_the_request_timeout(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &["--engine-timeout", "600", "--request-timeout", "5"]).await;
    let s = heavy_study(&server).await;
    let before = snapshot(&server).await;
    let url = server.client.url(&format!("/v1/studies/{}/ask", s.id));
    let mut together = tokio::task::JoinSet::new();
    for _ in 0..2 {
        let (http, url) = (server.client.http().clone(), url.clone());
        together.spawn(async move {
            let start = Instant::now();
            let response = http.post(url).json(&json!({})).send().await.unwrap();
            let status = response.status().as_u16();
            let problem: Problem = serde_json::from_str(&response.text().await.unwrap()).unwrap();
            (status, problem, start.elapsed())
        });
    }
    let mut answers = together.join_all().await;
    answers.sort_by_key(|(_, _, elapsed)| *elapsed);
    for (status, problem, elapsed) in &answers {
        assert_eq!(
            (*status, problem.kind.as_str()),
            (503, "/problems/engine-timeout"),
            "after {elapsed:?}: {}",
            problem.detail
        );
        assert!(
            problem.detail.contains("--request-timeout"),
            "{}",
            problem.detail
        );
    }
    // The first to run kept its sweeps; the second got the study's engine after its own time.
    let first = sweeps_owed(&answers[0].1.detail);
    assert!(first < 64 * 2000, "sweeps owed: {first}");
    assert!(
        answers[1].1.detail.contains("did not run"),
        "{}",
        answers[1].1.detail
    );
    assert_eq!(snapshot(&server).await, before);
    // The kept sweeps are built on: the next ask owes fewer.
    let (status, again) = send(
        &server,
        "POST",
        &format!("/v1/studies/{}/ask", s.id),
        Some("{}"),
        &[],
    )
    .await;
    let again = again.expect("a problem body");
    assert_eq!(status, 503, "{}", again.detail);
    assert!(
        sweeps_owed(&again.detail) < first,
        "{} then {}",
        first,
        again.detail
    );
    alive(&server).await;
}

on_both_backends!(imports_arriving_together_stop_at_the_trial_cap, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// A study holds at most 1000 trials: imports sent together to a nearly full study store
/// exactly the trials that fit, and the others get 409 `study-full`.
async fn imports_arriving_together_stop_at_the_trial_cap(backend: Backend) {
    let (_dir, server, s) = serving_one_study(backend, json!({})).await;
    let path = format!("/v1/studies/{}/trials", s.id);
    let import = |i: usize| json!({"parameters": {"x": (i as f64 * 0.618_034) % 1.0}, "outcome": {"kind": "quality", "value": 0.5}});
    for i in 0..990 {
        let _: Value = server.post(&path, import(i)).await;
    }
    let mut together = tokio::task::JoinSet::new();
    for i in 990..1020 {
        let client = server.client.clone();
        let (url, body) = (client.url(&path), import(i));
        together.spawn(async move {
            let response = client.http().post(url).json(&body).send().await.unwrap();
            let status = response.status().as_u16();
            let problem = serde_json::from_str::<Problem>(&response.text().await.unwrap()).ok();
            (status, problem.map(|p| p.kind))
        });
    }
    let answers = together.join_all().await;
    let stored = answers.iter().filter(|(status, _)| *status == 201).count();
    let full = answers
        .iter()
        .filter(|(status, kind)| *status == 409 && kind.as_deref() == Some("/problems/study-full"))
        .count();
    assert_eq!((stored, full), (10, 20), "{answers:?}");
    let study: Study = server.get(&format!("/v1/studies/{}", s.id)).await;
    assert_eq!(study.progress.total, 1000);
}
