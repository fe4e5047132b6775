//! A ubo server on a loopback port with a fresh database (a SQLite file, or a database on the
//! tests' own PostgreSQL server), reached through `ubo-client`.
#![allow(dead_code, unused_macros)]

pub mod postgres;

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};
use tokio::net::TcpListener;
use ubo::http::ServerConfig;
use ubo::wire::{AskResponse, Id, Problem, Study, Trial};
use ubo_client::Client;

/// The storage backend a test runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// Whether the backend can run here; when not, says so on stderr (the test then passes
    /// without running, unless `UBO_TEST_REQUIRE_PG=1`).
    pub fn available(self) -> bool {
        match self {
            Backend::Sqlite => true,
            Backend::Postgres => match postgres::cluster() {
                Ok(_) => true,
                Err(why) => {
                    assert!(
                        std::env::var("UBO_TEST_REQUIRE_PG").as_deref() != Ok("1"),
                        "UBO_TEST_REQUIRE_PG=1 but {why}"
                    );
                    eprintln!("skipping the PostgreSQL variant: {why}");
                    false
                }
            },
        }
    }

    /// A new empty database, as `--db` takes it: a file in `dir`, or a PostgreSQL URL.
    pub async fn fresh_db(self, dir: &std::path::Path) -> String {
        match self {
            Backend::Sqlite => dir
                .join("ubo.db")
                .to_str()
                .expect("a UTF-8 path")
                .to_owned(),
            Backend::Postgres => {
                let cluster = postgres::cluster().expect("PostgreSQL (check available() first)");
                postgres::fresh_database(cluster).await
            }
        }
    }
}

/// Runs the test function `$name(backend: Backend)` on both backends, as the tests
/// `$name::sqlite` and `$name::postgres`, each with the given test attribute.
macro_rules! on_both_backends {
    ($name:ident) => {
        on_both_backends!($name, #[tokio::test]);
    };
    ($name:ident, #[$attr:meta]) => {
        mod $name {
            #[$attr]
            async fn sqlite() {
                super::$name($crate::common::Backend::Sqlite).await
            }
            #[$attr]
            async fn postgres() {
                if $crate::common::Backend::Postgres.available() {
                    super::$name($crate::common::Backend::Postgres).await
                }
            }
        }
    };
}

pub struct TestServer {
    pub base: String,
    /// The typed client; `client.http()` for raw requests.
    pub client: Client,
    pub dir: tempfile::TempDir,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

impl TestServer {
    /// Starts the server in-process on an ephemeral port, on a fresh SQLite file.
    pub async fn start() -> Self {
        Self::start_on(Backend::Sqlite).await
    }

    /// Starts the server in-process on an ephemeral port, on a fresh database of `backend`.
    pub async fn start_on(backend: Backend) -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = backend.fresh_db(dir.path()).await;
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let config = ServerConfig::new(db.as_str());
        let task = tokio::spawn(ubo::http::serve(listener, config, async {
            let _ = stopped.await;
        }));
        let client = Client::new(base.clone()).expect("a client");
        client
            .wait_healthy(std::time::Duration::from_secs(5))
            .await
            .unwrap_or_else(|e| panic!("server at {base} never became healthy: {e}"));
        Self {
            base,
            client,
            dir,
            stop: Some(stop),
            task: Some(task),
        }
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
        self.client.url(path)
    }

    /// A raw GET, for checking statuses and bodies as they are.
    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client
            .http()
            .get(self.url(path))
            .send()
            .await
            .expect("GET")
    }

    /// A raw POST of a JSON body.
    pub async fn post(&self, path: &str, body: &impl Serialize) -> reqwest::Response {
        self.client
            .http()
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .expect("POST")
    }

    pub async fn create_study(&self, body: Value) -> Study {
        self.client
            .post("/v1/studies", &body)
            .await
            .unwrap_or_else(|e| panic!("create study: {e}"))
    }

    pub async fn ask(&self, study: Id, body: Value) -> AskResponse {
        self.client
            .post(&format!("/v1/studies/{study}/ask"), &body)
            .await
            .unwrap_or_else(|e| panic!("ask: {e}"))
    }

    pub async fn tell(&self, study: Id, trial: Id, outcome: Value) -> Trial {
        let path = format!("/v1/studies/{study}/trials/{trial}/tell");
        self.client
            .post(&path, &json!({ "outcome": outcome }))
            .await
            .unwrap_or_else(|e| panic!("tell: {e}"))
    }

    pub async fn study(&self, study: Id) -> Study {
        self.client
            .study(study)
            .await
            .unwrap_or_else(|e| panic!("study: {e}"))
    }
}

/// The real `ubo` binary serving a database on a free loopback port.
pub struct Binary {
    child: std::process::Child,
    pub client: Client,
}

impl Binary {
    /// Starts `ubo serve` on `db` (a SQLite path or a PostgreSQL URL) with `args` added, and
    /// waits until it answers.
    pub async fn start(db: impl AsRef<std::ffi::OsStr>, args: &[&str]) -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_ubo"))
            .args(["serve", "--addr", &format!("127.0.0.1:{port}")])
            .arg("--db")
            .arg(db)
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("start ubo");
        let client = Client::new(format!("http://127.0.0.1:{port}")).unwrap();
        let binary = Self { child, client };
        binary
            .client
            .wait_healthy(std::time::Duration::from_secs(10))
            .await
            .unwrap_or_else(|e| panic!("ubo did not come up on port {port}: {e}"));
        binary
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn try_wait(&mut self) -> std::io::Result<Option<std::process::ExitStatus>> {
        self.child.try_wait()
    }

    /// POST `body` to `path`; the call must succeed.
    pub async fn post<T: DeserializeOwned>(&self, path: &str, body: Value) -> T {
        self.client
            .post(path, &body)
            .await
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// GET `path`; the call must succeed.
    pub async fn get<T: DeserializeOwned>(&self, path: &str) -> T {
        self.client
            .get(path)
            .await
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// SIGKILL: no shutdown, no checkpoint.
    pub fn kill(mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().unwrap();
    }
}

impl Drop for Binary {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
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

/// The separation rule with the default min_separation (0.5) and input noise (0.03): two unit
/// points closer than 1 on this scale are one point to the engine.
pub fn scaled_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p - q) / (0.5 * 0.03)).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// No trial from index `from` on is closer than the separation rule to any earlier trial.
pub fn assert_separated(trials: &[Trial], from: usize) {
    for (i, t) in trials.iter().enumerate().skip(from) {
        for earlier in &trials[..i] {
            let d = scaled_distance(&t.unit, &earlier.unit);
            assert!(
                d >= 1.0,
                "trial {} within {d:.3} separations of trial {}",
                t.id,
                earlier.id
            );
        }
    }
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
