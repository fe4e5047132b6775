//! A ubo server started in-process on an ephemeral loopback port, through the library's public
//! [`ubo::http::serve`]: what `grasp-sim experiment` and `grasp-sim demo` talk to when no
//! `--server` is given. Clients still reach it over real HTTP.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};

use crate::client::Client;

/// A running in-process server; stopped (gracefully) on [`LocalServer::stop`] or drop.
pub struct LocalServer {
    base: String,
    runtime: Option<tokio::runtime::Runtime>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<()>>>,
}

impl LocalServer {
    /// Serves the SQLite database at `db` (created if missing) on 127.0.0.1 and an ephemeral
    /// port. The server has its own runtime, so blocking clients may run on any other thread.
    pub fn start(db: &Path) -> Result<Self> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("ubo-server")
            .enable_all()
            .build()
            .context("starting the server runtime")?;
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
            .context("binding a loopback port")?;
        let base = format!("http://{}", listener.local_addr()?);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let config = ubo::http::ServerConfig::new(db);
        let task = runtime.spawn(ubo::http::serve(listener, config, async {
            let _ = stopped.await;
        }));
        let server = Self {
            base,
            runtime: Some(runtime),
            stop: Some(stop),
            task: Some(task),
        };
        Client::new(&server.base)?.wait_healthy(Duration::from_secs(30))?;
        Ok(server)
    }

    /// The server's base URL, e.g. `http://127.0.0.1:40123`.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// Stops accepting requests, lets in-flight ones finish and closes the database.
    pub fn stop(mut self) -> Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<()> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match (self.task.take(), self.runtime.take()) {
            (Some(task), Some(runtime)) => runtime.block_on(task).context("the server task")?,
            _ => Ok(()),
        }
    }
}

impl Drop for LocalServer {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            eprintln!("stopping the local server: {e:#}");
        }
    }
}
