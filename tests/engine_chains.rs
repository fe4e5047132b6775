//! The hyperparameter chains follow the posterior however the observations arrive: a model
//! read early (a `GET /best` after the fifth observation burns the chains in on five) and then
//! read on twice the data predicts as one burnt in on all of them, not as the five did.

use ubo::study::{Engine, EngineSettings, Observation, Strategy};

/// Ten observations of a smooth 2-D function at scattered points.
fn observations() -> Vec<Observation> {
    (0..10)
        .map(|i| {
            let x = vec![
                (i as f64 * 0.37 + 0.05) % 1.0,
                (i as f64 * 0.61 + 0.1) % 1.0,
            ];
            let y = (4.0 * x[0]).sin() + (3.0 * x[1]).cos();
            Observation { x, y }
        })
        .collect()
}

fn settings(seed: u64) -> EngineSettings {
    let mut s = EngineSettings::defaults(2, Strategy::Ubo, seed);
    s.initial_design = 0;
    s.prior_mean_depth = 0.0;
    s
}

/// The mixture's variances at a few points between the observations.
fn variances(engine: &mut Engine, data: &[Observation]) -> Vec<f64> {
    let points = vec![
        vec![0.5, 0.5],
        vec![0.05, 0.95],
        vec![0.9, 0.1],
        vec![0.3, 0.6],
    ];
    engine
        .predict(data, &points)
        .unwrap()
        .iter()
        .map(|p| p.std * p.std)
        .collect()
}

#[test]
fn chains_burnt_in_on_half_the_data_are_burnt_in_again() {
    let data = observations();
    let seeds = 0..24u64;
    let mut fresh = [0.0; 4];
    let mut early = [0.0; 4];
    for seed in seeds.clone() {
        let mut engine = Engine::new(2, settings(seed)).unwrap();
        for (sum, v) in fresh.iter_mut().zip(variances(&mut engine, &data)) {
            *sum += v;
        }
        let mut engine = Engine::new(2, settings(seed)).unwrap();
        engine.incumbents(&data[..5]).unwrap();
        for (sum, v) in early.iter_mut().zip(variances(&mut engine, &data)) {
            *sum += v;
        }
        assert_eq!(engine.chain_state().unwrap().burn_in.unwrap().at, 10);
    }
    // Ten particles a seed sample a wide posterior: each seed's variance varies by up to ten
    // times, their mean over 24 seeds by much less.
    for (a, b) in early.iter().zip(&fresh) {
        assert!(
            (a / b).ln().abs() < 2f64.ln(),
            "mean variance {a} against {b} for chains burnt in on all the data"
        );
    }
}

/// The slice sampler's widths are fitted to the chains at each burn-in (the first fit, and
/// each time the observations double) and kept between them, so that the sweeps between two
/// burn-ins run one kernel.
#[test]
fn slice_widths_are_fitted_at_each_burn_in_and_kept_between() {
    let data = observations();
    let mut engine = Engine::new(2, settings(3)).unwrap();
    let widths = |engine: &Engine| engine.chain_state().unwrap().slice_widths.clone().unwrap();
    engine.incumbents(&data[..4]).unwrap();
    let first = widths(&engine);
    assert_eq!(first.len(), 3);
    assert!(first.iter().all(|w| w.is_finite() && *w > 0.0), "{first:?}");
    engine.incumbents(&data[..6]).unwrap();
    assert_eq!(
        widths(&engine),
        first,
        "kept while the data have not doubled"
    );
    engine.incumbents(&data[..8]).unwrap();
    assert_ne!(widths(&engine), first, "fitted again at the burn-in on 8");
}
