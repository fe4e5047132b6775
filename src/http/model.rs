//! Handlers that read the model: best and predict.

use axum::extract::State;

use crate::wire::{Best, Id, PredictRequest, PredictResponse};

use super::error::ApiError;
use super::extract::{Json, Path};
use super::{AppState, service};

/// Both incumbents: the best observed target (BO's answer) and the observed point with the best
/// unscented outcome u(x) (UBO's answer), in the user's units.
#[utoipa::path(
    get, path = "/v1/studies/{study_id}/best", operation_id = "best", tag = "model",
    params(("study_id" = i64, Path, description = "Study id")),
    responses((status = 200, description = "The incumbents; null while nothing is observed",
               body = Best))
)]
pub async fn best(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
) -> Result<axum::Json<Best>, ApiError> {
    service::best(&state, study_id).await.map(axum::Json)
}

/// The model's mean, standard deviation, EI and UEI at given points (for debugging).
#[utoipa::path(
    post, path = "/v1/studies/{study_id}/predict", operation_id = "predict", tag = "model",
    params(("study_id" = i64, Path, description = "Study id")),
    request_body = PredictRequest,
    responses(
        (status = 200, description = "One prediction per point", body = PredictResponse),
        (status = 409, description = "Nothing is observed yet",
         body = crate::wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn predict(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
    Json(request): Json<PredictRequest>,
) -> Result<axum::Json<PredictResponse>, ApiError> {
    service::predict(&state, study_id, request)
        .await
        .map(axum::Json)
}
