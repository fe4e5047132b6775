//! The OpenAPI document states every bound the server checks: for each bounded field, a value
//! just past the bound gets a 422 pointing at the field, and the document's schema for that
//! field excludes the value; the value at the bound is accepted by both.

mod common;

use common::TestServer;
use serde_json::{Value, json};

/// The schema that describes `instance` at `path` (object keys and array indices), starting at
/// `schema` and following `$ref`s, the `oneOf` variant the instance matches (by its `kind` or
/// `mode` tag, or by JSON type), `properties` and `items`.
fn schema_at<'a>(
    doc: &'a Value,
    mut schema: &'a Value,
    instance: &Value,
    path: &[&str],
) -> &'a Value {
    loop {
        if let Some(r) = schema["$ref"].as_str() {
            let name = r.rsplit('/').next().unwrap();
            schema = &doc["components"]["schemas"][name];
            continue;
        }
        if let Some(variants) = schema["oneOf"].as_array() {
            schema = variants
                .iter()
                .find(|v| variant_matches(v, instance))
                .unwrap_or_else(|| panic!("no variant of {schema} for {instance}"));
            continue;
        }
        break;
    }
    let Some((first, rest)) = path.split_first() else {
        return schema;
    };
    match first.parse::<usize>() {
        Ok(i) => schema_at(doc, &schema["items"], &instance[i], rest),
        Err(_) => schema_at(doc, &schema["properties"][*first], &instance[*first], rest),
    }
}

fn variant_matches(variant: &Value, instance: &Value) -> bool {
    for tag in ["kind", "mode"] {
        if let Some(allowed) = variant["properties"][tag]["enum"].as_array() {
            return allowed.contains(&instance[tag]);
        }
    }
    let types = match &variant["type"] {
        Value::String(t) => vec![t.clone()],
        Value::Array(ts) => ts
            .iter()
            .filter_map(|t| t.as_str().map(str::to_owned))
            .collect(),
        _ => return true,
    };
    let kind = match instance {
        Value::Number(_) => "number",
        Value::Array(_) => "array",
        Value::String(_) => "string",
        Value::Object(_) => "object",
        _ => "null",
    };
    types
        .iter()
        .any(|t| t == kind || (t == "integer" && kind == "number"))
}

/// Whether `value` breaks a numeric, length or size bound of `schema`.
fn breaks(schema: &Value, value: &Value) -> bool {
    let n = |k: &str| schema[k].as_f64();
    if let Some(x) = value.as_f64() {
        return n("minimum").is_some_and(|m| x < m)
            || n("maximum").is_some_and(|m| x > m)
            || n("exclusiveMinimum").is_some_and(|m| x <= m);
    }
    let size = match value {
        Value::String(s) => Some((s.chars().count(), "Length")),
        Value::Array(a) => Some((a.len(), "Items")),
        _ => None,
    };
    size.is_some_and(|(len, what)| {
        n(&format!("min{what}")).is_some_and(|m| (len as f64) < m)
            || n(&format!("max{what}")).is_some_and(|m| (len as f64) > m)
    })
}

/// Sets `value` at `path` in `body`.
fn set(body: &mut Value, path: &[&str], value: Value) {
    let mut node = body;
    for key in path {
        node = match key.parse::<usize>() {
            Ok(i) => &mut node[i],
            Err(_) => &mut node[*key],
        };
    }
    *node = value;
}

struct Case {
    /// Where in the request the value goes, and the pointer the server names.
    path: &'static [&'static str],
    pointer: &'static str,
    bad: Value,
    good: Value,
    /// The request body the value goes into.
    base: Value,
}

fn base_study() -> Value {
    json!({"name": "bounds", "parameters": [{"name": "x", "low": 0, "high": 1}], "initial_design": 1})
}

