//! Every error the API answers with, and its RFC 9457 problem body.

use axum::body::Body;
use axum::extract::Request;
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::app::AppError;
use crate::storage::StorageError;
use crate::study::{Id, TrialState};
use crate::wire::{FieldError, PROBLEM_CONTENT_TYPE, Problem};

/// Why a request failed. Each variant is one problem type (`/problems/<slug>`).
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{0}")]
    MalformedJson(String),
    #[error("{0}")]
    UnsupportedMediaType(String),
    #[error("the request body is larger than the limit of {limit} bytes")]
    PayloadTooLarge { limit: usize },
    #[error("{0}")]
    BadRequest(String),
    /// The request is well-formed JSON but its values are unusable; `errors` point at them.
    #[error("{detail}")]
    Invalid {
        detail: String,
        errors: Vec<FieldError>,
    },
    #[error("study {0} does not exist")]
    StudyNotFound(Id),
    #[error("study {study_id} has no trial {trial_id}")]
    TrialNotFound { study_id: Id, trial_id: Id },
    #[error("no route {method} {path}")]
    RouteNotFound { method: String, path: String },
    #[error("{detail}")]
    MethodNotAllowed { detail: String },
    #[error("trial {trial_id} was already told a different outcome: {stored}")]
    OutcomeConflict { trial_id: Id, stored: String },
    #[error("{detail}")]
    BudgetExhausted { detail: String },
    #[error("study {0} has no completed trial yet; the model needs at least one")]
    NoObservations(Id),
    #[error("internal storage error")]
    Storage(#[from] StorageError),
    #[error("the optimisation engine failed: {0}")]
    Engine(String),
    #[error("{0}")]
    EngineTimeout(String),
    #[error("{0}")]
    ShuttingDown(String),
    #[error("{0}")]
    SettingsOutOfBounds(String),
    #[error("{0}")]
    StudyFull(String),
    /// A heartbeat on an expired trial.
    #[error("{0}")]
    NotHeld(String),
    /// A heartbeat on a trial that was told (or abandoned).
    #[error("{0}")]
    TrialFinished(String),
    #[error("{0}")]
    Unauthorized(String),
    #[error("{0}")]
    Forbidden(String),
    #[error("there is no token {0}")]
    TokenNotFound(Id),
    #[error("{0}")]
    HostNotAllowed(String),
    #[error("{0}")]
    OriginNotAllowed(String),
    #[error("{0}")]
    RequestTimeout(String),
    /// The server did not answer within its `--request-timeout` (the request waited behind
    /// others too long): a server-side condition, unlike the client's slow body of 408.
    #[error("{0}")]
    AnswerTimeout(String),
}

impl ApiError {
    /// A 422 pointing at one field of the request.
    pub fn invalid(pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        let detail = detail.into();
        ApiError::Invalid {
            errors: vec![FieldError {
                pointer: pointer.into(),
                detail: detail.clone(),
            }],
            detail,
        }
    }

