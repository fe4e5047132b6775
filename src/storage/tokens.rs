//! API tokens: names, scopes and the hashes of the secrets (never the secrets).

use crate::study::Id;
use crate::tokens::Scope;

use super::{Db, Result, StorageError};

/// A stored token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TokenRecord {
    pub id: Id,
    pub name: String,
    pub scope: Scope,
    pub created_at: String,
    pub revoked_at: Option<String>,
}

#[derive(sqlx::FromRow)]
struct TokenRow {
    id: i64,
    name: String,
    scope: String,
    created_at: String,
    revoked_at: Option<String>,
}

impl TokenRow {
    fn into_record(self) -> Result<TokenRecord> {
        Ok(TokenRecord {
            scope: Scope::parse(&self.scope)
                .ok_or_else(|| StorageError::Corrupt(format!("token scope {}", self.scope)))?,
            id: self.id,
            name: self.name,
            created_at: self.created_at,
            revoked_at: self.revoked_at,
        })
    }
}

impl Db {
    /// Stores a token's hash under `name` with `scope`.
    pub async fn create_token(&self, name: &str, scope: Scope, hash: &str) -> Result<TokenRecord> {
        let row = sqlx::query_as::<_, TokenRow>(
            "INSERT INTO tokens (name, scope, hash) VALUES (?, ?, ?)
             RETURNING id, name, scope, created_at, revoked_at",
        )
        .bind(name)
        .bind(scope.as_str())
        .bind(hash)
        .fetch_one(&self.write)
        .await?;
        row.into_record()
    }

    /// Every token, in creation order.
    pub async fn tokens(&self) -> Result<Vec<TokenRecord>> {
        let rows = sqlx::query_as::<_, TokenRow>(
            "SELECT id, name, scope, created_at, revoked_at FROM tokens ORDER BY id",
        )
        .fetch_all(&self.read)
        .await?;
        rows.into_iter().map(TokenRow::into_record).collect()
    }

    /// The token with this hash, if any (revoked ones included).
    pub async fn token_by_hash(&self, hash: &str) -> Result<Option<TokenRecord>> {
        sqlx::query_as::<_, TokenRow>(
            "SELECT id, name, scope, created_at, revoked_at FROM tokens WHERE hash = ?",
        )
        .bind(hash)
        .fetch_optional(&self.read)
        .await?
        .map(TokenRow::into_record)
        .transpose()
    }

    /// Whether any token is not revoked.
    pub async fn active_tokens_exist(&self) -> Result<bool> {
        let n: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM tokens WHERE revoked_at IS NULL LIMIT 1")
                .fetch_one(&self.read)
                .await?;
        Ok(n > 0)
    }

    /// Revokes the token `id`; the token as it is after, or none without such a token.
    pub async fn revoke_token(&self, id: Id) -> Result<Option<TokenRecord>> {
        sqlx::query_as::<_, TokenRow>(
            "UPDATE tokens SET revoked_at = COALESCE(revoked_at, strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
             WHERE id = ? RETURNING id, name, scope, created_at, revoked_at",
        )
        .bind(id)
        .fetch_optional(&self.write)
        .await?
        .map(TokenRow::into_record)
        .transpose()
    }
}
