//! Handlers of `/v1/studies/{study_id}/...` trials: ask, tell, import, list, get.

use std::time::Instant;

use axum::Extension;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::IntoResponse;

use crate::study::Id;
use crate::wire::{
    self, AskRequest, AskResponse, ImportRequest, Page, TellRequest, Trial, TrialQuery,
};

use super::super::deadline::AnswerBy;
use super::super::error::ApiError;
use super::super::extract::{Json, Path, Query};
use super::super::{AppState, convert, paging};

/// Ask for new trials.
///
/// Initial-design points come first, then maximisers of the acquisition function with every
/// pending trial in the model. With a `client_id`, a client that still holds unfinished trials
/// gets those back instead (`resumed: true`), so retrying an ask is safe. The `Server-Timing`
/// header reports the engine's share of the time (`engine;dur=<ms>`).
#[utoipa::path(
    post, path = "/v1/studies/{study_id}/ask", operation_id = "ask", tag = "trials",
    params(("study_id" = i64, Path, description = "Study id")),
    request_body = AskRequest,
    responses(
        (status = 200, description = "The trials to evaluate, all pending", body = AskResponse,
         headers(("Server-Timing" = String, description = "`engine;dur=<ms>`: the engine's \
         share of the time; absent when no engine ran (a resumed ask)"))),
        (status = 409, description = "The budget does not allow that many trials \
         (budget-exhausted), the study holds the most trials a study may, 1000 (study-full), or \
         it was stored with settings beyond this server's bounds (settings-out-of-bounds)",
         body = wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn ask(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
    Extension(AnswerBy(answer_by)): Extension<AnswerBy>,
    Json(request): Json<AskRequest>,
) -> Result<impl IntoResponse, ApiError> {
    let start = Instant::now();
    let asked = state
        .service
        .ask(study_id, request.count, request.client_id, answer_by)
        .await?;
    let mut headers = HeaderMap::new();
    if let Some(engine) = asked.engine_time {
        state.metrics.engine.observe(engine);
        let timing = format!("engine;dur={:.3}", engine.as_secs_f64() * 1e3);
        if let Ok(value) = HeaderValue::from_str(&timing) {
            headers.insert("server-timing", value);
        }
    }
    state.metrics.ask.observe(start.elapsed());
    let response = AskResponse {
        trials: asked
            .trials
            .iter()
            .map(|t| convert::untold_trial(&asked.study, t))
            .collect(),
        resumed: asked.resumed,
    };
    Ok((headers, axum::Json(response)))
}

/// Tell the outcome of a trial.
///
/// Telling the outcome a trial already has answers 200 with the trial unchanged; a different
/// outcome answers 409.
#[utoipa::path(
    post, path = "/v1/studies/{study_id}/trials/{trial_id}/tell", operation_id = "tell", tag = "trials",
    params(("study_id" = i64, Path, description = "Study id"),
           ("trial_id" = i64, Path, description = "Trial id")),
    request_body = TellRequest,
    responses(
        (status = 200, description = "The finished trial", body = Trial),
        (status = 409, description = "The trial was told a different outcome before",
         body = wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn tell(
    State(state): State<AppState>,
    Path((study_id, trial_id)): Path<(Id, Id)>,
    Json(request): Json<TellRequest>,
) -> Result<axum::Json<Trial>, ApiError> {
    let (study, view) = state
        .service
        .tell(study_id, trial_id, request.outcome.into())
        .await?;
    Ok(axum::Json(convert::trial(&study, &view)))
}

/// Extend a pending trial's lease.
///
/// The trial stays held for the study's `lease_seconds` from now. A trial whose lease already
/// ran out answers 409 `lease-expired`; its outcome can still be told.
#[utoipa::path(
    post, path = "/v1/studies/{study_id}/trials/{trial_id}/heartbeat", operation_id = "heartbeat",
    tag = "trials",
    params(("study_id" = i64, Path, description = "Study id"),
           ("trial_id" = i64, Path, description = "Trial id")),
    responses(
        (status = 200, description = "The trial with its new lease", body = Trial),
        (status = 409, description = "The trial is no longer pending: expired \
         (lease-expired; a late tell is still accepted), or told or abandoned (trial-finished)",
         body = wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn heartbeat(
    State(state): State<AppState>,
    Path((study_id, trial_id)): Path<(Id, Id)>,
) -> Result<axum::Json<Trial>, ApiError> {
    let (study, view) = state.service.heartbeat(study_id, trial_id).await?;
    Ok(axum::Json(convert::trial(&study, &view)))
}

/// Tell without ask: add a finished trial at given parameters, for example an earlier
/// evaluation. It enters the model like any other; it does not count as asked.
#[utoipa::path(
    post, path = "/v1/studies/{study_id}/trials", operation_id = "import_trial", tag = "trials",
    params(("study_id" = i64, Path, description = "Study id")),
    request_body = ImportRequest,
    responses(
        (status = 201, description = "The imported trial", body = Trial),
        (status = 409, description = "The study holds the most trials a study may, 1000 \
         (study-full)", body = wire::Problem, content_type = "application/problem+json"),
    )
)]
pub async fn import(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
    Json(request): Json<ImportRequest>,
) -> Result<(StatusCode, axum::Json<Trial>), ApiError> {
    let (study, view) = state
        .service
        .import(study_id, &request.parameters, request.outcome.into())
        .await?;
    Ok((
        StatusCode::CREATED,
        axum::Json(convert::trial(&study, &view)),
    ))
}

/// List a study's trials in trial order, optionally only those in one state.
#[utoipa::path(
    get, path = "/v1/studies/{study_id}/trials", operation_id = "list_trials", tag = "trials",
    params(("study_id" = i64, Path, description = "Study id"), TrialQuery),
    responses((status = 200, description = "One page of trials", body = Page<Trial>))
)]
pub async fn list(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
    Query(query): Query<TrialQuery>,
) -> Result<axum::Json<Page<Trial>>, ApiError> {
    let (limit, offset) = paging::resolve(query.limit, query.offset)?;
    let (study, views, total) = state
        .service
        .trials(study_id, query.state.map(Into::into), limit, offset)
        .await?;
    Ok(axum::Json(Page {
        items: views.iter().map(|v| convert::trial(&study, v)).collect(),
        total,
        offset,
        limit,
    }))
}

/// Get a trial.
#[utoipa::path(
    get, path = "/v1/studies/{study_id}/trials/{trial_id}", operation_id = "get_trial", tag = "trials",
    params(("study_id" = i64, Path, description = "Study id"),
           ("trial_id" = i64, Path, description = "Trial id")),
    responses((status = 200, description = "The trial", body = Trial))
)]
pub async fn get(
    State(state): State<AppState>,
    Path((study_id, trial_id)): Path<(Id, Id)>,
) -> Result<axum::Json<Trial>, ApiError> {
    let (study, view) = state.service.trial(study_id, trial_id).await?;
    Ok(axum::Json(convert::trial(&study, &view)))
}
