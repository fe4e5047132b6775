//! A typed async client of the ubo REST API, on its wire types ([`wire`], re-exported).
//!
//! ```no_run
//! # async fn demo() -> Result<(), ubo_client::Error> {
//! use ubo_client::{Client, wire};
//! let client = Client::new("http://127.0.0.1:8080")?;
//! let study = client
//!     .create_study(&wire::StudyCreate::new(
//!         "grasp",
//!         vec![wire::ParameterSpec { name: "dx".into(), low: -40.0, high: 40.0 }],
//!     ))
//!     .await?;
//! let asked = client.ask(study.id, &wire::AskRequest::default()).await?;
//! let trial = &asked.trials[0];
//! client
//!     .tell(study.id, trial.id, wire::Outcome::Quality { value: 0.42 })
//!     .await?;
//! # Ok(())
//! # }
//! ```
//!
//! Every failed call is an [`Error`]; a server's RFC 9457 problem body is decoded into
//! [`Error::Problem`]. Calls that are safe to repeat are repeated when they get no answer or a
//! 503 or another transient failure, tells of a measurement longest (see [`RetryPolicy`]).

mod retry;

use std::time::Duration;

pub use retry::{MAX_RETRY_AFTER, PATIENT_RETRIES, RetryPolicy};
use retry::{RETRIED_STATUSES, Repeat, repeated_after, retry_after};
use serde::Serialize;
use serde::de::DeserializeOwned;
pub use ubo_wire as wire;
use wire::{
    AskRequest, AskResponse, Best, CreatedToken, Health, Id, ImportRequest, Outcome, Page,
    PageQuery, PredictRequest, PredictResponse, Problem, Progress, Study, StudyCreate, TellRequest,
    Token, TokenCreate, TokenScope, Trial, TrialQuery,
};

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The server answered with a problem body.
    #[error("{method} {path}: {status}: {}", describe(.problem))]
    Problem {
        method: &'static str,
        path: String,
        status: u16,
        problem: Box<Problem>,
    },
    /// The server answered with an error status and a body that is not a problem.
    #[error("{method} {path}: {status}: {body}")]
    Status {
        method: &'static str,
        path: String,
        status: u16,
        body: String,
    },
    /// A successful answer whose body is not what the API promises.
    #[error("{method} {path}: unexpected body ({error}): {body}")]
    Decode {
        method: &'static str,
        path: String,
        error: String,
        body: String,
    },
    /// The request did not get an answer (connection refused, timeout, ...), after
    /// `attempts` tries.
    #[error("{method} {path}: {source} ({attempts} attempt(s))")]
    Transport {
        method: &'static str,
        path: String,
        attempts: u32,
        #[source]
        source: reqwest::Error,
    },
}

fn describe(p: &Problem) -> String {
    let mut s = format!("{} ({})", p.detail, p.kind);
    for e in &p.errors {
        s.push_str(&format!("; {}: {}", e.pointer, e.detail));
    }
    s
}

impl Error {
    /// The problem body, when the server sent one.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            Error::Problem { problem, .. } => Some(problem),
            _ => None,
        }
    }

    /// The problem type's short name (the last segment of its `type` URI), e.g.
    /// `budget-exhausted`.
    pub fn kind(&self) -> Option<&str> {
        self.problem()
            .map(|p| p.kind.rsplit('/').next().unwrap_or(&p.kind))
    }

    /// Whether a heartbeat's failure says the trial has no lease left to extend (404: no such
    /// trial or study; 409: told, abandoned or expired): heartbeating it again cannot help.
    pub fn lease_gone(&self) -> bool {
        matches!(self.status(), Some(404 | 409))
    }

    /// The HTTP status, when the server answered.
    pub fn status(&self) -> Option<u16> {
        match self {
            Error::Problem { status, .. } | Error::Status { status, .. } => Some(*status),
            _ => None,
        }
    }
}

/// The result of a call.
pub type Result<T> = std::result::Result<T, Error>;

/// A client of one server. Cheap to clone (connections are pooled and shared).
#[derive(Clone)]
pub struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
    timeout: Duration,
    retry: RetryPolicy,
}

/// Shows whether a token is set, never the token.
impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("base", &self.base)
            .field("token", &self.token.as_ref().map(|_| "<hidden>"))
            .field("timeout", &self.timeout)
            .field("retry", &self.retry)
            .finish_non_exhaustive()
    }
}

/// The environment variable a client's API token comes from when none is given.
pub const TOKEN_ENV: &str = "UBO_TOKEN";

/// How long a call may take by default: a model-based ask with MCMC hyperparameters can take
/// a while on a loaded server.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(600);

/// How long an idle connection stays in the pool: below the server's header-read timeout (10 s
/// by default), after which the server closes idle connections, so that a request is not sent
/// on a connection the server is closing.
pub const POOL_IDLE_TIMEOUT: Duration = Duration::from_secs(5);