    fn status(&self) -> StatusCode {
        match self {
            ApiError::MalformedJson(_) | ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::StudyNotFound(_)
            | ApiError::TrialNotFound { .. }
            | ApiError::TokenNotFound(_)
            | ApiError::RouteNotFound { .. } => StatusCode::NOT_FOUND,
            ApiError::MethodNotAllowed { .. } => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::OutcomeConflict { .. }
            | ApiError::BudgetExhausted { .. }
            | ApiError::NoObservations(_)
            | ApiError::SettingsOutOfBounds(_)
            | ApiError::StudyFull(_)
            | ApiError::NotHeld(_)
            | ApiError::TrialFinished(_) => StatusCode::CONFLICT,
            ApiError::HostNotAllowed(_)
            | ApiError::OriginNotAllowed(_)
            | ApiError::Forbidden(_) => StatusCode::FORBIDDEN,
            ApiError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ApiError::RequestTimeout(_) => StatusCode::REQUEST_TIMEOUT,
            ApiError::EngineTimeout(_) | ApiError::ShuttingDown(_) | ApiError::AnswerTimeout(_) => {
                StatusCode::SERVICE_UNAVAILABLE
            }
            ApiError::Storage(_) | ApiError::Engine(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The problem type's slug and title.
    fn kind(&self) -> (&'static str, &'static str) {
        match self {
            ApiError::MalformedJson(_) => ("malformed-json", "Malformed JSON"),
            ApiError::UnsupportedMediaType(_) => {
                ("unsupported-media-type", "Unsupported media type")
            }
            ApiError::PayloadTooLarge { .. } => ("payload-too-large", "Request body too large"),
            ApiError::BadRequest(_) => ("bad-request", "Bad request"),
            ApiError::Invalid { .. } => ("invalid-request", "Invalid request"),
            ApiError::StudyNotFound(_) => ("study-not-found", "Study not found"),
            ApiError::TrialNotFound { .. } => ("trial-not-found", "Trial not found"),
            ApiError::RouteNotFound { .. } => ("route-not-found", "No such route"),
            ApiError::MethodNotAllowed { .. } => ("method-not-allowed", "Method not allowed"),
            ApiError::OutcomeConflict { .. } => ("outcome-conflict", "Trial already told"),
            ApiError::BudgetExhausted { .. } => ("budget-exhausted", "Study budget exhausted"),
            ApiError::NoObservations(_) => ("no-observations", "No observations yet"),
            ApiError::Storage(_) => ("storage-error", "Storage error"),
            ApiError::Engine(_) => ("engine-error", "Engine error"),
            ApiError::EngineTimeout(_) => ("engine-timeout", "Engine call took too long"),
            ApiError::ShuttingDown(_) => ("shutting-down", "Server shutting down"),
            ApiError::SettingsOutOfBounds(_) => {
                ("settings-out-of-bounds", "Study settings beyond the bounds")
            }
            ApiError::StudyFull(_) => ("study-full", "Study full"),
            ApiError::NotHeld(_) => ("lease-expired", "Trial no longer held"),
            ApiError::TrialFinished(_) => ("trial-finished", "Trial already finished"),
            ApiError::Unauthorized(_) => ("unauthorized", "API token needed"),
            ApiError::Forbidden(_) => ("insufficient-scope", "Token scope too small"),
            ApiError::TokenNotFound(_) => ("token-not-found", "Token not found"),
            ApiError::HostNotAllowed(_) => ("host-not-allowed", "Host not allowed"),
            ApiError::OriginNotAllowed(_) => ("origin-not-allowed", "Origin not allowed"),
            ApiError::RequestTimeout(_) => ("request-timeout", "Request too slow"),
            ApiError::AnswerTimeout(_) => ("answer-timeout", "Not answered in time"),
        }
    }

    /// The problem body of this error, bounded in size whatever the request was (see
    /// [`MAX_ERRORS`] and [`MAX_PROBLEM_TEXT`]).
    pub fn problem(&self) -> Problem {
        let (slug, title) = self.kind();
        let mut errors: Vec<FieldError> = match self {
            ApiError::Invalid { errors, .. } => errors
                .iter()
                .take(MAX_ERRORS)
                .map(|e| FieldError {
                    pointer: bounded(&e.pointer, MAX_PROBLEM_TEXT),
                    detail: bounded(&e.detail, MAX_PROBLEM_TEXT),
                })
                .collect(),
            _ => Vec::new(),
        };
        if let ApiError::Invalid { errors: all, .. } = self
            && all.len() > MAX_ERRORS
        {
            errors.push(FieldError {
                pointer: String::new(),
                detail: format!(
                    "and {} more errors of the same request, not listed",
                    all.len() - MAX_ERRORS
                ),
            });
        }
        Problem {
            kind: format!("/problems/{slug}"),
            title: title.to_owned(),
            status: self.status().as_u16(),
            detail: bounded(&self.to_string(), 4 * MAX_PROBLEM_TEXT),
            instance: None,
            errors,
        }
    }
}

/// The most field errors a problem body lists; a count of the others follows them.
pub const MAX_ERRORS: usize = 50;

/// The longest pointer or detail a problem body repeats (a request may carry long names); the
/// problem's own detail may be four times as long.
pub const MAX_PROBLEM_TEXT: usize = 300;

/// `text`, cut at a character boundary to at most `max` bytes, with an ellipsis when cut.
fn bounded(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_owned();
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}…", &text[..end])
}

impl From<AppError> for ApiError {
    fn from(e: AppError) -> Self {
        let detail = e.to_string();
        match e {
            AppError::StudyNotFound(id) => ApiError::StudyNotFound(id),
            AppError::TrialNotFound { study_id, trial_id } => {
                ApiError::TrialNotFound { study_id, trial_id }
            }
            AppError::BudgetExhausted { .. } => ApiError::BudgetExhausted { detail },
            AppError::OutcomeConflict { trial_id, stored } => ApiError::OutcomeConflict {
                trial_id,
                stored: serde_json::to_string(&crate::wire::Outcome::from(&stored))
                    .unwrap_or_default(),
            },
            AppError::NoObservations(id) => ApiError::NoObservations(id),
            AppError::Invalid(violations) => ApiError::Invalid {
                detail,
                errors: violations
                    .into_iter()
                    .map(|v| FieldError {
                        pointer: v.pointer,
                        detail: v.detail,
                    })
                    .collect(),
            },
            AppError::Storage(e) => ApiError::Storage(e),
            AppError::Engine(e) => ApiError::Engine(e.to_string()),
            AppError::EngineTimeout { .. } => ApiError::EngineTimeout(detail),
            AppError::ShuttingDown => ApiError::ShuttingDown(detail),
            AppError::SettingsOutOfBounds { .. } => ApiError::SettingsOutOfBounds(detail),
            AppError::StudyFull { .. } => ApiError::StudyFull(detail),
            AppError::NotHeld {
                state: TrialState::Expired | TrialState::Pending,
                ..
            } => ApiError::NotHeld(detail),
            AppError::NotHeld { .. } => ApiError::TrialFinished(detail),
            AppError::TokenNotFound(id) => ApiError::TokenNotFound(id),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let ApiError::Storage(e) = &self {
            tracing::error!(error = %e, "storage failure");
        }
        let mut response = problem_response(self.status(), &self.problem());
        if let ApiError::Unauthorized(_) = self {
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"ubo\""),
            );
        }
        response
    }
}

fn problem_response(status: StatusCode, problem: &Problem) -> Response {
    let body = serde_json::to_vec(problem).expect("a problem serialises");
    let mut response = (status, body).into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(PROBLEM_CONTENT_TYPE),
    );
    response
}

