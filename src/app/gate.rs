//! Who may call the API: the bearer token a request presents, checked against the stored
//! hashes, and its scope against the one the operation needs. With no token made yet, a server
//! is open when it was started open (on a loopback address, or told so explicitly); once a
//! token exists, every `/v1` call needs one.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::storage::{Db, StorageError};
use crate::tokens::{self, Scope};

/// Why a call was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Denied {
    #[error(
        "this server needs an API token: send `Authorization: Bearer <token>` (make one with \
         `ubo token create --scope {}`)",
        needed.as_str()
    )]
    Missing { needed: Scope },
    #[error("the token presented is not one of this server's")]
    Unknown,
    #[error("the token '{name}' was revoked at {at}")]
    Revoked { name: String, at: String },
    #[error(
        "this call needs the {} scope; the token '{name}' has {}",
        needed.as_str(),
        has.as_str()
    )]
    Scope {
        needed: Scope,
        has: Scope,
        name: String,
    },
}

/// How long the answer to "does any token exist?" is kept: a token made or revoked from the
/// command line takes effect within this.
const TOKENS_EXIST_TTL: Duration = Duration::from_secs(1);

/// The gate of one server.
pub struct Gate {
    db: Db,
    open_without_tokens: bool,
    tokens_exist: Mutex<Option<(Instant, bool)>>,
}

impl Gate {
    /// The gate over `db`'s tokens; `open_without_tokens`: whether calls need no token while
    /// no token exists.
    pub fn new(db: Db, open_without_tokens: bool) -> Self {
        Self {
            db,
            open_without_tokens,
            tokens_exist: Mutex::new(None),
        }
    }

    async fn tokens_exist(&self) -> Result<bool, StorageError> {
        if let Some((at, exist)) = *self.tokens_exist.lock().expect("gate lock")
            && at.elapsed() < TOKENS_EXIST_TTL
        {
            return Ok(exist);
        }
        let exist = self.db.active_tokens_exist().await?;
        *self.tokens_exist.lock().expect("gate lock") = Some((Instant::now(), exist));
        Ok(exist)
    }

    /// Lets a call that needs `needed` through with the token `presented`, or says why not.
    pub async fn admit(
        &self,
        presented: Option<&str>,
        needed: Scope,
    ) -> Result<Result<(), Denied>, StorageError> {
        if self.open_without_tokens && !self.tokens_exist().await? {
            return Ok(Ok(()));
        }
        let Some(secret) = presented else {
            return Ok(Err(Denied::Missing { needed }));
        };
        if !tokens::well_formed(secret) {
            return Ok(Err(Denied::Unknown));
        }
        let Some(token) = self.db.token_by_hash(&tokens::hash(secret)).await? else {
            return Ok(Err(Denied::Unknown));
        };
        if let Some(at) = token.revoked_at {
            return Ok(Err(Denied::Revoked {
                name: token.name,
                at,
            }));
        }
        if token.scope < needed {
            return Ok(Err(Denied::Scope {
                needed,
                has: token.scope,
                name: token.name,
            }));
        }
        Ok(Ok(()))
    }
}
