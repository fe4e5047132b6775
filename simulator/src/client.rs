//! The simulator's blocking view of the ubo API: the typed async `ubo-client` on a small
//! runtime of its own, so that the simulator's worker threads can call the server one request
//! at a time and simulate in between.

use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
pub use ubo_client::Error as ApiError;

/// A blocking client of one server.
pub struct Client {
    runtime: tokio::runtime::Runtime,
    api: ubo_client::Client,
}

impl Client {
    /// A client of the server at `base` (scheme, host and port), with the API token of the
    /// `UBO_TOKEN` environment variable when it is set.
    pub fn new(base: &str) -> Result<Self> {
        Ok(Self {
            runtime: runtime()?,
            // Every call that is safe to repeat, as patient as a measurement's tell (about half
            // a minute): a run outlives a server's restart instead of dying on the ask after it.
            api: ubo_client::Client::from_env(base)?.with_retries(ubo_client::RetryPolicy {
                retries: ubo_client::PATIENT_RETRIES,
                ..ubo_client::RetryPolicy::default()
            }),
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

    /// Runs `work` (a simulated grasp, or a real robot's) while another thread heartbeats the
    /// trial every `every`, so that the trial keeps its lease however long the work takes; the
    /// heartbeats stop once the server says there is no lease to extend (404, 409).
    pub fn heartbeating<T>(
        &self,
        study: i64,
        trial: i64,
        every: Duration,
        work: impl FnOnce() -> T,
    ) -> T {
        let done = AtomicBool::new(false);
        std::thread::scope(|scope| {
            scope.spawn(|| {
                // Most work ends long before the first heartbeat is due: no runtime until then.
                let mut runtime = None;
                let mut due = Instant::now() + every;
                while !done.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20).min(every));
                    if Instant::now() < due {
                        continue;
                    }
                    due += every;
                    if runtime.is_none() {
                        runtime = self::runtime().ok();
                    }
                    if let Some(rt) = &runtime
                        && let Err(e) = rt.block_on(self.api.heartbeat(study, trial))
                        && e.lease_gone()
                    {
                        return;
                    }
                }
            });
            let out = work();
            done.store(true, Ordering::Relaxed);
            out
        })
    }

    /// Waits until `/healthz` answers, for at most `timeout`.
    pub fn wait_healthy(&self, timeout: Duration) -> Result<()> {
        self.block(self.api.wait_healthy(timeout))
            .with_context(|| format!("server at {} never became healthy", self.api.base()))
    }
}

/// A runtime for one thread's calls.
fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting a client runtime")
}
