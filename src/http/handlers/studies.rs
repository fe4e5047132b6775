//! Handlers of `/v1/studies`: create, list, get, progress, delete.

use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::IntoResponse;

use crate::study::Id;
use crate::wire::{self, Page, Progress, Study, StudyCreate};

use super::super::AppState;
use super::super::error::ApiError;
use super::super::extract::{Json, Path, Query};
use super::super::paging;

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
    let view = state.service.create(request.into()).await?;
    let mut headers = HeaderMap::new();
    if let Ok(location) = HeaderValue::from_str(&format!("/v1/studies/{}", view.study.id)) {
        headers.insert(header::LOCATION, location);
    }
    Ok((StatusCode::CREATED, headers, axum::Json(Study::from(&view))))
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
    let (views, total) = state.service.studies(limit, offset).await?;
    Ok(axum::Json(Page {
        items: views.iter().map(Study::from).collect(),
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
    let view = state.service.study_view(study_id).await?;
    Ok(axum::Json(Study::from(&view)))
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
    let view = state.service.study_view(study_id).await?;
    Ok(axum::Json(Progress::from(&view)))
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
    state.service.delete(study_id).await?;
    Ok(StatusCode::NO_CONTENT)
}
