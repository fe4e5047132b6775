//! Which calls a client repeats, when, and after how long: the same policy as the Python
//! client's (clients/python/README.md, "Retries").

use std::time::Duration;

/// How a client repeats the calls that are safe to repeat (see [`crate::Client::with_retries`]).
/// A call is repeated when it got no answer (connection refused, reset or closed before the
/// answer, connect timeout) or a 503 (`engine-timeout`, `shutting-down`); a read timeout is
/// not repeated, since the server may still be working on the call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RetryPolicy {
    /// Tries after the first; 0 sends every call once.
    pub retries: u32,
    /// The pause before the first repeat; each further pause doubles, up to `max_backoff`,
    /// and is multiplied by a random factor in [0.5, 1) so that clients spread out.
    pub backoff: Duration,
    pub max_backoff: Duration,
}

impl Default for RetryPolicy {
    /// Three repeats after 0.25 s, 0.5 s and 1 s (before the random factor), at most 10 s.
    fn default() -> Self {
        Self {
            retries: 3,
            backoff: Duration::from_millis(250),
            max_backoff: Duration::from_secs(10),
        }
    }
}

/// The longest `Retry-After` a client waits for.
pub const MAX_RETRY_AFTER: Duration = Duration::from_secs(60);

impl RetryPolicy {
    /// Every call sent once.
    pub const NEVER: RetryPolicy = RetryPolicy {
        retries: 0,
        backoff: Duration::ZERO,
        max_backoff: Duration::ZERO,
    };

    /// The pause after failed try number `attempt` (1 for the first): a 503's `Retry-After`
    /// (in seconds, at most [`MAX_RETRY_AFTER`]) when the server sent one, otherwise
    /// backoff * 2^(attempt - 1), capped at `max_backoff`, times `jitter` in [0.5, 1).
    pub fn pause(&self, attempt: u32, retry_after: Option<Duration>, jitter: f64) -> Duration {
        if let Some(wait) = retry_after {
            return wait.min(MAX_RETRY_AFTER);
        }
        let doubled = self
            .backoff
            .saturating_mul(1u32 << (attempt - 1).min(30))
            .min(self.max_backoff);
        doubled.mul_f64(jitter.clamp(0.5, 1.0))
    }
}

/// Whether a call may be sent again without changing what it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Repeat {
    /// Reads, predictions, tells (a repeated identical tell leaves the trial as it is),
    /// heartbeats, asks with a `client_id` (the client's unfinished trials come back), token
    /// revocations.
    Safe,
    /// Study and token creation, imports, deletions, asks without a `client_id`.
    Once,
}

/// Whether a transport error means that no answer came, so that repeating a safe call cannot
/// do the call twice on a server that was still working on it (a read timeout is not one).
pub(crate) fn no_answer(error: &reqwest::Error) -> bool {
    error.is_connect() || (error.is_request() && !error.is_timeout())
}

/// A `Retry-After: <seconds>` header's wait (HTTP dates are not read: the backoff applies).
pub(crate) fn retry_after(response: &reqwest::Response) -> Option<Duration> {
    let value = response.headers().get("retry-after")?.to_str().ok()?;
    value.trim().parse::<u64>().ok().map(Duration::from_secs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pauses_double_up_to_the_cap_and_retry_after_wins() {
        let policy = RetryPolicy::default();
        assert_eq!(policy.pause(1, None, 1.0), Duration::from_millis(250));
        assert_eq!(policy.pause(3, None, 1.0), Duration::from_secs(1));
        assert_eq!(policy.pause(3, None, 0.5), Duration::from_millis(500));
        assert_eq!(policy.pause(20, None, 1.0), Duration::from_secs(10));
        assert_eq!(
            policy.pause(1, Some(Duration::from_secs(2)), 0.7),
            Duration::from_secs(2)
        );
        assert_eq!(
            policy.pause(1, Some(Duration::from_secs(3600)), 0.7),
            MAX_RETRY_AFTER
        );
    }
}
