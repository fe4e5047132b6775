//! Handlers of `/v1/studies`: create, list, get, progress, delete.

use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::IntoResponse;

use crate::storage::{StudyRecord, TrialCounts};
use crate::wire::{self, Id, Page, Progress, Study, StudyCreate};

use super::AppState;
use super::convert;
use super::error::ApiError;
use super::extract::{Json, Path, Query};
use super::paging;

/// Create a study.
#[utoipa::path(
    post, path = "/v1/studies", operation_id = "create_study", tag = "studies",
    request_body = StudyCreate,
    responses((status = 201, description = "The study, with its resolved settings", body = Study,
               headers(("Location" = String, description = "The study's URL"))))
)]
pub async fn create(
    State(state): State<AppState>,
    Json(request): Json<StudyCreate>,
) -> Result<impl IntoResponse, ApiError> {
    let new = convert::new_study(request)?;
    let record = state.db.create_study(&new).await?;
    let counts = crate::storage::TrialCounts::default();
    let mut headers = HeaderMap::new();
    if let Ok(location) = HeaderValue::from_str(&format!("/v1/studies/{}", record.id)) {
        headers.insert(header::LOCATION, location);
    }
    tracing::info!(study = record.id, name = %record.name, "study created");
    Ok((
        StatusCode::CREATED,
        headers,
        axum::Json(convert::study(&record, &counts)),
    ))
}

/// List studies in creation order.
#[utoipa::path(
    get, path = "/v1/studies", operation_id = "list_studies", tag = "studies",
    params(wire::PageQuery),
    responses((status = 200, description = "One page of studies", body = Page<Study>))
)]
pub async fn list(
    State(state): State<AppState>,
    Query(query): Query<wire::PageQuery>,
) -> Result<axum::Json<Page<Study>>, ApiError> {
    let (limit, offset) = paging::resolve(query.limit, query.offset)?;
    let (records, total) = state.db.studies(limit, offset).await?;
    Ok(axum::Json(Page {
        items: records
            .iter()
            .map(|(study, counts)| convert::study(study, counts))
            .collect(),
        total,
        offset,
        limit,
    }))
}

/// Get a study.
#[utoipa::path(
    get, path = "/v1/studies/{study_id}", operation_id = "get_study", tag = "studies",
    params(("study_id" = i64, Path, description = "Study id")),
    responses((status = 200, description = "The study", body = Study))
)]
pub async fn get(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
) -> Result<axum::Json<Study>, ApiError> {
    let (record, counts) = study_and_counts(&state, study_id).await?;
    Ok(axum::Json(convert::study(&record, &counts)))
}

/// A study's progress: trials by state and budget left.
#[utoipa::path(
    get, path = "/v1/studies/{study_id}/progress", operation_id = "get_progress", tag = "studies",
    params(("study_id" = i64, Path, description = "Study id")),
    responses((status = 200, description = "Counts of trials by state", body = Progress))
)]
pub async fn progress(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
) -> Result<axum::Json<Progress>, ApiError> {
    let (record, counts) = study_and_counts(&state, study_id).await?;
    Ok(axum::Json(convert::progress(&record, &counts)))
}

/// Delete a study and all its trials.
#[utoipa::path(
    delete, path = "/v1/studies/{study_id}", operation_id = "delete_study", tag = "studies",
    params(("study_id" = i64, Path, description = "Study id")),
    responses((status = 204, description = "Deleted"))
)]
pub async fn delete(
    State(state): State<AppState>,
    Path(study_id): Path<Id>,
) -> Result<StatusCode, ApiError> {
    let slot = state.engines.slot(study_id);
    let mut slot = slot.lock().await;
    let deleted = state.db.delete_study(study_id).await?;
    slot.mark_deleted();
    state.engines.forget(study_id);
    if !deleted {
        return Err(ApiError::StudyNotFound(study_id));
    }
    tracing::info!(study = study_id, "study deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// A study and its trial counts, or 404.
async fn study_and_counts(
    state: &AppState,
    study_id: Id,
) -> Result<(StudyRecord, TrialCounts), ApiError> {
    let record = state
        .db
        .study(study_id)
        .await?
        .ok_or(ApiError::StudyNotFound(study_id))?;
    let counts = state.db.counts(study_id).await?;
    Ok((record, counts))
}
