//! A ubo server on a loopback port with a fresh SQLite file, and a small client for it.
#![allow(dead_code)]

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};
use tokio::net::TcpListener;
use ubo::http::ServerConfig;
use ubo::wire::{AskResponse, Id, Problem, Study, Trial};

pub struct TestServer {
    pub base: String,
    pub client: reqwest::Client,
    pub dir: tempfile::TempDir,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

impl TestServer {
    /// Starts the server in-process on an ephemeral port.
    pub async fn start() -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let config = ServerConfig::new(dir.path().join("ubo.db"));
        let task = tokio::spawn(ubo::http::serve(listener, config, async {
            let _ = stopped.await;
        }));
        let server = Self {
            base,
            client: reqwest::Client::new(),
            dir,
            stop: Some(stop),
            task: Some(task),
        };
        server.wait_healthy().await;
        server
    }

    pub async fn wait_healthy(&self) {
        for _ in 0..200 {
            if let Ok(r) = self.client.get(self.url("/healthz")).send().await
                && r.status().is_success()
            {
                return;
            }
            tokio::time::sleep(std::time::Duration::from_millis(25)).await;
        }
        panic!("server at {} never became healthy", self.base);
    }

    /// Stops the server gracefully and waits for it.
    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            task.await.unwrap().unwrap();
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.expect("GET")
    }

    pub async fn post(&self, path: &str, body: &impl Serialize) -> reqwest::Response {
        self.client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .expect("POST")
    }

    pub async fn create_study(&self, body: Value) -> Study {
        ok(self.post("/v1/studies", &body).await, 201).await
    }

    pub async fn ask(&self, study: Id, body: Value) -> AskResponse {
        ok(
            self.post(&format!("/v1/studies/{study}/ask"), &body).await,
            200,
        )
        .await
    }

    pub async fn tell(&self, study: Id, trial: Id, outcome: Value) -> Trial {
        let path = format!("/v1/studies/{study}/trials/{trial}/tell");
        ok(self.post(&path, &json!({ "outcome": outcome })).await, 200).await
    }

    pub async fn study(&self, study: Id) -> Study {
        ok(self.get(&format!("/v1/studies/{study}")).await, 200).await
    }
}

/// The body of a response that must have `status`.
pub async fn ok<T: DeserializeOwned>(response: reqwest::Response, status: u16) -> T {
    let got = response.status().as_u16();
    let text = response.text().await.expect("body");
    assert_eq!(got, status, "unexpected status; body: {text}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad body {text}: {e}"))
}

/// The problem body of a response that must fail with `status`.
pub async fn problem(response: reqwest::Response, status: u16) -> Problem {
    let got = response.status().as_u16();
    let content_type = response
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    let text = response.text().await.expect("body");
    assert_eq!(got, status, "unexpected status; body: {text}");
    assert_eq!(content_type, "application/problem+json", "body: {text}");
    let problem: Problem = serde_json::from_str(&text).expect("a problem body");
    assert_eq!(problem.status, status);
    assert!(
        !problem.detail.is_empty() && problem.kind.starts_with("/problems/"),
        "{text}"
    );
    problem
}

/// A 1-D study on [0, 1] with fast fixed hyperparameters.
pub fn quick_study(name: &str, initial_design: u32) -> Value {
    json!({
        "name": name,
        "parameters": [{"name": "x", "low": 0.0, "high": 1.0}],
        "initial_design": initial_design,
        "hyperparameters": {"mode": "fixed", "length_scales": [0.1], "signal_variance": 1.0},
        "seed": 11
    })
}

/// The 1-D RKHS benchmark function (algorithm.md): a narrow peak near 0.89, a broad one near 0.08.
pub fn rkhs(x: f64) -> f64 {
    const C: [f64; 14] = [
        0.8, 0.85, 0.9, 0.95, 0.92, 0.74, 0.91, 0.89, 0.79, 0.88, 0.86, 0.96, 0.99, 0.82,
    ];
    const A: [f64; 14] = [
        3.0, 4.0, 2.0, 1.0, -1.0, 2.0, 2.0, 3.0, 3.0, 2.0, -1.0, -2.0, 4.0, -3.0,
    ];
    const E: [f64; 5] = [0.1, 0.15, 0.08, 0.3, 0.4];
    const B: [f64; 5] = [4.0, -1.0, 2.0, -2.0, 1.0];
    let narrow: f64 = C
        .iter()
        .zip(A)
        .map(|(c, a)| a * (-(x - c).powi(2) / (2.0 * 0.01f64.powi(2))).exp())
        .sum();
    let broad: f64 = E
        .iter()
        .zip(B)
        .map(|(e, b)| b * (-(x - e).powi(2) / (2.0 * 0.1f64.powi(2))).exp())
        .sum();
    narrow + broad
}
