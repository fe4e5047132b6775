//! A whole UBO study on the 1-D RKHS function driven through the API, the way a client would:
//! 5 initial points and 45 model-based ones, then the robust optimum is the unscented incumbent.

mod common;

use common::{TestServer, ok, rkhs};
use serde_json::json;
use ubo::wire::{Best, PredictResponse, TrialOrigin};

/// The robust optimum of the RKHS function under input noise sigma = 0.03 (algorithm.md).
const ROBUST_OPTIMUM: f64 = 0.0763;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ubo_finds_the_robust_optimum_of_the_rkhs_function() {
    let server = TestServer::start().await;
    let study = server
        .create_study(json!({
            "name": "rkhs",
            "parameters": [{"name": "x", "low": 0.0, "high": 1.0}],
            "strategy": "ubo",
            "input_noise": 0.03,
            "initial_design": 5,
            "budget": 50,
            "seed": 3
        }))
        .await;
    for i in 0..50 {
        let trial = server.ask(study.id, json!({})).await.trials.remove(0);
        let expected = if i < 5 {
            TrialOrigin::InitialDesign
        } else {
            TrialOrigin::Acquisition
        };
        assert_eq!(trial.origin, expected);
        let x = trial.parameters["x"];
        server
            .tell(
                study.id,
                trial.id,
                json!({"kind": "quality", "value": rkhs(x)}),
            )
            .await;
    }
    let progress = server.study(study.id).await.progress;
    assert_eq!((progress.completed, progress.budget_left), (50, Some(0)));

    let best: Best = ok(
        server.get(&format!("/v1/studies/{}/best", study.id)).await,
        200,
    )
    .await;
    let unscented = best.unscented.expect("an unscented incumbent");
    let x = unscented.parameters["x"];
    assert!(
        (x - ROBUST_OPTIMUM).abs() < 0.03,
        "UBO's incumbent {x} is not at the robust optimum {ROBUST_OPTIMUM}"
    );
    assert_eq!(unscented.target, rkhs(x));
    let observed = best.observed.expect("an observed incumbent");
    assert!(observed.value >= unscented.target);

    // The model interpolates what it observed.
    let predicted: PredictResponse = ok(
        server
            .post(
                &format!("/v1/studies/{}/predict", study.id),
                &json!({"points": [{"x": x}]}),
            )
            .await,
        200,
    )
    .await;
    let p = &predicted.predictions[0];
    assert!(
        (p.mean - rkhs(x)).abs() < 0.05,
        "mean {} at {x}, f = {}",
        p.mean,
        rkhs(x)
    );
    server.stop().await;
}
