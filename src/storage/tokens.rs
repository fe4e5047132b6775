//! API tokens: names, scopes and the hashes of the secrets (never the secrets).

use crate::study::Id;
use crate::tokens::Scope;

use super::{Db, Result, StorageError, returned_row, with_backend};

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

/// The columns of a [`TokenRow`].
macro_rules! token_columns {
    () => {
        "id, name, scope, created_at, revoked_at"
    };
}

impl Db {
    /// Stores a token's hash under `name` with `scope`.
    pub async fn create_token(&self, name: &str, scope: Scope, hash: &str) -> Result<TokenRecord> {
        let rows: Vec<TokenRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "INSERT INTO tokens (name, scope, hash) VALUES ($1, $2, $3) RETURNING ",
                token_columns!()
            ))
            .bind(name)
            .bind(scope.as_str())
            .bind(hash)
            .fetch_all(&pools.write)
            .await?
        });
        returned_row(rows)
            .ok_or_else(|| StorageError::Corrupt("a token insert returned no row".into()))?
            .into_record()
    }

    /// Stores a token's hash unless it is stored already (servers starting together with the
    /// same bootstrap token store it once); true when this call stored it.
    pub async fn ensure_token(&self, name: &str, scope: Scope, hash: &str) -> Result<bool> {
        let done = with_backend!(self, |pools, d| {
            sqlx::query(
                "INSERT INTO tokens (name, scope, hash) VALUES ($1, $2, $3)
                 ON CONFLICT (hash) DO NOTHING",
            )
            .bind(name)
            .bind(scope.as_str())
            .bind(hash)
            .execute(&pools.write)
            .await?
            .rows_affected()
        });
        Ok(done > 0)
    }

    /// Every token, in creation order.
    pub async fn tokens(&self) -> Result<Vec<TokenRecord>> {
        let rows: Vec<TokenRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "SELECT ",
                token_columns!(),
                " FROM tokens ORDER BY id"
            ))
            .fetch_all(&pools.read)
            .await?
        });
        rows.into_iter().map(TokenRow::into_record).collect()
    }

    /// The token with this hash, if any (revoked ones included).
    pub async fn token_by_hash(&self, hash: &str) -> Result<Option<TokenRecord>> {
        let row: Option<TokenRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "SELECT ",
                token_columns!(),
                " FROM tokens WHERE hash = $1"
            ))
            .bind(hash)
            .fetch_optional(&pools.read)
            .await?
        });
        row.map(TokenRow::into_record).transpose()
    }

    /// Whether any token was ever made (revoked ones count: revoking every token must not
    /// open a server that was open only before its first token).
    pub async fn tokens_were_made(&self) -> Result<bool> {
        self.any_token("SELECT COUNT(*) FROM (SELECT 1 FROM tokens LIMIT 1) AS any_token")
            .await
    }

    /// Whether any token is not revoked.
    pub async fn active_tokens_exist(&self) -> Result<bool> {
        self.any_token(
            "SELECT COUNT(*) FROM (SELECT 1 FROM tokens WHERE revoked_at IS NULL LIMIT 1) AS any_token",
        )
        .await
    }

    /// Whether `count`, a query counting at most one token, counts one.
    async fn any_token(&self, count: &'static str) -> Result<bool> {
        let n: i64 = with_backend!(self, |pools, d| {
            sqlx::query_scalar(count).fetch_one(&pools.read).await?
        });
        Ok(n > 0)
    }

    /// Revokes the token `id`; the token as it is after, or none without such a token.
    pub async fn revoke_token(&self, id: Id) -> Result<Option<TokenRecord>> {
        let rows: Vec<TokenRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "UPDATE tokens SET revoked_at = COALESCE(revoked_at, ",
                d::now!(),
                ") WHERE id = $1 RETURNING ",
                token_columns!()
            ))
            .bind(id)
            .fetch_all(&pools.write)
            .await?
        });
        returned_row(rows).map(TokenRow::into_record).transpose()
    }
}
