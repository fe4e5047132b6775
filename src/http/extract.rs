//! Request extractors whose rejections are problem bodies that say what is wrong.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::{StatusCode, header, request::Parts};
use serde::de::DeserializeOwned;
use serde_json::error::Category;

use super::error::ApiError;

/// A JSON request body (`Content-Type: application/json`). Syntax errors are 400 with the line
/// and column; values of the wrong type or out of range are 422 with a JSON pointer to them.
pub struct Json<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for Json<T> {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        check_json_content_type(&request)?;
        let bytes =
            Bytes::from_request(request, state)
                .await
                .map_err(|rejection| match rejection.status() {
                    StatusCode::PAYLOAD_TOO_LARGE => ApiError::PayloadTooLarge {
                        limit: super::BODY_LIMIT,
                    },
                    _ => ApiError::BadRequest(rejection.body_text()),
                })?;
        parse_json(&bytes).map(Json)
    }
}

fn check_json_content_type(request: &Request) -> Result<(), ApiError> {
    let content_type = request
        .headers()
        .get(header::CONTENT_TYPE)
        .map(|v| v.to_str().unwrap_or("(not text)"));
    let Some(content_type) = content_type else {
        return Err(ApiError::UnsupportedMediaType(
            "the request has no Content-Type; send the body as application/json".to_owned(),
        ));
    };
    let essence = content_type.split(';').next().unwrap_or("").trim();
    if essence.eq_ignore_ascii_case("application/json") {
        Ok(())
    } else {
        Err(ApiError::UnsupportedMediaType(format!(
            "Content-Type is {content_type}; send the body as application/json"
        )))
    }
}

/// Parses a JSON document into `T`, naming the field at fault.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut deserializer = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut deserializer).map_err(|e| {
        let pointer = json_pointer(e.path());
        let inner = e.into_inner();
        json_error(&pointer, &inner)
    })?;
    deserializer
        .end()
        .map_err(|e| ApiError::MalformedJson(format!("malformed JSON: {e}")))?;
    Ok(value)
}

fn json_error(pointer: &str, error: &serde_json::Error) -> ApiError {
    let at = if pointer.is_empty() {
        String::new()
    } else {
        format!(" at {pointer}")
    };
    let field = if pointer.is_empty() {
        String::new()
    } else {
        format!("{pointer}: ")
    };
    match error.classify() {
        Category::Data => ApiError::invalid(pointer, format!("{field}{error}")),
        // serde_json refuses numbers that overflow f64 (such as 1e999) as a syntax error; they
        // are the only way JSON can spell a non-finite number.
        Category::Syntax if error.to_string().starts_with("number out of range") => {
            ApiError::invalid(
                pointer,
                format!("number{at} is not finite (out of the range of a 64-bit float): {error}"),
            )
        }
        Category::Syntax | Category::Io => {
            ApiError::MalformedJson(format!("malformed JSON: {error}"))
        }
        Category::Eof => {
            ApiError::MalformedJson(format!("malformed JSON: unexpected end: {error}"))
        }
    }
}

/// The path serde_path_to_error reports, as an RFC 6901 JSON pointer.
fn json_pointer(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    path.iter()
        .filter_map(|segment| match segment {
            Segment::Seq { index } => Some(index.to_string()),
            Segment::Map { key } => Some(key.replace('~', "~0").replace('/', "~1")),
            Segment::Enum { .. } | Segment::Unknown => None,
        })
        .map(|s| format!("/{s}"))
        .collect()
}

/// Path parameters; a malformed one is a 400 naming it.
pub struct Path<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> FromRequestParts<S> for Path<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        axum::extract::Path::<T>::from_request_parts(parts, state)
            .await
            .map(|p| Path(p.0))
            .map_err(|rejection| ApiError::BadRequest(rejection.body_text()))
    }
}

/// Query parameters; a malformed or unknown one is a 400 naming it.
pub struct Query<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        axum::extract::Query::<T>::from_request_parts(parts, state)
            .await
            .map(|q| Query(q.0))
            .map_err(|rejection| ApiError::BadRequest(rejection.body_text()))
    }
}
