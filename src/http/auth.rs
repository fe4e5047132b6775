//! The token each `/v1` route needs, in one table, and the middleware that asks the gate.
//! `/healthz`, `/metrics` and `/openapi.json` stay open: probes and scrapers hold no token, and
//! they show no study data.

use axum::extract::{MatchedPath, Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::app::Denied;
use crate::tokens::Scope;

use super::AppState;
use super::error::ApiError;

/// The scope a route needs: reading is `read` (predict included: it changes nothing); running
/// a study is `write`; creating or deleting studies and managing tokens is `admin`. Routes
/// outside `/v1` need none.
pub fn scope_of(method: &Method, route: &str) -> Option<Scope> {
    if !route.starts_with("/v1/") {
        return None;
    }
    Some(match (method, route) {
        (_, r) if r.starts_with("/v1/tokens") => Scope::Admin,
        (&Method::GET, _) | (&Method::POST, "/v1/studies/{study_id}/predict") => Scope::Read,
        (&Method::POST, "/v1/studies") | (&Method::DELETE, _) => Scope::Admin,
        _ => Scope::Write,
    })
}

/// The token of an `Authorization: Bearer` header.
fn bearer(request: &Request) -> Option<&str> {
    let value = request
        .headers()
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?;
    let (scheme, token) = value.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// Middleware (on matched routes): lets the request through when its token has the scope its
/// route needs, else answers 401 (no, unknown or revoked token) or 403 (too small a scope).
pub async fn require_scope(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_owned())
        .unwrap_or_default();
    let Some(needed) = scope_of(request.method(), &route) else {
        return next.run(request).await;
    };
    match state.gate.admit(bearer(&request), needed).await {
        Ok(Ok(())) => next.run(request).await,
        Ok(Err(denied @ Denied::Scope { .. })) => {
            ApiError::Forbidden(denied.to_string()).into_response()
        }
        Ok(Err(denied)) => ApiError::Unauthorized(denied.to_string()).into_response(),
        Err(e) => ApiError::Storage(e).into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_route_needs_the_scope_of_what_it_does() {
        let cases = [
            (Method::GET, "/v1/studies", Some(Scope::Read)),
            (
                Method::GET,
                "/v1/studies/{study_id}/trials",
                Some(Scope::Read),
            ),
            (
                Method::POST,
                "/v1/studies/{study_id}/predict",
                Some(Scope::Read),
            ),
            (
                Method::POST,
                "/v1/studies/{study_id}/ask",
                Some(Scope::Write),
            ),
            (
                Method::POST,
                "/v1/studies/{study_id}/trials/{trial_id}/tell",
                Some(Scope::Write),
            ),
            (
                Method::POST,
                "/v1/studies/{study_id}/trials/{trial_id}/heartbeat",
                Some(Scope::Write),
            ),
            (
                Method::POST,
                "/v1/studies/{study_id}/trials",
                Some(Scope::Write),
            ),
            (Method::POST, "/v1/studies", Some(Scope::Admin)),
            (Method::DELETE, "/v1/studies/{study_id}", Some(Scope::Admin)),
            (Method::GET, "/v1/tokens", Some(Scope::Admin)),
            (Method::POST, "/v1/tokens", Some(Scope::Admin)),
            (Method::GET, "/healthz", None),
            (Method::GET, "/metrics", None),
        ];
        for (method, route, scope) in cases {
            assert_eq!(scope_of(&method, route), scope, "{method} {route}");
        }
    }
}
