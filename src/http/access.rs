//! Who may call the API from where: the `Host` a request names (against DNS rebinding, a
//! loopback server answers only to loopback names unless told otherwise) and the `Origin` a
//! browser sends (cross-origin calls are refused unless the origin is named; the server's own
//! pages are same-origin). Allowed cross-origin calls get CORS headers, preflights included.

use std::net::SocketAddr;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::error::ApiError;

/// The names a loopback server answers to by default.
const LOOPBACK_NAMES: [&str; 3] = ["localhost", "127.0.0.1", "[::1]"];

/// The access policy of one server.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Access {
    /// Host names (without port) requests may name; none: any.
    hosts: Option<Vec<String>>,
    /// Origins (`scheme://host[:port]`) that may call from a browser.
    origins: Vec<String>,
}

impl Access {
    /// The policy of a server bound to `addr`: on a loopback address, requests must name a
    /// loopback host or one of `hosts`; elsewhere, one of `hosts` or a loopback name when any
    /// hosts are given. A loopback name is always safe to answer: a page that rebinds its DNS
    /// to this machine still names its own domain, and a probe on the machine itself (a
    /// container's health check) names 127.0.0.1. Browsers may call cross-origin from
    /// `origins` only.
    pub fn new(addr: SocketAddr, hosts: &[String], origins: &[String]) -> Self {
        let mut allowed: Vec<String> = hosts.iter().map(|h| h.to_ascii_lowercase()).collect();
        if addr.ip().is_loopback() || !allowed.is_empty() {
            allowed.extend(LOOPBACK_NAMES.iter().map(|h| (*h).to_owned()));
        }
        Self {
            hosts: (!allowed.is_empty()).then_some(allowed),
            origins: origins
                .iter()
                .map(|o| o.trim_end_matches('/').to_ascii_lowercase())
                .collect(),
        }
    }

    /// Anything goes (for in-process tests and benches that talk to themselves).
    pub fn open() -> Self {
        Self::default()
    }

    /// The host name a request names, without its port.
    fn host_name(headers: &HeaderMap) -> Option<String> {
        let host = headers
            .get(header::HOST)?
            .to_str()
            .ok()?
            .to_ascii_lowercase();
        let name = match host.strip_prefix('[') {
            Some(v6) => format!("[{}]", v6.split(']').next()?),
            None => host.split(':').next()?.to_owned(),
        };
        Some(name)
    }

    fn check_host(&self, headers: &HeaderMap) -> Result<(), ApiError> {
        let Some(allowed) = &self.hosts else {
            return Ok(());
        };
        match Self::host_name(headers) {
            Some(name) if allowed.contains(&name) => Ok(()),
            name => Err(ApiError::HostNotAllowed(format!(
                "this server does not answer to the host {}; it answers to {} (start it with \
                 --allowed-host NAME to add one)",
                name.map_or("(none)".to_owned(), |n| format!("'{n}'")),
                allowed.join(", ")
            ))),
        }
    }

    /// Whether a request's `Origin` may call: same-origin (the origin's authority is the
    /// request's `Host`), or one of the named origins. Returns the origin to echo in CORS
    /// headers for an allowed cross-origin call.
    fn check_origin(&self, headers: &HeaderMap) -> Result<Option<HeaderValue>, ApiError> {
        let Some(origin) = headers.get(header::ORIGIN) else {
            return Ok(None);
        };
        let text = origin.to_str().unwrap_or("").to_ascii_lowercase();
        let authority = text.split_once("://").map(|(_, a)| a);
        let host = headers
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .map(str::to_ascii_lowercase);
        if authority.is_some() && authority == host.as_deref() {
            return Ok(None);
        }
        if self.origins.contains(&text) {
            return Ok(Some(origin.clone()));
        }
        Err(ApiError::OriginNotAllowed(format!(
            "calls from the web origin '{text}' are not allowed; start the server with \
             --cors-origin {text} to allow them"
        )))
    }
}

