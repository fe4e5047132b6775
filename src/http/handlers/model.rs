//! Handlers that read the model: best and predict.

use axum::Extension;
use axum::extract::State;

use crate::study::Id;
use crate::wire::{Best, PredictRequest, PredictResponse};

use super::super::AppState;
use super::super::deadline::AnswerBy;
use super::super::error::ApiError;
use super::super::extract::{Json, Path};

/// Both incumbents: the best observed target (BO's answer) and the observed point with the best
/// unscented outcome u(x) (UBO's answer), in the user's units.
#[utoipa::path(
    get, path = "/v1/studies/{study_id}/best", operation_id = "best", tag = "model",
    params(("study_id" = i64, Path, description = "Study id")),
    responses(
        (status = 200, description = "The incumbents; null while nothing is observed",
         body = Best),
        (status = 409, description = "The study was stored with settings beyond this server's \
         bounds (settings-out-of-bounds)",
         body = crate::wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn best(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
    Extension(AnswerBy(answer_by)): Extension<AnswerBy>,
) -> Result<axum::Json<Best>, ApiError> {
    let best = state.service.best(study_id, answer_by).await?;
    Ok(axum::Json(Best::from(&best)))
}

/// The model's mean, standard deviation, EI and UEI at given points (for debugging).
#[utoipa::path(
    post, path = "/v1/studies/{study_id}/predict", operation_id = "predict", tag = "model",
    params(("study_id" = i64, Path, description = "Study id")),
    request_body = PredictRequest,
    responses(
        (status = 200, description = "One prediction per point", body = PredictResponse),
        (status = 409, description = "Nothing is observed yet (no-observations), or the study \
         was stored with settings beyond this server's bounds (settings-out-of-bounds)",
         body = crate::wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn predict(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
    Extension(AnswerBy(answer_by)): Extension<AnswerBy>,
    Json(request): Json<PredictRequest>,
) -> Result<axum::Json<PredictResponse>, ApiError> {
    let predictions = state
        .service
        .predict(study_id, request.points, answer_by)
        .await?;
    Ok(axum::Json(predictions.into()))
}
