//! The simulator's blocking view of the ubo API: the typed async `ubo-client` on a small
//! runtime of its own, so that the simulator's worker threads can call the server one request
//! at a time and simulate in between.

use std::future::Future;
use std::time::Duration;

use anyhow::{Context, Result};
pub use ubo_client::Error as ApiError;

/// A blocking client of one server.
pub struct Client {
    runtime: tokio::runtime::Runtime,
    api: ubo_client::Client,
}

impl Client {
    /// A client of the server at `base` (scheme, host and port).
    pub fn new(base: &str) -> Result<Self> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("starting the client's runtime")?;
        Ok(Self {
            runtime,
            api: ubo_client::Client::new(base)?,
        })
    }

    /// The typed async client; its calls run to completion with [`Client::block`].
    pub fn api(&self) -> &ubo_client::Client {
        &self.api
    }

    /// Runs one call of [`Client::api`] to completion.
    pub fn block<T>(
        &self,
        call: impl Future<Output = ubo_client::Result<T>>,
    ) -> Result<T, ApiError> {
        self.runtime.block_on(call)
    }

    /// Waits until `/healthz` answers, for at most `timeout`.
    pub fn wait_healthy(&self, timeout: Duration) -> Result<()> {
        self.block(self.api.wait_healthy(timeout))
            .with_context(|| format!("server at {} never became healthy", self.api.base()))
    }
}