fn with(mut base: Value, path: &[&str], value: Value) -> Value {
    set(&mut base, path, value);
    base
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bound_the_server_checks_is_in_the_document() {
    let server = TestServer::start().await;
    let doc: Value = serde_json::from_str(&ubo::http::openapi::document_json()).unwrap();
    let create = &doc["components"]["schemas"]["StudyCreate"];
    let s = base_study;
    let mcmc = || with(s(), &["hyperparameters"], json!({"mode": "mcmc"}));
    let fixed = || {
        with(
            s(),
            &["hyperparameters"],
            json!({"mode": "fixed", "length_scales": [0.2], "signal_variance": 1.0}),
        )
    };
    let params = |n: usize| {
        Value::Array(
            (0..n)
                .map(|i| json!({"name": format!("p{i}"), "low": 0, "high": 1}))
                .collect(),
        )
    };
    let case = |path, pointer, bad, good, base| Case {
        path,
        pointer,
        bad,
        good,
        base,
    };
    let cases = vec![
        case(
            &["name"],
            "/name",
            json!("n".repeat(1001)),
            json!("n".repeat(1000)),
            s(),
        ),
        case(&["parameters"], "/parameters", params(17), params(16), s()),
        case(&["parameters"], "/parameters", params(0), params(1), s()),
        case(
            &["parameters", "0", "name"],
            "/parameters/0/name",
            json!("n".repeat(129)),
            json!("n".repeat(128)),
            s(),
        ),
        case(
            &["initial_design"],
            "/initial_design",
            json!(1001),
            json!(1000),
            s(),
        ),
        case(&["budget"], "/budget", json!(1001), json!(1000), s()),
        case(
            &["sigma_point_k"],
            "/sigma_point_k",
            json!(100.5),
            json!(100.0),
            s(),
        ),
        case(
            &["input_noise"],
            "/input_noise",
            json!(1.5),
            json!(1.0),
            s(),
        ),
        case(
            &["input_noise"],
            "/input_noise",
            json!([-0.1]),
            json!([0.0]),
            s(),
        ),
        case(
            &["observation_noise"],
            "/observation_noise",
            json!(0.0),
            json!(1e-300),
            s(),
        ),
        case(
            &["observation_noise"],
            "/observation_noise",
            json!(2e100),
            json!(1e100),
            s(),
        ),
        case(
            &["collision_penalty"],
            "/collision_penalty/lambda",
            json!({"lambda": 101.0}),
            json!({"lambda": 100.0}),
            s(),
        ),
        case(
            &["min_separation"],
            "/min_separation",
            json!(10.5),
            json!(10.0),
            s(),
        ),
        case(
            &["stagnation_jump"],
            "/stagnation_jump",
            json!(1001),
            json!(1000),
            s(),
        ),
        case(
            &["prior_mean_depth"],
            "/prior_mean_depth",
            json!(10.5),
            json!(10.0),
            s(),
        ),
        case(
            &["prior_mean_depth"],
            "/prior_mean_depth",
            json!(-0.5),
            json!(0.0),
            s(),
        ),
        case(
            &["hyperparameters", "particles"],
            "/hyperparameters/particles",
            json!(65),
            json!(64),
            mcmc(),
        ),
        case(
            &["hyperparameters", "particles"],
            "/hyperparameters/particles",
            json!(0),
            json!(1),
            mcmc(),
        ),
        case(
            &["hyperparameters", "burn_in"],
            "/hyperparameters/burn_in",
            json!(2001),
            json!(2000),
            mcmc(),
        ),
        case(
            &["hyperparameters", "sweeps"],
            "/hyperparameters/sweeps",
            json!(101),
            json!(100),
            mcmc(),
        ),
        case(
            &["hyperparameters", "length_scales"],
            "/hyperparameters/length_scales",
            json!([1e-4]),
            json!([1e-3]),
            fixed(),
        ),
        case(
            &["hyperparameters", "signal_variance"],
            "/hyperparameters/signal_variance",
            json!(1e7),
            json!(1e6),
            fixed(),
        ),
    ];
    let mut checked = 0;
    for c in &cases {
        // The document: the bad value breaks a bound of the field's schema, the good one none.
        let bad_body = with(c.base.clone(), c.path, c.bad.clone());
        let good_body = with(c.base.clone(), c.path, c.good.clone());
        let leaf = |body: &Value, value: &Value| -> bool {
            // The field itself, or (for arrays of numbers and penalty objects) its items and
            // members as well.
            let schema = schema_at(&doc, create, body, c.path);
            let mut broken = breaks(schema, value);
            if let Value::Array(items) = value {
                let mut path = c.path.to_vec();
                path.push("0");
                if !items.is_empty() && items[0].is_number() {
                    broken |= breaks(schema_at(&doc, create, body, &path), &items[0]);
                }
            }
            if let Value::Object(members) = value {
                for (k, v) in members {
                    let mut path = c.path.to_vec();
                    path.push(k);
                    broken |= breaks(schema_at(&doc, create, body, &path), v);
                }
            }
            broken
        };
        assert!(
            leaf(&bad_body, &c.bad),
            "the document allows {} = {}",
            c.pointer,
            c.bad
        );
        assert!(
            !leaf(&good_body, &c.good),
            "the document refuses {} = {}",
            c.pointer,
            c.good
        );
        // The server agrees.
        let refused = server.post("/v1/studies", &bad_body).await;
        assert_eq!(refused.status().as_u16(), 422, "{} = {}", c.pointer, c.bad);
        let problem: ubo::wire::Problem = refused.json().await.unwrap();
        assert!(
            problem.errors.iter().any(|e| e.pointer == c.pointer),
            "{}: {:?}",
            c.pointer,
            problem.errors
        );
        let accepted = server.post("/v1/studies", &good_body).await;
        assert_eq!(
            accepted.status().as_u16(),
            201,
            "{} = {}: {}",
            c.pointer,
            c.good,
            accepted.text().await.unwrap()
        );
        checked += 1;
    }
    assert_eq!(checked, cases.len());

    // Bodies of the other routes.
    let study = server.create_study(s()).await;
    let schemas = &doc["components"]["schemas"];
    let ask = &schemas["AskRequest"];
    for (body, pointer, field, value) in [
        (json!({"count": 65}), "/count", "count", json!(65)),
        (json!({"count": 0}), "/count", "count", json!(0)),
        (
            json!({"client_id": "c".repeat(1001)}),
            "/client_id",
            "client_id",
            json!("c".repeat(1001)),
        ),
    ] {
        assert!(
            breaks(&ask["properties"][field], &value),
            "the document allows {pointer}"
        );
        let r = server
            .post(&format!("/v1/studies/{}/ask", study.id), &body)
            .await;
        assert_eq!(r.status().as_u16(), 422, "{pointer}");
    }
    let points: Vec<Value> = (0..1001).map(|_| json!({"x": 0.5})).collect();
    assert!(breaks(
        &schemas["PredictRequest"]["properties"]["points"],
        &json!(points)
    ));
    let r = server
        .post(
            &format!("/v1/studies/{}/predict", study.id),
            &json!({"points": points}),
        )
        .await;
    assert_eq!(r.status().as_u16(), 422);
    let outcome = schemas["Outcome"]["oneOf"].as_array().unwrap();
    assert!(breaks(&outcome[0]["properties"]["value"], &json!(2e100)));
    assert!(breaks(
        &outcome[2]["properties"]["reason"],
        &json!("r".repeat(1001))
    ));
    let trial = server.ask(study.id, json!({})).await.trials.remove(0);
    let tell = format!("/v1/studies/{}/trials/{}/tell", study.id, trial.id);
    for outcome in [
        json!({"kind": "quality", "value": 2e100}),
        json!({"kind": "failed", "reason": "r".repeat(1001)}),
    ] {
        let r = server.post(&tell, &json!({"outcome": outcome})).await;
        assert_eq!(r.status().as_u16(), 422, "{outcome}");
    }
    // The paging parameters.
    let list = doc["paths"]["/v1/studies"]["get"]["parameters"]
        .as_array()
        .unwrap();
    let limit = list.iter().find(|p| p["name"] == "limit").unwrap();
    assert!(breaks(&limit["schema"], &json!(1001)) && breaks(&limit["schema"], &json!(0)));
    assert!(!breaks(&limit["schema"], &json!(1000)));
    for l in [0, 1001] {
        let r = server.get(&format!("/v1/studies?limit={l}")).await;
        assert_eq!(r.status().as_u16(), 422, "limit={l}");
    }
    // Unknown fields are refused, and the document says so, in every outcome variant.
    assert!(
        outcome
            .iter()
            .all(|v| v["additionalProperties"] == json!(false))
    );
    let r = server
        .post(
            &tell,
            &json!({"outcome": {"kind": "abandoned", "why": "x"}}),
        )
        .await;
    assert_eq!(r.status().as_u16(), 422);
    // A token's name (both refused, so no token is made and the server stays open).
    let token_name = &schemas["TokenCreate"]["properties"]["name"];
    for name in [String::new(), "n".repeat(1001)] {
        assert!(
            breaks(token_name, &json!(name)),
            "the document allows {name:?}"
        );
        let r = server
            .post("/v1/tokens", &json!({"name": name, "scope": "read"}))
            .await;
        assert_eq!(r.status().as_u16(), 422, "token name {name:?}");
    }
    assert!(!breaks(token_name, &json!("n".repeat(1000))));
    server.stop().await;
}