impl Client {
    /// A client of the server at `base` (scheme, host and port, e.g. `http://127.0.0.1:8080`).
    pub fn new(base: impl Into<String>) -> Result<Self> {
        Self::with_timeout(base, DEFAULT_TIMEOUT)
    }

    /// As [`Client::new`], with a timeout for every call.
    pub fn with_timeout(base: impl Into<String>, timeout: Duration) -> Result<Self> {
        Self::build(base.into(), None, timeout)
    }

    /// As [`Client::new`], with the API token of the `UBO_TOKEN` environment variable when it
    /// is set.
    pub fn from_env(base: impl Into<String>) -> Result<Self> {
        let client = Self::new(base)?;
        match std::env::var(TOKEN_ENV) {
            Ok(token) if !token.trim().is_empty() => client.with_token(token.trim()),
            _ => Ok(client),
        }
    }

    /// This client sending `token` as `Authorization: Bearer` on every call.
    pub fn with_token(self, token: impl Into<String>) -> Result<Self> {
        Ok(Self::build(self.base, Some(token.into()), self.timeout)?.with_retries(self.retry))
    }

    /// This client repeating safe calls by `policy` (the default is [`RetryPolicy::default`];
    /// [`RetryPolicy::NEVER`] sends every call once).
    pub fn with_retries(mut self, policy: RetryPolicy) -> Self {
        self.retry = policy;
        self
    }

