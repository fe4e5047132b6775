//! Handlers of `/v1/tokens` (admin scope): create, list, revoke.

use axum::extract::State;
use axum::http::StatusCode;

use crate::study::Id;
use crate::wire::{CreatedToken, Token, TokenCreate};

use super::super::AppState;
use super::super::error::ApiError;
use super::super::extract::{Json, Path};

/// Make an API token. Its secret is in this answer only: the server keeps its hash.
#[utoipa::path(
    post, path = "/v1/tokens", operation_id = "create_token", tag = "tokens",
    request_body = TokenCreate,
    responses((status = 201, description = "The token and its secret", body = CreatedToken))
)]
pub async fn create(
    State(state): State<AppState>,
    Json(request): Json<TokenCreate>,
) -> Result<(StatusCode, axum::Json<CreatedToken>), ApiError> {
    let (record, secret) = state
        .service
        .create_token(&request.name, request.scope.into())
        .await?;
    Ok((
        StatusCode::CREATED,
        axum::Json(CreatedToken {
            token: (&record).into(),
            secret,
        }),
    ))
}

/// List the tokens (never their secrets).
#[utoipa::path(
    get, path = "/v1/tokens", operation_id = "list_tokens", tag = "tokens",
    responses((status = 200, description = "Every token", body = Vec<Token>))
)]
pub async fn list(State(state): State<AppState>) -> Result<axum::Json<Vec<Token>>, ApiError> {
    let tokens = state.service.tokens().await?;
    Ok(axum::Json(tokens.iter().map(Token::from).collect()))
}

/// Revoke a token: calls with it answer 401 from now on.
#[utoipa::path(
    delete, path = "/v1/tokens/{token_id}", operation_id = "revoke_token", tag = "tokens",
    params(("token_id" = i64, Path, description = "Token id")),
    responses((status = 200, description = "The revoked token", body = Token))
)]
pub async fn revoke(
    State(state): State<AppState>,
    Path(token_id): Path<Id>,
) -> Result<axum::Json<Token>, ApiError> {
    let record = state.service.revoke_token(token_id).await?;
    Ok(axum::Json((&record).into()))
}
