//! Every bound the server checks, written into the OpenAPI document from the same constants
//! the checks use, so that a client generated from the document sends what the server takes.
//! `tests/openapi_bounds.rs` compares them with the server's answers.

use serde_json::{Value, json};

use crate::app::{MAX_ASK, MAX_METADATA_BYTES, MAX_PREDICT};
use crate::study::counts::MAX_TRIALS;
use crate::study::lease::MAX_LEASE_SECONDS;
use crate::study::outcome::MAX_QUALITY;
use crate::study::settings::bounds;
use crate::study::space::{MAX_NAME, Space};
use crate::study::text::{MAX_CLIENT_ID, MAX_TEXT};

use super::paging::MAX_LIMIT;

/// Text without control characters (Unicode category Cc) and not blank: what
/// [`crate::study::text::check`] accepts.
pub const TEXT_PATTERN: &str = "^[^\\u0000-\\u001F\\u007F-\\u009F]*[^\\s\\u0000-\\u001F\\u007F-\\u009F][^\\u0000-\\u001F\\u007F-\\u009F]*$";

/// Merges `constraint` into the schema at `path` (object keys and array indices below
/// `components.schemas`), which must exist.
fn constrain(doc: &mut Value, path: &[&str], constraint: Value) {
    let mut node = &mut doc["components"]["schemas"];
    for key in path {
        node = match key.parse::<usize>() {
            Ok(i) => &mut node[i],
            Err(_) => &mut node[*key],
        };
    }
    assert!(node.is_object(), "no schema at {path:?}");
    for (k, v) in constraint.as_object().expect("an object").clone() {
        node[k] = v;
    }
}

/// Text of 1 to `max` characters without control characters.
fn text(max: usize) -> Value {
    json!({"minLength": 1, "maxLength": max, "pattern": TEXT_PATTERN})
}

