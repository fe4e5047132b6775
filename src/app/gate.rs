//! Who may call the API: the bearer token a request presents, checked against the stored
//! hashes, and its scope against the one the operation needs. With no token made yet, a server
//! is open when it was started open (on a loopback address, or told so explicitly); once a
//! token has been made, every `/v1` call needs one, even after every token is revoked (a
//! revoked token must never let a call through, and revoking a leaked sole token must not
//! open the server to anyone).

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

/// How long the answer to "was any token made?" is kept: the first token made from the command
/// line takes effect within this.
const TOKENS_MADE_TTL: Duration = Duration::from_secs(1);

/// The gate of one server.
pub struct Gate {
    db: Db,
    open_without_tokens: bool,
    tokens_made: Mutex<Option<(Instant, bool)>>,
}

impl Gate {
    /// The gate over `db`'s tokens; `open_without_tokens`: whether calls need no token while
    /// no token has been made.
    pub fn new(db: Db, open_without_tokens: bool) -> Self {
        Self {
            db,
            open_without_tokens,
            tokens_made: Mutex::new(None),
        }
    }

    /// Whether a token was ever made. Once it was, that stays so (tokens are revoked, never
    /// deleted), so only the answer "none yet" is asked again.
    async fn tokens_made(&self) -> Result<bool, StorageError> {
        if let Some((at, made)) = *self.tokens_made.lock().expect("gate lock")
            && (made || at.elapsed() < TOKENS_MADE_TTL)
        {
            return Ok(made);
        }
        let made = self.db.tokens_were_made().await?;
        *self.tokens_made.lock().expect("gate lock") = Some((Instant::now(), made));
        Ok(made)
    }

    /// Lets a call that needs `needed` through with the token `presented`, or says why not.
    pub async fn admit(
        &self,
        presented: Option<&str>,
        needed: Scope,
    ) -> Result<Result<(), Denied>, StorageError> {
        if self.open_without_tokens && !self.tokens_made().await? {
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
