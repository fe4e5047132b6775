//! Operational endpoints: health, metrics, the OpenAPI document.

use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;

use crate::wire::Health;

use super::super::AppState;
use super::super::error::ApiError;

/// Liveness and readiness: the database answers.
#[utoipa::path(
    get, path = "/healthz", operation_id = "healthz", tag = "operations",
    responses((status = 200, description = "The server and its database are up", body = Health))
)]
pub async fn healthz(State(state): State<AppState>) -> Result<axum::Json<Health>, ApiError> {
    state.service.db().ping().await?;
    Ok(axum::Json(Health {
        status: "ok".to_owned(),
    }))
}

/// Prometheus metrics: requests by route and status, ask latency, trials by state.
#[utoipa::path(
    get, path = "/metrics", operation_id = "metrics", tag = "operations",
    responses((status = 200, description = "Prometheus text exposition format 0.0.4",
               body = String, content_type = "text/plain; version=0.0.4; charset=utf-8"))
)]
pub async fn metrics(State(state): State<AppState>) -> Result<impl IntoResponse, ApiError> {
    let db = state.service.db();
    db.expire_leases(None).await?;
    let trials = db.trials_by_state().await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        state.metrics.render(&trials, state.service.engine_calls()),
    ))
}

/// This API's OpenAPI 3 document.
#[utoipa::path(
    get, path = "/openapi.json", operation_id = "openapi", tag = "operations",
    responses((status = 200, description = "The OpenAPI document", body = Object))
)]
pub async fn openapi() -> impl IntoResponse {
    (
        [(header::CONTENT_TYPE, "application/json")],
        super::super::openapi::document_json(),
    )
}
