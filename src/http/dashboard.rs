//! The browser dashboard: the studies list (`GET /`) and a study's page (`GET /studies/{id}`),
//! one HTML shell for both, and its ES modules and stylesheet under `GET /assets/{file}`.
//! Every file is compiled into the binary (nothing is fetched at run time); the pages call only
//! the public `/v1` API, same-origin, with the viewer's own token. These routes need no token:
//! the files hold no study data.

use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, Method, Uri, header};
use axum::response::{IntoResponse, Response};

use super::error::ApiError;

/// Scripts, styles and data come from this server only; nothing inline, no framing.
const CSP: &str = "default-src 'self'; img-src 'self' data:; style-src 'self'; \
                   script-src 'self'; frame-ancestors 'none'";

/// The files are not fingerprinted, so browsers revalidate them on every load (a cheap 304
/// through the ETag) and a new server never runs with old modules.
const CACHE: &str = "no-cache";

const HTML: &str = "text/html; charset=utf-8";
const JS: &str = "text/javascript; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";

/// One embedded file.
struct Asset {
    name: &'static str,
    content_type: &'static str,
    body: &'static str,
}

macro_rules! asset {
    ($name:literal, $type:expr) => {
        Asset {
            name: $name,
            content_type: $type,
            body: include_str!(concat!("dashboard/", $name)),
        }
    };
}

/// The page shell both pages share.
const INDEX: Asset = asset!("index.html", HTML);

/// What `/assets/{file}` serves.
const ASSETS: &[Asset] = &[
    asset!("dashboard.css", CSS),
    asset!("dashboard.js", JS),
    asset!("api.js", JS),
    asset!("format.js", JS),
    asset!("studies.js", JS),
    asset!("study.js", JS),
    asset!("convergence.js", JS),
    asset!("table.js", JS),
    asset!("slice.js", JS),
];

/// FNV-1a of a file, for its ETag.
const fn fnv1a(bytes: &[u8]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325_u64;
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(0x0100_0000_01b3);
        i += 1;
    }
    hash
}

/// `asset` with its headers, or a bodiless 304 when the browser's copy is current.
fn serve(asset: &Asset, request: &HeaderMap) -> Response {
    let etag = format!("\"{:016x}\"", fnv1a(asset.body.as_bytes()));
    let fresh = request
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*"));
    let mut response = if fresh {
        axum::http::StatusCode::NOT_MODIFIED.into_response()
    } else {
        ([(header::CONTENT_TYPE, asset.content_type)], asset.body).into_response()
    };
    let h = response.headers_mut();
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(CACHE));
    h.insert(
        header::ETAG,
        HeaderValue::from_str(&etag).expect("hex is a header value"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    response
}

fn not_found(method: &Method, uri: &Uri) -> Response {
    ApiError::RouteNotFound {
        method: method.to_string(),
        path: uri.path().to_owned(),
    }
    .into_response()
}

/// `GET /`: the studies list.
pub async fn index(headers: HeaderMap) -> Response {
    serve(&INDEX, &headers)
}

/// `GET /studies/{id}`: a study's page (the shell; the script reads the id from the path).
/// Anything but a study id is the usual 404.
pub async fn study(
    Path(id): Path<String>,
    method: Method,
    uri: Uri,
    headers: HeaderMap,
) -> Response {
    if id.is_empty() || id.len() > 19 || !id.bytes().all(|b| b.is_ascii_digit()) {
        return not_found(&method, &uri);
    }
    serve(&INDEX, &headers)
}

/// `GET /assets/{file}`: one embedded script or stylesheet; an unknown name is the usual 404.
pub async fn asset(
    Path(file): Path<String>,
    method: Method,
    uri: Uri,
    headers: HeaderMap,
) -> Response {
    match ASSETS.iter().find(|a| a.name == file) {
        Some(a) => serve(a, &headers),
        None => not_found(&method, &uri),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `/assets/...` names a text refers to, and the `./x.js` modules it imports.
    fn references(text: &str) -> Vec<String> {
        let mut names = Vec::new();
        for (prefix, end) in [("\"/assets/", '"'), ("from \"./", '"')] {
            for part in text.split(prefix).skip(1) {
                names.push(part.split(end).next().unwrap().to_owned());
            }
        }
        names
    }

    #[test]
    fn every_referenced_file_is_embedded() {
        let mut seen = 0;
        for file in std::iter::once(&INDEX).chain(ASSETS) {
            for name in references(file.body) {
                assert!(
                    ASSETS.iter().any(|a| a.name == name),
                    "{} refers to {name}, which is not embedded",
                    file.name
                );
                seen += 1;
            }
        }
        assert!(seen >= ASSETS.len(), "only {seen} references found");
    }

    #[test]
    fn the_shell_has_nothing_inline_the_policy_would_block() {
        let html = INDEX.body;
        assert!(!html.contains("style="), "an inline style attribute");
        assert!(!html.contains("<style"), "an inline stylesheet");
        let handler = html.split(" on").skip(1).any(|rest| {
            let name: String = rest.chars().take_while(char::is_ascii_lowercase).collect();
            !name.is_empty() && rest[name.len()..].starts_with('=')
        });
        assert!(!handler, "an inline event handler");
        for script in html.split("<script").skip(1) {
            let (open, rest) = script.split_once('>').unwrap();
            assert!(open.contains("src="), "an inline script");
            assert!(rest.starts_with("</script>"), "a script with a body");
        }
    }

    #[test]
    fn a_current_copy_gets_a_304() {
        let first = serve(&ASSETS[0], &HeaderMap::new());
        assert_eq!(first.status(), 200);
        let etag = first.headers()[header::ETAG].clone();
        let mut again = HeaderMap::new();
        again.insert(header::IF_NONE_MATCH, etag);
        assert_eq!(serve(&ASSETS[0], &again).status(), 304);
    }
}
