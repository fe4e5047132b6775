//! Request extractors whose rejections are problem bodies that say what is wrong.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::{StatusCode, header, request::Parts};
use serde::de::{DeserializeOwned, IgnoredAny};
use serde_json::error::Category;

use super::AppState;
use super::error::ApiError;

/// A JSON request body (`Content-Type: application/json`), which must be a JSON object and
/// arrive within the server's body-read timeout. Syntax errors are 400 with the line and
/// column; values of the wrong type or out of range are 422 with a JSON pointer to them.
pub struct Json<T>(pub T);

impl<T: DeserializeOwned> FromRequest<AppState> for Json<T> {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &AppState) -> Result<Self, ApiError> {
        check_json_content_type(&request)?;
        let timeout = state.limits.body_read_timeout;
        let bytes = tokio::time::timeout(timeout, Bytes::from_request(request, state))
            .await
            .map_err(|_| {
                ApiError::RequestTimeout(format!(
                    "the request body did not arrive within {} s",
                    timeout.as_secs_f64()
                ))
            })?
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

/// The deepest nesting of arrays and objects a request body may have: serde_json's typed pass
/// refuses a 128th level (its recursion limit); the well-formedness pass has no limit.
pub const MAX_NESTING: usize = 127;

/// Parses a JSON document into `T`, naming the field at fault. Every request body of this API
/// is a JSON object: anything else (an array, which serde would read as a struct's fields in
/// order, a string, a number) is refused.
///
/// The document is checked to be well-formed JSON first (a pass that allocates nothing), so
/// that a 400 means the JSON itself is broken and a 422 that a value in it is wrong. serde_json
/// reports three kinds of well-formed input as syntax errors, which the typed pass turns into
/// 422s: a number, boolean or array where one of a fixed list of strings goes ("expected
/// value", which well-formed JSON cannot otherwise cause), a number beyond the range of a
/// 64-bit float, and nesting beyond [`MAX_NESTING`].
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    if first != Some(&b'{') {
        if first.is_none() {
            return Err(ApiError::MalformedJson(
                "malformed JSON: the request body is empty; send a JSON object".to_owned(),
            ));
        }
        return Err(ApiError::invalid(
            "",
            "the request body must be a JSON object ({...})",
        ));
    }
    serde_json::from_slice::<IgnoredAny>(bytes).map_err(|e| malformed(&e))?;
    let mut deserializer = serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(&mut deserializer).map_err(|e| {
        let pointer = json_pointer(e.path());
        let inner = e.into_inner();
        json_error(&pointer, &inner)
    })
}

/// The problem for an error of the typed pass over a well-formed document, at `pointer`.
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
    let message = error.to_string();
    match error.classify() {
        Category::Data => ApiError::invalid(pointer, format!("{field}{error}")),
        // serde_json refuses numbers that overflow f64 (such as 1e999) as a syntax error; they
        // are the only way JSON can spell a non-finite number.
        Category::Syntax if message.starts_with("number out of range") => ApiError::invalid(
            pointer,
            format!("number{at} is not finite (out of the range of a 64-bit float): {error}"),
        ),
        // Well-formed, but nested deeper than the typed pass reads: a bound, not broken JSON.
        Category::Syntax if message.starts_with("recursion limit exceeded") => ApiError::invalid(
            pointer,
            format!(
                "{field}arrays and objects nested deeper than {MAX_NESTING} levels, the most this \
                 API reads"
            ),
        ),
        // In a well-formed document, what serde_json says when a field that takes one of a
        // fixed list of strings gets a number, a boolean, null or an array.
        Category::Syntax if message.starts_with("expected value") => ApiError::invalid(
            pointer,
            format!(
                "{field}a value of the wrong type: this field takes one of the strings the API lists for it ({error})"
            ),
        ),
        // What the well-formedness pass lets through, such as a string that is not UTF-8.
        Category::Syntax | Category::Io | Category::Eof => malformed(error),
    }
}