    fn build(base: String, token: Option<String>, timeout: Duration) -> Result<Self> {
        let transport = |source| Error::Transport {
            method: "-",
            path: base.clone(),
            attempts: 1,
            source,
        };
        let mut headers = reqwest::header::HeaderMap::new();
        if let Some(token) = &token {
            let mut value = reqwest::header::HeaderValue::from_str(&format!("Bearer {token}"))
                .map_err(|e| Error::Decode {
                    method: "-",
                    path: String::new(),
                    error: format!("the token is not a header value: {e}"),
                    body: String::new(),
                })?;
            value.set_sensitive(true);
            headers.insert(reqwest::header::AUTHORIZATION, value);
        }
        let http = reqwest::Client::builder()
            .timeout(timeout)
            .pool_idle_timeout(POOL_IDLE_TIMEOUT)
            .default_headers(headers)
            .build()
            .map_err(transport)?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_owned(),
            token,
            timeout,
            retry: RetryPolicy::default(),
        })
    }

    /// Whether the client sends a token.
    pub fn has_token(&self) -> bool {
        self.token.is_some()
    }

    /// The base URL.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// The full URL of an API path.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// The underlying HTTP client, for requests this client has no method for.
    pub fn http(&self) -> &reqwest::Client {
        &self.http
    }

    /// `GET /healthz`.
    pub async fn health(&self) -> Result<Health> {
        self.get("/healthz").await
    }

    /// Waits until `/healthz` answers, for at most `timeout` (polling every 25 ms, each poll
    /// sent once).
    pub async fn wait_healthy(&self, timeout: Duration) -> Result<()> {
        let start = std::time::Instant::now();
        loop {
            match self.get_as::<Health>("/healthz", Repeat::Once).await {
                Ok(_) => return Ok(()),
                Err(e) if start.elapsed() > timeout => return Err(e),
                Err(_) => tokio::time::sleep(Duration::from_millis(25)).await,
            }
        }
    }

    /// `GET /metrics`: the Prometheus text.
    pub async fn metrics(&self) -> Result<String> {
        let path = "/metrics";
        let response = self
            .send("GET", path, self.http.get(self.url(path)), Repeat::Safe)
            .await?;
        let (status, body) = read("GET", path, response).await?;
        if status >= 400 {
            return Err(error("GET", path, status, body));
        }
        Ok(body)
    }

    /// Creates a study.
    pub async fn create_study(&self, request: &StudyCreate) -> Result<Study> {
        self.post("/v1/studies", request).await
    }

    /// One page of studies.
    pub async fn studies(&self, page: &PageQuery) -> Result<Page<Study>> {
        self.get(&format!("/v1/studies{}", query(page)?)).await
    }

    pub async fn study(&self, study: Id) -> Result<Study> {
        self.get(&format!("/v1/studies/{study}")).await
    }

    pub async fn progress(&self, study: Id) -> Result<Progress> {
        self.get(&format!("/v1/studies/{study}/progress")).await
    }

    /// Deletes a study and its trials.
    pub async fn delete_study(&self, study: Id) -> Result<()> {
        let path = format!("/v1/studies/{study}");
        let response = self
            .send(
                "DELETE",
                &path,
                self.http.delete(self.url(&path)),
                Repeat::Once,
            )
            .await?;
        let (status, body) = read("DELETE", &path, response).await?;
        if status >= 400 {
            return Err(error("DELETE", &path, status, body));
        }
        Ok(())
    }

    /// Asks for trials (with a `client_id`, retrying is safe: the client's unfinished trials
    /// come back).
    pub async fn ask(&self, study: Id, request: &AskRequest) -> Result<AskResponse> {
        Ok(self.ask_timed(study, request).await?.0)
    }

    /// As [`Client::ask`], with the engine's time from the `Server-Timing` header.
    pub async fn ask_timed(
        &self,
        study: Id,
        request: &AskRequest,
    ) -> Result<(AskResponse, Option<Duration>)> {
        let path = format!("/v1/studies/{study}/ask");
        let repeat = match request.client_id {
            Some(_) => Repeat::Safe,
            None => Repeat::Once,
        };
        let response = self
            .send(
                "POST",
                &path,
                self.http.post(self.url(&path)).json(request),
                repeat,
            )
            .await?;
        let engine = server_timing(&response);
        Ok((decode("POST", &path, response).await?, engine))
    }

    /// Tells a trial's outcome: a measurement patiently (it must not be lost), an abandon as
    /// other retry-safe calls are (nothing is lost if it fails: the lease runs out).
    pub async fn tell(&self, study: Id, trial: Id, outcome: Outcome) -> Result<Trial> {
        let path = format!("/v1/studies/{study}/trials/{trial}/tell");
        let repeat = match outcome {
            Outcome::Abandoned {} => Repeat::Safe,
            _ => Repeat::Patient,
        };
        self.post_as(&path, &TellRequest { outcome }, repeat).await
    }

    /// Extends a pending trial's lease (see the study's `lease_seconds`).
    pub async fn heartbeat(&self, study: Id, trial: Id) -> Result<Trial> {
        let path = format!("/v1/studies/{study}/trials/{trial}/heartbeat");
        self.post_as(&path, &serde_json::json!({}), Repeat::Safe)
            .await
    }

    /// Heartbeats a trial every `every` until the returned guard is dropped (a task on the
    /// current tokio runtime; failed heartbeats are retried at the next tick), or until the
    /// server answers that the trial has no lease to extend (404, or 409: told, or expired),
    /// which [`KeepAlive::ended`] then says.
    pub fn keep_alive(&self, study: Id, trial: Id, every: Duration) -> KeepAlive {
        let client = self.clone();
        KeepAlive(tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            tick.tick().await;
            loop {
                tick.tick().await;
                if let Err(e) = client.heartbeat(study, trial).await
                    && e.lease_gone()
                {
                    return;
                }
            }
        }))
    }

    /// Makes an API token (admin scope).
    pub async fn create_token(&self, name: &str, scope: TokenScope) -> Result<CreatedToken> {
        let request = TokenCreate {
            name: name.to_owned(),
            scope,
        };
        self.post("/v1/tokens", &request).await
    }

    /// Lists the tokens (admin scope).
    pub async fn tokens(&self) -> Result<Vec<Token>> {
        self.get("/v1/tokens").await
    }

    /// Revokes a token (admin scope).
    pub async fn revoke_token(&self, token: Id) -> Result<Token> {
        let path = format!("/v1/tokens/{token}");
        let response = self
            .send(
                "DELETE",
                &path,
                self.http.delete(self.url(&path)),
                Repeat::Safe,
            )
            .await?;
        decode("DELETE", &path, response).await
    }

    /// Adds a finished trial without ask.
    pub async fn import(&self, study: Id, request: &ImportRequest) -> Result<Trial> {
        self.post(&format!("/v1/studies/{study}/trials"), request)
            .await
    }

    /// One page of a study's trials.
    pub async fn trials(&self, study: Id, filter: &TrialQuery) -> Result<Page<Trial>> {
        self.get(&format!("/v1/studies/{study}/trials{}", query(filter)?))
            .await
    }

    pub async fn trial(&self, study: Id, trial: Id) -> Result<Trial> {
        self.get(&format!("/v1/studies/{study}/trials/{trial}"))
            .await
    }

    /// Both incumbents.
    pub async fn best(&self, study: Id) -> Result<Best> {
        self.get(&format!("/v1/studies/{study}/best")).await
    }

    /// The model at given points.
    pub async fn predict(&self, study: Id, request: &PredictRequest) -> Result<PredictResponse> {
        self.post_as(
            &format!("/v1/studies/{study}/predict"),
            request,
            Repeat::Safe,
        )
        .await
    }

    /// `GET path`, decoded (repeated by the retry policy).
    pub async fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T> {
        self.get_as(path, Repeat::Safe).await
    }

    async fn get_as<T: DeserializeOwned>(&self, path: &str, repeat: Repeat) -> Result<T> {
        let response = self
            .send("GET", path, self.http.get(self.url(path)), repeat)
            .await?;
        decode("GET", path, response).await
    }

    /// `POST body` to `path`, decoded (sent once: a POST is not known to be safe to repeat).
    pub async fn post<B: Serialize, T: DeserializeOwned>(&self, path: &str, body: &B) -> Result<T> {
        self.post_as(path, body, Repeat::Once).await
    }

    async fn post_as<B: Serialize, T: DeserializeOwned>(
        &self,
        path: &str,
        body: &B,
        repeat: Repeat,
    ) -> Result<T> {
        let response = self
            .send(
                "POST",
                path,
                self.http.post(self.url(path)).json(body),
                repeat,
            )
            .await?;
        decode("POST", path, response).await
    }

    /// Sends `request`; a call that is safe to repeat is sent again by the retry policy when it
    /// got no answer or one of the retried statuses (the last try's answer or error is the
    /// result).
    async fn send(
        &self,
        method: &'static str,
        path: &str,
        request: reqwest::RequestBuilder,
        repeat: Repeat,
    ) -> Result<reqwest::Response> {
        let tries = self.retry.tries(repeat);
        let mut request = Some(request);
        let mut attempt = 1;
        loop {
            // Every try but the last sends a copy (a JSON body always copies).
            let copy = (attempt < tries)
                .then(|| request.as_ref().and_then(|r| r.try_clone()))
                .flatten();
            let last = copy.is_none();
            let this_try = match copy {
                Some(copy) => copy,
                None => request.take().expect("the last try has the request"),
            };
            let retry_after = match this_try.send().await {
                Ok(response) if !last && RETRIED_STATUSES.contains(&response.status().as_u16()) => {
                    retry_after(&response)
                }
                Ok(response) => return Ok(response),
                Err(e) if !last && repeated_after(&e, repeat) => None,
                Err(source) => {
                    return Err(Error::Transport {
                        method,
                        path: path.to_owned(),
                        attempts: attempt,
                        source,
                    });
                }
            };
            tokio::time::sleep(self.retry.pause(
                attempt,
                retry_after,
                rand::random_range(0.5..1.0),
            ))
            .await;
            attempt += 1;
        }
    }
}

