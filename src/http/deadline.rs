//! The instant by which a request must be answered, stamped as it arrives: an engine call that
//! starts late (behind the study's other engine calls) stops in time to store what it did and
//! answer 503 `engine-timeout`, rather than being cut off by the request timeout's own answer
//! with nothing kept.

use std::time::{Duration, Instant};

use axum::extract::{Request, State};
use axum::middleware::Next;
use axum::response::Response;

use super::AppState;

/// When the request must have its answer: its arrival plus `--request-timeout`, less a tenth of
/// that (at most 10 s) for storing the result and answering.
#[derive(Clone, Copy, Debug)]
pub struct AnswerBy(pub Instant);

impl AnswerBy {
    /// The instant for a request arriving at `arrival` under `request_timeout`.
    pub fn after(arrival: Instant, request_timeout: Duration) -> Self {
        let margin = (request_timeout / 10).min(Duration::from_secs(10));
        Self(arrival + (request_timeout - margin))
    }
}

/// Middleware (inside the request timeout's layer, so that both count from the same moment):
/// puts the request's [`AnswerBy`] in its extensions.
pub async fn stamp(State(state): State<AppState>, mut request: Request, next: Next) -> Response {
    let answer_by = AnswerBy::after(Instant::now(), state.limits.request_timeout);
    request.extensions_mut().insert(answer_by);
    next.run(request).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_is_a_tenth_of_the_limit_and_at_most_ten_seconds() {
        let t = Instant::now();
        assert_eq!(
            AnswerBy::after(t, Duration::from_secs(2)).0,
            t + Duration::from_millis(1800)
        );
        assert_eq!(
            AnswerBy::after(t, Duration::from_secs(300)).0,
            t + Duration::from_secs(290)
        );
    }
}
