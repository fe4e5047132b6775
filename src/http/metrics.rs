//! Prometheus metrics in the text exposition format (version 0.0.4), written by hand.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use axum::extract::{MatchedPath, Request, State};
use axum::http::Method;
use axum::middleware::Next;
use axum::response::Response;

use crate::app::{EngineCalls, MAX_RUNNING_ENGINE_CALLS};
use crate::study::TrialState;

use super::AppState;

/// Upper bounds, in seconds, of the latency histograms' buckets.
const LATENCY_BUCKETS: [f64; 14] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
];

/// A latency histogram with fixed buckets.
#[derive(Debug, Default)]
pub struct Histogram {
    buckets: [AtomicU64; LATENCY_BUCKETS.len()],
    count: AtomicU64,
    sum_nanos: AtomicU64,
}

impl Histogram {
    pub fn observe(&self, elapsed: Duration) {
        let seconds = elapsed.as_secs_f64();
        for (bound, bucket) in LATENCY_BUCKETS.iter().zip(&self.buckets) {
            if seconds <= *bound {
                bucket.fetch_add(1, Ordering::Relaxed);
            }
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_nanos
            .fetch_add(elapsed.as_nanos() as u64, Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        for (bound, bucket) in LATENCY_BUCKETS.iter().zip(&self.buckets) {
            let n = bucket.load(Ordering::Relaxed);
            let _ = writeln!(out, "{name}_bucket{{le=\"{bound}\"}} {n}");
        }
        let count = self.count.load(Ordering::Relaxed);
        let sum = self.sum_nanos.load(Ordering::Relaxed) as f64 * 1e-9;
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {count}");
        let _ = writeln!(out, "{name}_sum {sum}\n{name}_count {count}");
    }
}

/// The server's counters and histograms.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Requests by (route template, method, status).
    requests: Mutex<BTreeMap<(String, String, u16), u64>>,
    /// Whole ask requests, as the server sees them.
    pub ask: Histogram,
    /// The engine's share of each ask.
    pub engine: Histogram,
}

impl Metrics {
    fn count_request(&self, route: &str, method: &str, status: u16) {
        let mut requests = self.requests.lock().expect("metrics lock");
        *requests
            .entry((route.to_owned(), method.to_owned(), status))
            .or_default() += 1;
    }

    /// The exposition text, with the trial counts read from the database and the engine calls
    /// running and waiting now.
    pub fn render(&self, trials: &[(TrialState, u64)], engine_calls: &EngineCalls) -> String {
        let mut out = String::new();
        out.push_str(
            "# HELP ubo_http_requests_total HTTP requests by route template, method and status.\n",
        );
        out.push_str("# TYPE ubo_http_requests_total counter\n");
        for ((route, method, status), n) in self.requests.lock().expect("metrics lock").iter() {
            let _ = writeln!(
                out,
                "ubo_http_requests_total{{route=\"{}\",method=\"{method}\",status=\"{status}\"}} {n}",
                escape_label(route)
            );
        }
        self.ask.render(
            &mut out,
            "ubo_ask_duration_seconds",
            "Time to answer an ask request that ran the engine.",
        );
        self.engine.render(
            &mut out,
            "ubo_engine_suggest_duration_seconds",
            "Time the engine spent on the suggestions of one ask.",
        );
        out.push_str("# HELP ubo_trials Trials over all studies by state.\n");
        out.push_str("# TYPE ubo_trials gauge\n");
        for state in TrialState::ALL {
            let n = trials
                .iter()
                .find(|(s, _)| *s == state)
                .map_or(0, |(_, n)| *n);
            let _ = writeln!(out, "ubo_trials{{state=\"{}\"}} {n}", state.as_str());
        }
        let _ = writeln!(
            out,
            "# HELP ubo_engine_calls Engine calls (fits, suggestions, best, predict) by state: \
             running (at most {MAX_RUNNING_ENGINE_CALLS} at once) or waiting to run.\n\
             # TYPE ubo_engine_calls gauge\n\
             ubo_engine_calls{{state=\"running\"}} {}\n\
             ubo_engine_calls{{state=\"waiting\"}} {}",
            engine_calls.running(),
            engine_calls.waiting()
        );
        out
    }
}

fn escape_label(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// A request method as a metrics label: the methods the API and the dashboard answer, and
/// `other` for the rest (any token is a valid method, so counting them as sent would let
/// anyone grow the metrics without bound).
fn method_label(method: &Method) -> &'static str {
    match *method {
        Method::GET => "GET",
        Method::POST => "POST",
        Method::DELETE => "DELETE",
        Method::HEAD => "HEAD",
        Method::OPTIONS => "OPTIONS",
        Method::PUT => "PUT",
        Method::PATCH => "PATCH",
        _ => "other",
    }
}

/// Middleware: counts every request under its route template (`unmatched` for unknown routes)
/// and [`method_label`].
pub async fn count_requests(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |p| p.as_str().to_owned());
    let method = method_label(request.method());
    let response = next.run(request).await;
    state
        .metrics
        .count_request(&route, method, response.status().as_u16());
    response
}
