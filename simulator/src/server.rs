//! The server a command talks to: one given by URL, or one started in-process on a loopback
//! port (with the `local-server` feature, the default: it links the server library).

use std::path::Path;

use anyhow::Result;

/// A server to talk to, stopped (when it is in-process) on [`Server::stop`] or drop.
pub struct Server {
    base: String,
    #[cfg(feature = "local-server")]
    local: Option<crate::local_server::LocalServer>,
}

impl Server {
    /// The server at `url`.
    pub fn at(url: &str) -> Self {
        Self {
            base: url.trim_end_matches('/').to_owned(),
            #[cfg(feature = "local-server")]
            local: None,
        }
    }

    /// A server started in-process on the SQLite database at `db`.
    #[cfg(feature = "local-server")]
    pub fn start_local(db: &Path) -> Result<Self> {
        let local = crate::local_server::LocalServer::start(db)?;
        eprintln!("ubo server on {} (in-process)", local.base());
        Ok(Self {
            base: local.base().to_owned(),
            local: Some(local),
        })
    }

    /// Without the `local-server` feature there is no in-process server: give `--server`.
    #[cfg(not(feature = "local-server"))]
    pub fn start_local(_db: &Path) -> Result<Self> {
        anyhow::bail!(
            "grasp-sim was built without the local-server feature: give --server URL of a \
             running ubo server"
        )
    }

    /// `url` when given, else an in-process server on `db`.
    pub fn at_or_local(url: Option<&str>, db: &Path) -> Result<Self> {
        match url {
            Some(url) => Ok(Self::at(url)),
            None => Self::start_local(db),
        }
    }

    /// The server's base URL.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// Stops an in-process server (in-flight requests finish first); nothing for a remote one.
    pub fn stop(self) -> Result<()> {
        #[cfg(feature = "local-server")]
        if let Some(local) = self.local {
            local.stop()?;
        }
        Ok(())
    }
}
