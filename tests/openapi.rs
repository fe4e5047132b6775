//! The served OpenAPI document equals the committed `openapi/openapi.json`.
//!
//! After changing the API, regenerate the file with
//! `UPDATE_OPENAPI=1 cargo test -p ubo --test openapi` and commit it.

mod common;

use common::TestServer;

const COMMITTED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json");

#[tokio::test]
async fn the_served_document_is_the_committed_one() {
    let server = TestServer::start().await;
    let response = server.get("/openapi.json").await;
    assert_eq!(response.status().as_u16(), 200);
    let served = response.text().await.unwrap();
    server.stop().await;
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(COMMITTED, &served).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(COMMITTED).unwrap_or_default();
    assert!(
        served == committed,
        "the API differs from {COMMITTED}; regenerate it with \
         `UPDATE_OPENAPI=1 cargo test -p ubo --test openapi` and commit it"
    );
}

#[test]
fn the_document_covers_every_route_and_problem_responses() {
    let doc: serde_json::Value =
        serde_json::from_str(&ubo::http::openapi::document_json()).unwrap();
    let paths = doc["paths"].as_object().unwrap();
    for path in [
        "/healthz",
        "/metrics",
        "/openapi.json",
        "/v1/studies",
        "/v1/studies/{study_id}",
        "/v1/studies/{study_id}/progress",
        "/v1/studies/{study_id}/ask",
        "/v1/studies/{study_id}/trials",
        "/v1/studies/{study_id}/trials/{trial_id}",
        "/v1/studies/{study_id}/trials/{trial_id}/tell",
        "/v1/studies/{study_id}/best",
        "/v1/studies/{study_id}/predict",
    ] {
        assert!(paths.contains_key(path), "{path} is not documented");
    }
    let tell = &doc["paths"]["/v1/studies/{study_id}/trials/{trial_id}/tell"]["post"]["responses"];
    for status in ["200", "400", "404", "409", "413", "415", "422", "500"] {
        assert!(tell[status].is_object(), "tell does not document {status}");
    }
    assert!(
        tell["422"]["content"]["application/problem+json"].is_object(),
        "{}",
        tell["422"]
    );
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    for schema in [
        "Study",
        "StudyCreate",
        "Trial",
        "Outcome",
        "Problem",
        "Best",
        "Page_Trial",
    ] {
        assert!(
            schemas.contains_key(schema),
            "schema {schema} is missing: {:?}",
            schemas.keys()
        );
    }
}
