//! Which calls a client repeats, when, and after how long: the same policy as the Python
//! client's (clients/python/README.md, "Retries").

use std::time::Duration;

/// How a client repeats the calls that are safe to repeat (see [`crate::Client::with_retries`]).
/// A call is repeated when it got no answer (connection refused, reset or closed before the
/// answer, connect timeout) or one of [`RETRIED_STATUSES`] (503 `engine-timeout`,
/// `answer-timeout`, `shutting-down`; 500 `storage-error`; a proxy's 502 or 504 while a
/// server restarts); a read timeout is not repeated, since the server may still be working on
/// the call. A tell of a measurement (a quality, a collision, a failure), which a failure would
/// lose, is repeated at least [`PATIENT_RETRIES`] times (unless `retries` is 0), read timeouts
/// included: the same outcome told again leaves the trial as it is. An abandon is repeated as
/// other safe calls are (if it fails, the lease runs out all the same).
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

/// The answers after which a safe call is repeated.
pub const RETRIED_STATUSES: [u16; 6] = [408, 429, 500, 502, 503, 504];

/// The fewest repeats of a measurement's tell (about half a minute with the default backoff).
pub const PATIENT_RETRIES: u32 = 8;

impl RetryPolicy {
    /// Every call sent once.
    pub const NEVER: RetryPolicy = RetryPolicy {
        retries: 0,
        backoff: Duration::ZERO,
        max_backoff: Duration::ZERO,
    };

    /// How many times a call is sent at most.
    pub(crate) fn tries(&self, repeat: Repeat) -> u32 {
        1 + match repeat {
            Repeat::Once => 0,
            Repeat::Safe => self.retries,
            Repeat::Patient if self.retries == 0 => 0,
            Repeat::Patient => self.retries.max(PATIENT_RETRIES),
        }
    }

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
    /// Tells: safe, and repeated longer, read timeouts included (see [`RetryPolicy`]).
    Patient,
}

/// Whether a transport error is one after which the call is repeated: no answer came, so
/// that repeating a safe call cannot do the call twice on a server that was still working on
/// it (a read timeout is not one), or any failure of a patient call.
pub(crate) fn repeated_after(error: &reqwest::Error, repeat: Repeat) -> bool {
    match repeat {
        Repeat::Once => false,
        Repeat::Safe => error.is_connect() || (error.is_request() && !error.is_timeout()),
        Repeat::Patient => error.is_connect() || error.is_request() || error.is_timeout(),
    }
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
    fn tells_are_tried_longer_unless_nothing_is_repeated() {
        let policy = RetryPolicy::default();
        assert_eq!(policy.tries(Repeat::Once), 1);
        assert_eq!(policy.tries(Repeat::Safe), 4);
        assert_eq!(policy.tries(Repeat::Patient), 1 + PATIENT_RETRIES);
        let many = RetryPolicy {
            retries: 20,
            ..policy
        };
        assert_eq!(many.tries(Repeat::Patient), 21);
        assert_eq!(RetryPolicy::NEVER.tries(Repeat::Patient), 1);
    }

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