/// Unknown routes.
pub async fn route_not_found(request: Request) -> ApiError {
    ApiError::RouteNotFound {
        method: request.method().to_string(),
        path: request.uri().path().to_owned(),
    }
}

/// Middleware: turns every error response that is not yet a problem body (the router's 405, the
/// body-limit layer's 413, any stray framework rejection) into one, and names the request path
/// as the problem's `instance`.
pub async fn problem_bodies(request: Request, next: Next) -> Response {
    let method = request.method().clone();
    let path = request.uri().path().to_owned();
    let response = next.run(request).await;
    let status = response.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    let (mut parts, body) = response.into_parts();
    // Problem bodies are bounded (see `ApiError::problem`); framework bodies are short.
    let bytes = axum::body::to_bytes(body, 256 * 1024)
        .await
        .unwrap_or_default();
    let is_problem = parts
        .headers
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes() == PROBLEM_CONTENT_TYPE.as_bytes());
    let mut problem = match serde_json::from_slice::<Problem>(&bytes) {
        Ok(problem) if is_problem => problem,
        _ => framework_problem(status, &method, &path, &parts.headers, &bytes),
    };
    problem.instance = Some(path);
    let body = serde_json::to_vec(&problem).expect("a problem serialises");
    parts.headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(PROBLEM_CONTENT_TYPE),
    );
    parts.headers.remove(header::CONTENT_LENGTH);
    Response::from_parts(parts, Body::from(body))
}

/// The problem for an error response made by the framework rather than a handler.
fn framework_problem(
    status: StatusCode,
    method: &axum::http::Method,
    path: &str,
    headers: &axum::http::HeaderMap,
    body: &[u8],
) -> Problem {
    let error = match status {
        StatusCode::METHOD_NOT_ALLOWED => {
            let allowed = headers
                .get(header::ALLOW)
                .and_then(|v| v.to_str().ok())
                .filter(|v| !v.is_empty())
                .map_or_else(
                    || "the Allow header lists the methods it takes".to_owned(),
                    |v| format!("it takes {v}"),
                );
            ApiError::MethodNotAllowed {
                detail: format!("{method} is not allowed on {path}; {allowed}"),
            }
        }
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::PayloadTooLarge {
            limit: super::BODY_LIMIT,
        },
        // Only the request-timeout layer answers 503 without a problem body.
        StatusCode::SERVICE_UNAVAILABLE => ApiError::AnswerTimeout(format!(
            "{method} {path} was not answered within the server's --request-timeout (it waited \
             behind other calls, such as engine calls on the same study); it may still have \
             taken effect: retry a read, a tell or an ask with a client_id, and check before \
             repeating anything else"
        )),
        _ => {
            let text = String::from_utf8_lossy(body);
            let detail = if text.trim().is_empty() {
                status
                    .canonical_reason()
                    .unwrap_or("request failed")
                    .to_owned()
            } else {
                text.into_owned()
            };
            return Problem {
                kind: "about:blank".to_owned(),
                title: status.canonical_reason().unwrap_or("Error").to_owned(),
                status: status.as_u16(),
                detail,
                instance: None,
                errors: Vec::new(),
            };
        }
    };
    let mut problem = error.problem();
    problem.status = status.as_u16();
    problem
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_timeouts_503_is_the_servers_answer_timeout_and_a_slow_body_the_clients() {
        let headers = axum::http::HeaderMap::new();
        let path = "/v1/studies/1/ask";
        let late = framework_problem(
            StatusCode::SERVICE_UNAVAILABLE,
            &axum::http::Method::POST,
            path,
            &headers,
            b"",
        );
        assert_eq!(
            (late.kind.as_str(), late.status),
            ("/problems/answer-timeout", 503)
        );
        assert!(late.detail.contains("--request-timeout"), "{}", late.detail);
        let slow = ApiError::RequestTimeout("the request body did not arrive".into());
        assert_eq!(slow.status(), StatusCode::REQUEST_TIMEOUT);
    }
}