/// Heartbeats a trial while it lives (see [`Client::keep_alive`]); dropping it stops them.
#[derive(Debug)]
pub struct KeepAlive(tokio::task::JoinHandle<()>);

impl KeepAlive {
    /// Whether the heartbeats stopped because the trial has no lease left to extend.
    pub fn ended(&self) -> bool {
        self.0.is_finished()
    }
}

impl Drop for KeepAlive {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// `?key=value&...` of a query struct (empty when it has no set field).
fn query<Q: Serialize>(q: &Q) -> Result<String> {
    let value = serde_json::to_value(q).map_err(|e| Error::Decode {
        method: "-",
        path: String::new(),
        error: e.to_string(),
        body: String::new(),
    })?;
    let pairs: Vec<String> = value
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(_, v)| !v.is_null())
        .map(|(k, v)| match v {
            serde_json::Value::String(s) => format!("{k}={s}"),
            other => format!("{k}={other}"),
        })
        .collect();
    Ok(if pairs.is_empty() {
        String::new()
    } else {
        format!("?{}", pairs.join("&"))
    })
}

/// The engine's time from a `Server-Timing: engine;dur=<ms>` header.
fn server_timing(response: &reqwest::Response) -> Option<Duration> {
    let value = response.headers().get("server-timing")?.to_str().ok()?;
    let ms: f64 = value.split("dur=").nth(1)?.parse().ok()?;
    Some(Duration::from_secs_f64(ms / 1e3))
}

async fn read(
    method: &'static str,
    path: &str,
    response: reqwest::Response,
) -> Result<(u16, String)> {
    let status = response.status().as_u16();
    let body = response.text().await.map_err(|source| Error::Transport {
        method,
        path: path.to_owned(),
        attempts: 1,
        source,
    })?;
    Ok((status, body))
}

fn error(method: &'static str, path: &str, status: u16, body: String) -> Error {
    match serde_json::from_str::<Problem>(&body) {
        Ok(problem) => Error::Problem {
            method,
            path: path.to_owned(),
            status,
            problem: Box::new(problem),
        },
        Err(_) => Error::Status {
            method,
            path: path.to_owned(),
            status,
            body,
        },
    }
}

/// The body of a successful response, or the error it carries.
async fn decode<T: DeserializeOwned>(
    method: &'static str,
    path: &str,
    response: reqwest::Response,
) -> Result<T> {
    let (status, body) = read(method, path, response).await?;
    if status >= 400 {
        return Err(error(method, path, status, body));
    }
    serde_json::from_str(&body).map_err(|e| Error::Decode {
        method,
        path: path.to_owned(),
        error: e.to_string(),
        body,
    })
}
