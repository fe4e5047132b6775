//! A small blocking client of the ubo HTTP API, on the server's public wire types only.

use std::time::Duration;

use anyhow::{Context, Result};
use serde::Serialize;
use serde::de::DeserializeOwned;
use ubo::wire::{Problem, Progress};

/// A failed API call: the status and, when the server sent one, its RFC 9457 problem.
#[derive(Debug, thiserror::Error)]
#[error("{method} {path}: {status}: {detail}")]
pub struct ApiError {
    pub method: &'static str,
    pub path: String,
    pub status: u16,
    /// The problem's detail and field errors, or the raw body.
    pub detail: String,
    pub problem: Option<Problem>,
}

impl ApiError {
    /// The problem type's short name (the last segment of its `type` URI), if any.
    pub fn kind(&self) -> Option<&str> {
        self.problem
            .as_ref()
            .map(|p| p.kind.rsplit('/').next().unwrap_or(&p.kind))
    }
}

/// A blocking client of one server.
pub struct Client {
    http: reqwest::blocking::Client,
    base: String,
}

impl Client {
    /// A client of the server at `base` (scheme, host and port).
    pub fn new(base: &str) -> Result<Self> {
        let http = reqwest::blocking::Client::builder()
            // a model-based ask with MCMC can take a while on a loaded server
            .timeout(Duration::from_secs(600))
            .build()?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_owned(),
        })
    }

    /// The base URL.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// GET `path`, decoded.
    pub fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T> {
        let r = self.http.get(format!("{}{path}", self.base)).send();
        decode("GET", path, r)
    }

    /// POST `body` to `path`, decoded.
    pub fn post<B: Serialize, T: DeserializeOwned>(&self, path: &str, body: &B) -> Result<T> {
        let r = self
            .http
            .post(format!("{}{path}", self.base))
            .json(body)
            .send();
        decode("POST", path, r)
    }

    /// The study's progress counts.
    pub fn progress(&self, study: i64) -> Result<Progress> {
        self.get(&format!("/v1/studies/{study}/progress"))
    }

    /// Waits until `/healthz` answers, for at most `timeout`.
    pub fn wait_healthy(&self, timeout: Duration) -> Result<()> {
        let start = std::time::Instant::now();
        loop {
            match self.get::<serde_json::Value>("/healthz") {
                Ok(_) => return Ok(()),
                Err(e) if start.elapsed() > timeout => {
                    return Err(e.context(format!("server at {} never became healthy", self.base)));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(25)),
            }
        }
    }
}

/// The body of a successful response, or an [`ApiError`] with the problem's detail.
fn decode<T: DeserializeOwned>(
    method: &'static str,
    path: &str,
    r: reqwest::Result<reqwest::blocking::Response>,
) -> Result<T> {
    let r = r.with_context(|| format!("{method} {path}"))?;
    let status = r.status();
    let text = r
        .text()
        .with_context(|| format!("{method} {path}: reading the body"))?;
    if !status.is_success() {
        let problem = serde_json::from_str::<Problem>(&text).ok();
        let detail = match &problem {
            Some(p) => {
                let mut msg = p.detail.clone();
                for e in &p.errors {
                    msg.push_str(&format!("\n  {}: {}", e.pointer, e.detail));
                }
                msg
            }
            None => text,
        };
        return Err(ApiError {
            method,
            path: path.to_owned(),
            status: status.as_u16(),
            detail,
            problem,
        }
        .into());
    }
    serde_json::from_str(&text).with_context(|| format!("{method} {path}: bad body {text}"))
}
