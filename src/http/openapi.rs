//! The OpenAPI 3 document of the API, generated from the handlers and wire types (utoipa).
//! `openapi/openapi.json` holds the committed copy; `tests/openapi.rs` keeps them equal.

use utoipa::openapi::header::{Header, HeaderBuilder};
use utoipa::openapi::path::Operation;
use utoipa::openapi::schema::{ObjectBuilder, Type};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
use utoipa::openapi::{ContentBuilder, OpenApi as Document, Ref, ResponseBuilder};
use utoipa::{Modify, OpenApi};

use crate::wire;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "ubo",
        description = "Ask/tell optimisation with unscented Bayesian optimisation. Every error \
                       is an RFC 9457 problem body (application/problem+json).",
        license(name = "MIT OR Apache-2.0")
    ),
    paths(
        super::handlers::ops::healthz,
        super::handlers::ops::metrics,
        super::handlers::ops::openapi,
        super::handlers::studies::create,
        super::handlers::studies::list,
        super::handlers::studies::get,
        super::handlers::studies::progress,
        super::handlers::studies::delete,
        super::handlers::trials::ask,
        super::handlers::trials::tell,
        super::handlers::trials::heartbeat,
        super::handlers::trials::import,
        super::handlers::trials::list,
        super::handlers::trials::get,
        super::handlers::model::best,
        super::handlers::model::predict,
        super::handlers::tokens::create,
        super::handlers::tokens::list,
        super::handlers::tokens::revoke,
    ),
    components(schemas(wire::Problem, wire::FieldError)),
    modifiers(&ProblemResponses),
    tags(
        (name = "studies", description = "Studies: a search space and settings"),
        (name = "trials", description = "Ask for points, tell their outcomes"),
        (name = "model", description = "Incumbents and predictions of the model"),
        (name = "tokens", description = "API tokens (admin scope)"),
        (name = "operations", description = "Health, metrics and this document"),
    )
)]
struct ApiDoc;

/// The API's OpenAPI document.
pub fn document() -> Document {
    ApiDoc::openapi()
}

/// The document as the server serves it and the repository keeps it, with every bound the
/// server checks ([`super::schema_bounds`]): pretty JSON, one final newline.
pub fn document_json() -> String {
    let mut doc = serde_json::to_value(document()).expect("the document serialises");
    super::schema_bounds::apply(&mut doc);
    let mut text = serde_json::to_string_pretty(&doc).expect("the document serialises");
    text.push('\n');
    text
}

/// Adds the problem responses every operation can give: 400 and 422 where there is a request
/// body or query, 408 and 415 where there is a body, 404 where there is a path parameter, 401
/// on the /v1 routes, and 403, 405, 413, 500 and 503 everywhere (the Host and Origin checks
/// and the body limit come before routing); and the headers that go with them.
struct ProblemResponses;

impl Modify for ProblemResponses {
    fn modify(&self, openapi: &mut Document) {
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme(
                "bearer",
                SecurityScheme::Http(
                    HttpBuilder::new()
                        .scheme(HttpAuthScheme::Bearer)
                        .description(Some(
                            "An API token (`ubo token create`). Needed on every /v1 route once \
                             a token has been made (revoked ones count), or when the server is \
                             not on a loopback address; read scope for GETs and predict, write \
                             for ask, tell, heartbeat and import, admin for creating and \
                             deleting studies and tokens.",
                        ))
                        .build(),
                ),
            );
        for (path, item) in openapi.paths.paths.iter_mut() {
            let route = Route {
                path_params: path.matches('{').count(),
                guarded: path.starts_with("/v1/"),
                missing: if path.starts_with("/v1/tokens/") {
                    "No such token"
                } else if path.contains("{trial_id}") {
                    "No such study or trial"
                } else {
                    "No such study"
                },
            };
            let operations = [
                &mut item.get,
                &mut item.post,
                &mut item.delete,
                &mut item.put,
            ];
            for operation in operations.into_iter().flatten() {
                add_problems(operation, &route);
                if route.guarded {
                    operation.security = Some(vec![SecurityRequirement::new(
                        "bearer",
                        Vec::<String>::new(),
                    )]);
                }
            }
        }
    }
}

/// The operations that run the engine, and so may answer 503.
const ENGINE_OPERATIONS: [&str; 3] = ["ask", "best", "predict"];

/// What the problem responses of a route's operations depend on.
struct Route {
    path_params: usize,
    guarded: bool,
    /// The 404's description.
    missing: &'static str,
}

fn add_problems(operation: &mut Operation, route: &Route) {
    let takes_input = operation.request_body.is_some()
        || operation
            .parameters
            .as_ref()
            .is_some_and(|p| p.len() > route.path_params);
    let mut statuses = vec![(
        "405",
        "Method not allowed on this path (`Allow` lists those that are)",
    )];
    if takes_input || route.path_params > 0 {
        statuses.push((
            "400",
            "Malformed request: JSON syntax, path or query parameters (an unknown query \
             parameter is refused)",
        ));
    }
    statuses.push((
        "413",
        "Request body too large (any route: a Content-Length beyond the limit is refused \
         before routing)",
    ));
    if operation.request_body.is_some() {
        statuses.push((
            "408",
            "The request body did not arrive within --body-timeout (request-timeout)",
        ));
        statuses.push(("415", "Content-Type is not application/json"));
    }
    if takes_input {
        statuses.push(("422", "Invalid values; `errors` points at each"));
    }
    if route.path_params > 0 {
        statuses.push(("404", route.missing));
    }
    if route.guarded {
        statuses.push(("401", "No, unknown or revoked API token"));
        statuses.push((
            "403",
            "The token's scope is too small, or the Host or Origin is refused",
        ));
    } else {
        statuses.push(("403", "The Host or Origin is refused"));
    }
    if ENGINE_OPERATIONS.contains(&operation.operation_id.as_deref().unwrap_or_default()) {
        statuses.push((
            "503",
            "The engine ran past --engine-timeout or what its request had left of \
             --request-timeout (engine-timeout), or the server is shutting down \
             (shutting-down); no trial was stored (a model fit's completed sweeps may have \
             been: the detail says), retry. Or the request waited behind other calls past \
             --request-timeout (answer-timeout): it may still have taken effect",
        ));
    } else {
        statuses.push((
            "503",
            "Not answered within --request-timeout, after waiting behind other calls \
             (answer-timeout): it may still have taken effect",
        ));
    }
    statuses.push(("500", "Storage or engine failure"));
    for (status, description) in statuses {
        let mut response = ResponseBuilder::new().description(description);
        if let Some((name, about)) = header_of(status) {
            response = response.header(name, header(about));
        }
        let response = response
            .content(
                wire::PROBLEM_CONTENT_TYPE,
                ContentBuilder::new()
                    .schema(Some(Ref::from_schema_name("Problem")))
                    .build(),
            )
            .build();
        operation
            .responses
            .responses
            .entry(status.to_owned())
            .or_insert(response.into());
    }
}

/// The header a problem response of `status` carries.
fn header_of(status: &str) -> Option<(&'static str, &'static str)> {
    match status {
        "401" => Some((
            "WWW-Authenticate",
            "`Bearer realm=\"ubo\"` (RFC 6750): the call needs a bearer token",
        )),
        "405" => Some(("Allow", "The methods the path has")),
        _ => None,
    }
}

/// A string header described by `description`.
fn header(description: &str) -> Header {
    HeaderBuilder::new()
        .schema(Some(ObjectBuilder::new().schema_type(Type::String)))
        .description(Some(description))
        .build()
}
