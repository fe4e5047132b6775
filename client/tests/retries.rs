//! The client's retry policy against a stand-in server that answers 503 a set number of times:
//! safe calls are repeated, the others sent once, and an address nobody listens on is tried
//! the policy's number of times.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;
use ubo_client::{Client, Error, RetryPolicy, wire};

/// Quick pauses, so that the tests take milliseconds.
const FAST: RetryPolicy = RetryPolicy {
    retries: 3,
    backoff: Duration::from_millis(1),
    max_backoff: Duration::from_millis(4),
};

/// A server that answers the first `unavailable` requests with a 503 (`Retry-After: 0`) and
/// the rest with `200 {"ok": true}`, one request per connection. Returns its base URL and the
/// count of requests it read.
async fn stand_in(unavailable: u32) -> (String, Arc<AtomicU32>) {
    failing_with("503 Service Unavailable", unavailable).await
}

/// As [`stand_in`], the first `failures` answers with `status` (a status line's code and text).
async fn failing_with(status: &'static str, failures: u32) -> (String, Arc<AtomicU32>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let count = Arc::new(AtomicU32::new(0));
    let seen = count.clone();
    tokio::spawn(async move {
        loop {
            let (mut socket, _) = listener.accept().await.unwrap();
            let seen = seen.clone();
            tokio::spawn(async move {
                let mut request = Vec::new();
                let mut buf = [0u8; 4096];
                // The headers, then the body's Content-Length bytes.
                loop {
                    let n = socket.read(&mut buf).await.unwrap();
                    if n == 0 {
                        return;
                    }
                    request.extend_from_slice(&buf[..n]);
                    let text = String::from_utf8_lossy(&request).to_lowercase();
                    if let Some(end) = text.find("\r\n\r\n") {
                        let length = text
                            .lines()
                            .find_map(|l| l.strip_prefix("content-length:"))
                            .map_or(0, |v| v.trim().parse::<usize>().unwrap());
                        if request.len() >= end + 4 + length {
                            break;
                        }
                    }
                }
                let n = seen.fetch_add(1, Ordering::SeqCst);
                let (status, extra, body) = if n < failures {
                    (status, "Retry-After: 0\r\n", "{}")
                } else {
                    ("200 OK", "", r#"{"ok": true}"#)
                };
                let response = format!(
                    "HTTP/1.1 {status}\r\n{extra}Content-Type: application/json\r\n\
                     Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
                    body.len()
                );
                socket.write_all(response.as_bytes()).await.unwrap();
            });
        }
    });
    (base, count)
}

fn client(base: &str) -> Client {
    Client::new(base).unwrap().with_retries(FAST)
}

#[tokio::test]
async fn a_read_is_repeated_through_503s_until_it_succeeds() {
    let (base, count) = stand_in(2).await;
    let value: serde_json::Value = client(&base).get("/v1/anything").await.unwrap();
    assert_eq!(value["ok"], true);
    assert_eq!(count.load(Ordering::SeqCst), 3);
}

#[tokio::test]
async fn a_read_is_repeated_through_transient_server_failures() {
    for status in [
        "408 Request Timeout",
        "500 Internal Server Error",
        "502 Bad Gateway",
        "504 Gateway Timeout",
    ] {
        let (base, count) = failing_with(status, 2).await;
        let value: serde_json::Value = client(&base).get("/v1/anything").await.unwrap();
        assert_eq!(value["ok"], true, "{status}");
        assert_eq!(count.load(Ordering::SeqCst), 3, "{status}");
    }
    let (base, count) = failing_with("404 Not Found", 2).await;
    assert!(
        client(&base)
            .get::<serde_json::Value>("/v1/x")
            .await
            .is_err()
    );
    assert_eq!(count.load(Ordering::SeqCst), 1, "a 404 is an answer");
}

#[tokio::test]
async fn a_safe_call_gives_up_after_the_policys_tries_with_the_last_answer() {
    let (base, count) = stand_in(u32::MAX).await;
    let error = client(&base)
        .get::<serde_json::Value>("/v1/x")
        .await
        .unwrap_err();
    assert_eq!(error.status(), Some(503));
    assert_eq!(count.load(Ordering::SeqCst), 1 + FAST.retries);
}

/// Each call against a server that is always unavailable, and how many times it was sent.
#[tokio::test]
async fn only_calls_that_are_safe_to_repeat_are_repeated() {
    let outcome = wire::Outcome::Quality { value: 0.5 };
    let point = || wire::Assignment::from([("x".to_owned(), 0.5)]);
    let tries = 1 + FAST.retries;
    let mut checked = 0;
    macro_rules! sent {
        ($name:expr, $expected:expr, |$c:ident| $call:expr) => {{
            let (base, count) = stand_in(u32::MAX).await;
            let $c = client(&base);
            assert!($call.await.is_err(), "{}", $name);
            assert_eq!(count.load(Ordering::SeqCst), $expected, "{}", $name);
            checked += 1;
        }};
    }
    let with_id = wire::AskRequest {
        client_id: Some("arm-1".into()),
        ..Default::default()
    };
    sent!("ask with a client id", tries, |c| c.ask(1, &with_id));
    sent!("ask without", 1, |c| c.ask(1, &wire::AskRequest::default()));
    let patient = 1 + ubo_client::PATIENT_RETRIES;
    sent!("tell", patient, |c| c.tell(1, 2, outcome.clone()));
    sent!("abandon", tries, |c| c.tell(
        1,
        2,
        wire::Outcome::Abandoned {}
    ));
    sent!("heartbeat", tries, |c| c.heartbeat(1, 2));
    let predict = wire::PredictRequest {
        points: vec![point()],
    };
    sent!("predict", tries, |c| c.predict(1, &predict));
    sent!("best", tries, |c| c.best(1));
    sent!("revoke a token", tries, |c| c.revoke_token(3));
    let create = wire::StudyCreate::new(
        "s",
        vec![wire::ParameterSpec {
            name: "x".into(),
            low: 0.0,
            high: 1.0,
        }],
    );
    sent!("create a study", 1, |c| c.create_study(&create));
    let import = wire::ImportRequest {
        parameters: point(),
        outcome: outcome.clone(),
    };
    sent!("import", 1, |c| c.import(1, &import));
    sent!("delete a study", 1, |c| c.delete_study(1));
    sent!("create a token", 1, |c| c
        .create_token("t", wire::TokenScope::Write));
    assert_eq!(checked, 12);
}

/// Heartbeats go on through server trouble and stop once the trial has no lease to extend.
#[tokio::test]
async fn heartbeats_stop_when_the_trial_has_no_lease() {
    let every = Duration::from_millis(5);
    let (base, count) = failing_with("409 Conflict", u32::MAX).await;
    let beats = client(&base).keep_alive(1, 2, every);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(beats.ended());
    assert_eq!(
        count.load(Ordering::SeqCst),
        1,
        "one heartbeat, answered 409"
    );
    let (base, count) = stand_in(u32::MAX).await;
    let beats = client(&base).keep_alive(1, 2, every);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(!beats.ended(), "503s are no reason to stop");
    assert!(count.load(Ordering::SeqCst) > 1 + FAST.retries);
}

#[tokio::test]
async fn no_answer_is_retried_then_reported_with_the_attempts() {
    // An address nobody listens on: bound, then released.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    drop(listener);
    let error = client(&base)
        .get::<serde_json::Value>("/v1/x")
        .await
        .unwrap_err();
    match error {
        Error::Transport { attempts, .. } => assert_eq!(attempts, 1 + FAST.retries),
        other => panic!("expected a transport error, got {other}"),
    }
    let once = client(&base)
        .with_retries(RetryPolicy::NEVER)
        .get::<serde_json::Value>("/v1/x")
        .await
        .unwrap_err();
    assert!(
        matches!(once, Error::Transport { attempts: 1, .. }),
        "{once}"
    );
}