/// Writes the bounds into `doc`, an OpenAPI document as JSON.
pub fn apply(doc: &mut Value) {
    let c = |doc: &mut Value, path: &[&str], v: Value| constrain(doc, path, v);
    let dims = Space::MAX_DIMENSIONS;

    c(doc, &["StudyCreate", "properties", "name"], text(MAX_TEXT));
    c(doc, &["TokenCreate", "properties", "name"], text(MAX_TEXT));
    c(
        doc,
        &["StudyCreate", "properties", "parameters"],
        json!({"minItems": 1, "maxItems": dims}),
    );
    c(
        doc,
        &["ParameterSpec", "properties", "name"],
        text(MAX_NAME),
    );
    c(
        doc,
        &["StudyCreate", "properties", "initial_design"],
        json!({"minimum": 0, "maximum": bounds::INITIAL_DESIGN}),
    );
    c(
        doc,
        &["StudyCreate", "properties", "budget"],
        json!({"minimum": 0, "maximum": MAX_TRIALS}),
    );
    c(
        doc,
        &["StudyCreate", "properties", "sigma_point_k"],
        json!({"minimum": 0.0, "maximum": bounds::SIGMA_POINT_K}),
    );
    c(
        doc,
        &["StudyCreate", "properties", "observation_noise"],
        json!({"exclusiveMinimum": 0.0, "maximum": bounds::OBSERVATION_NOISE}),
    );
    c(
        doc,
        &["StudyCreate", "properties", "min_separation"],
        json!({"minimum": 0.0, "maximum": bounds::MIN_SEPARATION}),
    );
    c(
        doc,
        &["StudyCreate", "properties", "stagnation_jump"],
        json!({"minimum": 0, "maximum": bounds::STAGNATION_JUMP}),
    );
    c(
        doc,
        &["StudyCreate", "properties", "prior_mean_depth"],
        json!({"minimum": 0.0, "maximum": bounds::PRIOR_MEAN_DEPTH}),
    );
    let lease = json!({"minimum": 1, "maximum": MAX_LEASE_SECONDS});
    c(
        doc,
        &["StudyCreate", "properties", "lease_seconds"],
        lease.clone(),
    );
    c(
        doc,
        &["StudySettings", "properties", "lease_seconds"],
        lease,
    );
    let seed = json!({"format": "uint64", "minimum": 0, "maximum": u64::MAX});
    c(doc, &["StudyCreate", "properties", "seed"], seed.clone());
    c(doc, &["StudySettings", "properties", "seed"], seed);
    c(
        doc,
        &["StudyCreate", "properties", "metadata"],
        json!({
            "type": ["object", "null"],
            "description": format!(
                "Free-form labels: a JSON object of at most {MAX_METADATA_BYTES} bytes as compact JSON."
            ),
        }),
    );

    let noise = json!({"minimum": 0.0, "maximum": bounds::INPUT_NOISE});
    c(doc, &["InputNoise", "oneOf", "0"], noise.clone());
    c(
        doc,
        &["InputNoise", "oneOf", "1"],
        json!({"minItems": 1, "maxItems": dims}),
    );
    c(doc, &["InputNoise", "oneOf", "1", "items"], noise);
    c(
        doc,
        &["CollisionPenalty", "properties", "lambda"],
        json!({"minimum": 0.0, "maximum": bounds::LAMBDA}),
    );
    let mcmc = ["Hyperparameters", "oneOf", "0", "properties"];
    c(
        doc,
        &[&mcmc[..], &["particles"]].concat(),
        json!({"minimum": 1, "maximum": bounds::PARTICLES}),
    );
    c(
        doc,
        &[&mcmc[..], &["burn_in"]].concat(),
        json!({"minimum": 0, "maximum": bounds::BURN_IN}),
    );
    c(
        doc,
        &[&mcmc[..], &["sweeps"]].concat(),
        json!({"minimum": 0, "maximum": bounds::SWEEPS}),
    );
    let fixed = ["Hyperparameters", "oneOf", "2", "properties"];
    let (lo, hi) = bounds::LENGTH_SCALE;
    c(
        doc,
        &[&fixed[..], &["length_scales"]].concat(),
        json!({"minItems": 1, "maxItems": dims}),
    );
    c(
        doc,
        &[&fixed[..], &["length_scales", "items"]].concat(),
        json!({"minimum": lo, "maximum": hi}),
    );
    let (lo, hi) = bounds::SIGNAL_VARIANCE;
    c(
        doc,
        &[&fixed[..], &["signal_variance"]].concat(),
        json!({"minimum": lo, "maximum": hi}),
    );

    c(
        doc,
        &["Outcome", "oneOf", "0", "properties", "value"],
        json!({"minimum": -MAX_QUALITY, "maximum": MAX_QUALITY}),
    );
    c(
        doc,
        &["Outcome", "oneOf", "1", "properties", "contacts"],
        json!({"format": "int64", "minimum": 0, "maximum": u32::MAX}),
    );
    c(
        doc,
        &["Outcome", "oneOf", "2", "properties", "reason"],
        json!({"maxLength": MAX_TEXT}),
    );
    // Unknown fields are refused (serde's deny_unknown_fields) in every variant.
    for schema in ["Outcome", "Hyperparameters"] {
        let variants = doc["components"]["schemas"][schema]["oneOf"]
            .as_array()
            .map_or(0, Vec::len);
        for i in 0..variants {
            c(
                doc,
                &[schema, "oneOf", &i.to_string()],
                json!({"additionalProperties": false}),
            );
        }
    }

    c(
        doc,
        &["AskRequest", "properties", "count"],
        json!({"minimum": 1, "maximum": MAX_ASK}),
    );
    c(
        doc,
        &["AskRequest", "properties", "client_id"],
        text(MAX_CLIENT_ID),
    );
    c(
        doc,
        &["PredictRequest", "properties", "points"],
        json!({"minItems": 1, "maxItems": MAX_PREDICT}),
    );

    // Paging parameters of the list routes.
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for item in paths.values_mut() {
        // `get_mut`, not indexing: indexing a missing key would insert it.
        let Some(parameters) = item
            .get_mut("get")
            .and_then(|get| get.get_mut("parameters"))
            .and_then(Value::as_array_mut)
        else {
            continue;
        };
        for p in parameters {
            match p["name"].as_str() {
                Some("limit") => {
                    p["schema"]["minimum"] = json!(1);
                    p["schema"]["maximum"] = json!(MAX_LIMIT);
                }
                Some("offset") => p["schema"]["maximum"] = json!(i64::MAX),
                _ => {}
            }
        }
    }
}
