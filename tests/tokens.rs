//! API tokens over real HTTP against the real binary: made and revoked with `ubo token`, every
//! `/v1` route refused without a token of its scope (401 or 403, a problem body, nothing
//! changed), and a server on a non-loopback address refusing to start without one.

#[macro_use]
mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::{Backend, Binary};
use serde_json::{Value, json};
use ubo::wire::{Problem, Study};

/// `ubo token ...` on `db`: its standard output.
fn token_cli(db: &str, args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_ubo"))
        .arg("token")
        .args(args)
        .arg("--db")
        .arg(db)
        .output()
        .expect("ubo token");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_owned()
}

/// A request with an optional bearer token: status and problem body.
async fn call(
    server: &Binary,
    method: &str,
    path: &str,
    body: Option<Value>,
    token: Option<&str>,
) -> (u16, Option<Problem>) {
    let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
    let mut request = server
        .client
        .http()
        .request(method, server.client.url(path));
    if let Some(body) = body {
        request = request.json(&body);
    }
    if let Some(token) = token {
        request = request.bearer_auth(token);
    }
    let response = request.send().await.unwrap();
    let status = response.status().as_u16();
    (status, response.json::<Problem>().await.ok())
}

on_both_backends!(every_route_needs_a_token_of_its_scope, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

async fn every_route_needs_a_token_of_its_scope(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    // Without tokens a loopback server is open: a study to work on.
    let s: Study = server
        .post(
            "/v1/studies",
            json!({"name": "guarded", "parameters": [{"name": "x", "low": 0, "high": 1}], "initial_design": 2}),
        )
        .await;
    let asked: Value = server
        .post(&format!("/v1/studies/{}/ask", s.id), json!({}))
        .await;
    let trial = asked["trials"][0]["id"].as_i64().unwrap();
    let read = token_cli(&db, &["create", "--scope", "read", "--name", "viewer"]);
    let write = token_cli(&db, &["create", "--scope", "write", "--name", "robot"]);
    let admin = token_cli(&db, &["create", "--scope", "admin", "--name", "lab"]);
    let revoked = token_cli(&db, &["create", "--scope", "admin", "--name", "old"]);
    assert!(read.starts_with("ubo_") && read.len() == 47, "{read}");
    let list = token_cli(&db, &["list"]);
    assert!(
        list.contains("viewer") && !list.contains(&read[4..]),
        "secrets never listed: {list}"
    );
    let old_id = list
        .lines()
        .find(|l| l.ends_with("old"))
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap();
    token_cli(&db, &["revoke", old_id]);
    tokio::time::sleep(Duration::from_millis(1100)).await; // the gate's one-second memory

    let id = s.id;
    let routes: Vec<(&str, String, Option<Value>, &str)> = vec![
        ("GET", "/v1/studies".into(), None, "read"),
        ("GET", format!("/v1/studies/{id}"), None, "read"),
        ("GET", format!("/v1/studies/{id}/progress"), None, "read"),
        ("GET", format!("/v1/studies/{id}/trials"), None, "read"),
        (
            "GET",
            format!("/v1/studies/{id}/trials/{trial}"),
            None,
            "read",
        ),
        ("GET", format!("/v1/studies/{id}/best"), None, "read"),
        (
            "POST",
            format!("/v1/studies/{id}/predict"),
            Some(json!({"points": [{"x": 0.5}]})),
            "read",
        ),
        (
            "POST",
            format!("/v1/studies/{id}/ask"),
            Some(json!({})),
            "write",
        ),
        (
            "POST",
            format!("/v1/studies/{id}/trials/{trial}/tell"),
            Some(json!({"outcome": {"kind": "abandoned"}})),
            "write",
        ),
        (
            "POST",
            format!("/v1/studies/{id}/trials/{trial}/heartbeat"),
            Some(json!({})),
            "write",
        ),
        (
            "POST",
            format!("/v1/studies/{id}/trials"),
            Some(json!({"parameters": {"x": 0.5}, "outcome": {"kind": "abandoned"}})),
            "write",
        ),
        (
            "POST",
            "/v1/studies".into(),
            Some(json!({"name": "n", "parameters": [{"name": "x", "low": 0, "high": 1}]})),
            "admin",
        ),
        ("DELETE", format!("/v1/studies/{id}"), None, "admin"),
        ("GET", "/v1/tokens".into(), None, "admin"),
        (
            "POST",
            "/v1/tokens".into(),
            Some(json!({"name": "t", "scope": "read"})),
            "admin",
        ),
        ("DELETE", "/v1/tokens/1".into(), None, "admin"),
    ];
    let snapshot = |server: &Binary| {
        let client = server.client.clone().with_token(admin.clone()).unwrap();
        async move {
            let studies: Value = client.get("/v1/studies").await.unwrap();
            let trials: Value = client
                .get(&format!("/v1/studies/{id}/trials"))
                .await
                .unwrap();
            let tokens: Value = client.get("/v1/tokens").await.unwrap();
            format!("{studies}{trials}{tokens}")
        }
    };
    let before = snapshot(&server).await;
    let stranger = "ubo_AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA";
    for (method, path, body, scope) in &routes {
        for (token, status, kind) in [
            (None, 401, "unauthorized"),
            (Some(stranger), 401, "unauthorized"),
            (Some("not-a-token"), 401, "unauthorized"),
            (Some(revoked.as_str()), 401, "unauthorized"),
        ] {
            let (got, problem) = call(&server, method, path, body.clone(), token).await;
            let problem = problem.unwrap_or_else(|| panic!("{method} {path}: no problem body"));
            assert_eq!(
                (got, problem.kind.as_str()),
                (status, format!("/problems/{kind}").as_str()),
                "{method} {path} with {token:?}"
            );
        }
        let smaller: &[&str] = match *scope {
            "read" => &[],
            "write" => &[read.as_str()],
            _ => &[read.as_str(), write.as_str()],
        };
        for token in smaller {
            let (got, problem) = call(&server, method, path, body.clone(), Some(token)).await;
            let problem = problem.unwrap();
            assert_eq!(
                (got, problem.kind.as_str()),
                (403, "/problems/insufficient-scope"),
                "{method} {path}"
            );
            assert!(
                problem.detail.contains(&format!("needs the {scope} scope")),
                "{}",
                problem.detail
            );
        }
    }
    assert_eq!(
        snapshot(&server).await,
        before,
        "no refused call changed anything"
    );
    // A read token lists but cannot tell; the admin token creates and deletes.
    let (status, _) = call(
        &server,
        "GET",
        &format!("/v1/studies/{id}/trials"),
        None,
        Some(&read),
    )
    .await;
    assert_eq!(status, 200);
    let tell = format!("/v1/studies/{id}/trials/{trial}/tell");
    let (status, _) = call(
        &server,
        "POST",
        &tell,
        Some(json!({"outcome": {"kind": "abandoned"}})),
        Some(&read),
    )
    .await;
    assert_eq!(status, 403);
    let (status, _) = call(
        &server,
        "POST",
        &tell,
        Some(json!({"outcome": {"kind": "abandoned"}})),
        Some(&write),
    )
    .await;
    assert_eq!(status, 200);
    let (status, _) = call(
        &server,
        "POST",
        "/v1/studies",
        routes[11].2.clone(),
        Some(&admin),
    )
    .await;
    assert_eq!(status, 201);
    let (status, _) = call(
        &server,
        "DELETE",
        &format!("/v1/studies/{id}"),
        None,
        Some(&admin),
    )
    .await;
    assert_eq!(status, 204);
    // Tokens through the API: made by admin, shown once, revocable.
    let admin_client = server.client.clone().with_token(admin.clone()).unwrap();
    let made = admin_client
        .create_token("dash", ubo::wire::TokenScope::Read)
        .await
        .unwrap();
    assert!(made.secret.starts_with("ubo_"));
    let dash = server
        .client
        .clone()
        .with_token(made.secret.clone())
        .unwrap();
    dash.studies(&Default::default()).await.unwrap();
    admin_client.revoke_token(made.token.id).await.unwrap();
    let e = dash.studies(&Default::default()).await.unwrap_err();
    assert_eq!((e.status(), e.kind()), (Some(401), Some("unauthorized")));
    // Health and metrics stay open.
    for path in ["/healthz", "/metrics"] {
        assert_eq!(
            call(&server, "GET", path, None, None).await.0,
            200,
            "{path}"
        );
    }
    let (_, problem) = call(&server, "GET", "/v1/studies", None, None).await;
    assert!(problem.unwrap().detail.contains("ubo token create"));
}

on_both_backends!(revoking_every_token_does_not_open_the_server, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

/// A loopback server is open only until its first token: revoking the last one (a leaked sole
/// admin token, say) once let every call through again, the revoked token's included.
async fn revoking_every_token_does_not_open_the_server(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let admin = token_cli(&db, &["create", "--scope", "admin", "--name", "sole"]);
    let server = Binary::start(&db, &[]).await;
    assert_eq!(call(&server, "GET", "/v1/studies", None, None).await.0, 401);
    let listed: Value = server
        .client
        .clone()
        .with_token(admin.clone())
        .unwrap()
        .get("/v1/tokens")
        .await
        .unwrap();
    let id = listed[0]["id"].as_i64().unwrap();
    let (status, _) = call(
        &server,
        "DELETE",
        &format!("/v1/tokens/{id}"),
        None,
        Some(&admin),
    )
    .await;
    assert_eq!(status, 200);
    // Past the gate's one-second memory of whether tokens exist.
    tokio::time::sleep(Duration::from_millis(1_300)).await;
    for token in [None, Some(admin.as_str())] {
        let (status, problem) = call(&server, "GET", "/v1/studies", None, token).await;
        assert_eq!(status, 401, "{token:?}: {problem:?}");
        let (status, _) = call(
            &server,
            "POST",
            "/v1/tokens",
            Some(json!({"name": "mine", "scope": "admin"})),
            token,
        )
        .await;
        assert_eq!(status, 401, "{token:?} made a token");
    }
    // The way back in is the command line, on the database.
    let fresh = token_cli(&db, &["create", "--scope", "read", "--name", "new"]);
    assert_eq!(
        call(&server, "GET", "/v1/studies", None, Some(&fresh))
            .await
            .0,
        200
    );
}

on_both_backends!(a_server_on_an_open_address_needs_a_token_to_start, #[tokio::test(flavor = "multi_thread", worker_threads = 2)]);

async fn a_server_on_an_open_address_needs_a_token_to_start(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let refused = Command::new(env!("CARGO_BIN_EXE_ubo"))
        .args(["serve", "--addr", "0.0.0.0:0"])
        .arg("--db")
        .arg(&db)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(message.contains("without API tokens"), "{message}");
    // With --dangerously-allow-anyone, or once a token exists, it starts.
    for args in [vec!["--dangerously-allow-anyone"], vec![]] {
        if args.is_empty() {
            token_cli(&db, &["create", "--scope", "admin"]);
        }
        let port = std::net::TcpListener::bind("0.0.0.0:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut child = Command::new(env!("CARGO_BIN_EXE_ubo"))
            .args(["serve", "--addr", &format!("0.0.0.0:{port}")])
            .arg("--db")
            .arg(&db)
            .args(&args)
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let client = ubo_client::Client::new(format!("http://127.0.0.1:{port}")).unwrap();
        let up = client.wait_healthy(Duration::from_secs(10)).await;
        let _ = child.kill();
        let _ = child.wait();
        up.unwrap_or_else(|e| panic!("{args:?}: {e}"));
    }
}