/// The 400 for a document that is not well-formed JSON.
fn malformed(error: &serde_json::Error) -> ApiError {
    match error.classify() {
        Category::Eof => {
            ApiError::MalformedJson(format!("malformed JSON: unexpected end: {error}"))
        }
        _ => ApiError::MalformedJson(format!("malformed JSON: {error}")),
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

/// The request decoders under arbitrary input (proptest, a fixed number of cases per run): no
/// input panics, every refusal is a 400 or 422 problem of bounded size, and whatever decodes
/// goes through the study rules without a panic, every violation at a JSON pointer.
#[cfg(test)]
mod fuzz {
    use proptest::prelude::*;
    use serde_json::Value;

    use super::parse_json;
    use crate::app::StudyRequest;
    use crate::http::error::ApiError;
    use crate::study::{Outcome, Parameter, Space};
    use crate::wire;

    /// The field names of the API's request bodies, so that random objects hit real fields.
    const KEYS: [&str; 25] = [
        "name",
        "parameters",
        "low",
        "high",
        "strategy",
        "input_noise",
        "sigma_point_k",
        "sigma_points",
        "initial_design",
        "budget",
        "collision_penalty",
        "enabled",
        "lambda",
        "scale",
        "observation_noise",
        "hyperparameters",
        "mode",
        "particles",
        "burn_in",
        "min_separation",
        "prior_mean_depth",
        "seed",
        "outcome",
        "kind",
        "points",
    ];

    fn number() -> impl Strategy<Value = Value> {
        prop_oneof![
            any::<i64>().prop_map(Value::from),
            any::<u64>().prop_map(Value::from),
            any::<f64>()
                .prop_filter("JSON has no NaN or infinity", |f| f.is_finite())
                .prop_map(Value::from),
            prop_oneof![
                Just(0.0),
                Just(-1.0),
                Just(1e308),
                Just(-1e308),
                Just(1e200),
                Just(0.03)
            ]
            .prop_map(Value::from),
        ]
    }

    fn json() -> impl Strategy<Value = Value> {
        let leaf = prop_oneof![
            Just(Value::Null),
            any::<bool>().prop_map(Value::Bool),
            number(),
            "[ -~\u{0}\u{7f}\u{2028}é]{0,12}".prop_map(Value::String),
            prop_oneof![
                Just("ubo"),
                Just("bo"),
                Just("mcmc"),
                Just("map"),
                Just("fixed"),
                Just("quality"),
                Just("collision"),
                Just("failed"),
                Just("abandoned"),
                Just("absolute"),
                Just("clipped")
            ]
            .prop_map(|s| Value::String(s.to_owned())),
        ];
        leaf.prop_recursive(4, 48, 6, |inner| {
            prop_oneof![
                prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
                prop::collection::vec(
                    (
                        prop_oneof![
                            prop::sample::select(&KEYS[..]).prop_map(str::to_owned),
                            "[a-z]{1,3}"
                        ],
                        inner
                    ),
                    0..6
                )
                .prop_map(|kv| Value::Object(kv.into_iter().collect())),
            ]
        })
    }

    /// An object at the top, as every body of the API is.
    fn body() -> impl Strategy<Value = Value> {
        prop::collection::vec(
            (
                prop::sample::select(&KEYS[..]).prop_map(str::to_owned),
                json(),
            ),
            0..8,
        )
        .prop_map(|kv| Value::Object(kv.into_iter().collect()))
    }

    fn refused_well(e: &ApiError) {
        let problem = e.problem();
        assert!(
            matches!(problem.status, 400 | 422),
            "status {} for {problem:?}",
            problem.status
        );
        assert!(serde_json::to_vec(&problem).unwrap().len() < 64 * 1024);
    }

    fn space() -> Space {
        let p = |name: &str| Parameter {
            name: name.into(),
            low: -1.0,
            high: 1.0,
        };
        Space::new(vec![p("low"), p("name")]).unwrap()
    }

    fn decode_every_request(bytes: &[u8]) {
        match parse_json::<wire::StudyCreate>(bytes) {
            Ok(create) => {
                if let Err(violations) = StudyRequest::from(create).checked() {
                    assert!(!violations.is_empty());
                    assert!(violations.iter().all(|v| v.pointer.starts_with('/')));
                }
            }
            Err(e) => refused_well(&e),
        }
        match parse_json::<wire::TellRequest>(bytes) {
            Ok(tell) => {
                let _ = Outcome::from(tell.outcome).checked();
            }
            Err(e) => refused_well(&e),
        }
        match parse_json::<wire::ImportRequest>(bytes) {
            Ok(import) => {
                let _ = space().unit_point(&import.parameters);
                let _ = Outcome::from(import.outcome).checked();
            }
            Err(e) => refused_well(&e),
        }
        match parse_json::<wire::PredictRequest>(bytes) {
            Ok(predict) => {
                for p in &predict.points {
                    let _ = space().unit_point(p);
                }
            }
            Err(e) => refused_well(&e),
        }
        if let Err(e) = parse_json::<wire::AskRequest>(bytes) {
            refused_well(&e);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4096))]

        #[test]
        fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            decode_every_request(&bytes);
        }

        #[test]
        fn arbitrary_json_never_panics(value in prop_oneof![body(), json()]) {
            decode_every_request(&serde_json::to_vec(&value).unwrap());
        }
    }
}