/// Middleware: refuses requests whose `Host` or `Origin` the policy does not allow, answers
/// CORS preflights of allowed origins, and adds CORS headers to their responses.
pub async fn guard(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let access = &state.access;
    if let Err(e) = access.check_host(request.headers()) {
        return e.into_response();
    }
    let cross_origin = match access.check_origin(request.headers()) {
        Ok(origin) => origin,
        Err(e) => return e.into_response(),
    };
    let Some(origin) = cross_origin else {
        return next.run(request).await;
    };
    let preflight = request.method() == Method::OPTIONS
        && request
            .headers()
            .contains_key(header::ACCESS_CONTROL_REQUEST_METHOD);
    let mut response = if preflight {
        let mut r = StatusCode::NO_CONTENT.into_response();
        let h = r.headers_mut();
        h.insert(
            header::ACCESS_CONTROL_ALLOW_METHODS,
            HeaderValue::from_static("GET, POST, DELETE"),
        );
        h.insert(
            header::ACCESS_CONTROL_ALLOW_HEADERS,
            HeaderValue::from_static("authorization, content-type"),
        );
        h.insert(
            header::ACCESS_CONTROL_MAX_AGE,
            HeaderValue::from_static("600"),
        );
        r
    } else {
        next.run(request).await
    };
    let h = response.headers_mut();
    h.insert(header::ACCESS_CONTROL_ALLOW_ORIGIN, origin);
    h.insert(header::VARY, HeaderValue::from_static("Origin"));
    h.insert(
        header::ACCESS_CONTROL_EXPOSE_HEADERS,
        HeaderValue::from_static("server-timing, location"),
    );
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn a_loopback_server_answers_to_loopback_names_only() {
        let a = Access::new("127.0.0.1:8080".parse().unwrap(), &[], &[]);
        for ok in [
            "localhost:8080",
            "127.0.0.1:8080",
            "[::1]:8080",
            "LOCALHOST",
        ] {
            assert!(a.check_host(&headers(&[("host", ok)])).is_ok(), "{ok}");
        }
        for bad in [
            "evil.example",
            "evil.example:8080",
            "127.0.0.1.evil.example",
        ] {
            assert!(a.check_host(&headers(&[("host", bad)])).is_err(), "{bad}");
        }
        assert!(a.check_host(&headers(&[])).is_err(), "no Host");
        let b = Access::new("127.0.0.1:8080".parse().unwrap(), &["lab-pc".into()], &[]);
        assert!(b.check_host(&headers(&[("host", "lab-pc:8080")])).is_ok());
        let open = Access::new("0.0.0.0:8080".parse().unwrap(), &[], &[]);
        assert!(open.check_host(&headers(&[("host", "anything")])).is_ok());
        // A server on every address told its public name still answers a probe on the machine
        // itself (a container's health check), and nothing else.
        let public = Access::new("0.0.0.0:8080".parse().unwrap(), &["ubo.lab".into()], &[]);
        for ok in ["ubo.lab", "127.0.0.1:8080", "localhost"] {
            assert!(public.check_host(&headers(&[("host", ok)])).is_ok(), "{ok}");
        }
        assert!(
            public
                .check_host(&headers(&[("host", "other.lab")]))
                .is_err()
        );
    }

    #[test]
    fn cross_origin_calls_need_a_named_origin() {
        let a = Access::new(
            "127.0.0.1:8080".parse().unwrap(),
            &[],
            &["http://dash.example:3000".into()],
        );
        let same = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://127.0.0.1:8080"),
        ]);
        assert_eq!(a.check_origin(&same).unwrap(), None);
        let named = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://dash.example:3000"),
        ]);
        assert!(a.check_origin(&named).unwrap().is_some());
        for bad in ["http://evil.example", "null", "http://127.0.0.1:9999"] {
            let h = headers(&[("host", "127.0.0.1:8080"), ("origin", bad)]);
            assert!(a.check_origin(&h).is_err(), "{bad}");
        }
        assert_eq!(a.check_origin(&headers(&[("host", "x")])).unwrap(), None);
    }
}
