//! The engine's contract with storage: same inputs, same bits; a restored chain continues exactly;
//! batches and pending points never repeat a point.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use ubo::study::engine::AskContext;
use ubo::study::engine::ChainState;
use ubo::study::{Engine, EngineSettings, Observation, Strategy, Suggestion};

fn observations(n: usize) -> Vec<Observation> {
    (0..n)
        .map(|i| {
            let x = vec![(i as f64 * 0.37) % 1.0, (i as f64 * 0.61) % 1.0];
            let y = (6.0 * x[0]).sin() + (4.0 * x[1]).cos() * x[0];
            Observation { x, y }
        })
        .collect()
}

fn settings(seed: u64) -> EngineSettings {
    let mut s = EngineSettings::paper(2, Strategy::Ubo, seed);
    s.initial_design = 4;
    s
}

/// A fresh engine's last batch of two and its chain state after the data grew one observation
/// at a time, as a study's do, from `first` observations to all of `data`.
fn grown(
    settings: EngineSettings,
    data: &[Observation],
    first: usize,
) -> (Vec<Suggestion>, Option<ChainState>) {
    let mut engine = Engine::new(2, settings).unwrap();
    let mut last = Vec::new();
    for n in first..=data.len() {
        last = engine
            .suggest(&AskContext::new(n, &data[..n], &[]), 2)
            .unwrap();
    }
    (last, engine.chain_state().cloned())
}

#[test]
fn same_seed_settings_and_observations_give_the_same_bits() {
    let data = observations(12);
    let run = || grown(settings(9), &data, 6);
    let (a, chain_a) = run();
    let (b, chain_b) = run();
    assert_eq!(a, b);
    assert_eq!(chain_a, chain_b);
    let other = Engine::new(2, settings(10))
        .unwrap()
        .suggest(&AskContext::new(12, &data, &[]), 1)
        .unwrap();
    assert_ne!(other[0].x, a[0].x, "another seed gives another suggestion");
}

#[test]
fn a_restored_chain_continues_exactly() {
    let data = observations(14);
    let mut original = Engine::new(2, settings(3)).unwrap();
    original
        .suggest(&AskContext::new(10, &data[..10], &[]), 1)
        .unwrap();
    let saved: ChainState = original.chain_state().cloned().unwrap();
    let json = serde_json::to_string(&saved).unwrap();

    let restored_chain: ChainState = serde_json::from_str(&json).unwrap();
    let mut restored = Engine::restore(2, settings(3), Some(restored_chain)).unwrap();
    assert_eq!(
        original
            .suggest(&AskContext::new(10, &data[..10], &[]), 1)
            .unwrap(),
        restored
            .suggest(&AskContext::new(10, &data[..10], &[]), 1)
            .unwrap()
    );
    assert_eq!(
        original
            .suggest(&AskContext::new(14, &data, &[]), 1)
            .unwrap(),
        restored
            .suggest(&AskContext::new(14, &data, &[]), 1)
            .unwrap()
    );
}

#[test]
fn batches_and_pending_points_are_distinct() {
    let data = observations(10);
    let mut engine = Engine::new(2, settings(5)).unwrap();
    let first = engine.suggest(&AskContext::new(10, &data, &[]), 4).unwrap();
    let mut all: Vec<Vec<f64>> = first.iter().map(|s| s.x.clone()).collect();
    let second = engine
        .suggest(&AskContext::new(14, &data, &all), 4)
        .unwrap();
    all.extend(second.iter().map(|s| s.x.clone()));
    for i in 0..all.len() {
        for j in 0..i {
            let d: f64 = all[i]
                .iter()
                .zip(&all[j])
                .map(|(a, b)| (a - b).powi(2))
                .sum();
            assert!(d.sqrt() > 1e-6, "points {i} and {j} coincide: {:?}", all[i]);
        }
    }
}

#[test]
fn the_initial_design_comes_first_then_the_model() {
    use ubo::study::engine::Origin;
    let mut engine = Engine::new(2, settings(1)).unwrap();
    let design = engine.initial_design().to_vec();
    let s = engine.suggest(&AskContext::new(0, &[], &[]), 5).unwrap();
    for (i, sug) in s.iter().take(4).enumerate() {
        assert_eq!(sug.origin, Origin::InitialDesign { index: i });
        assert_eq!(sug.x, design[i]);
    }
    assert_eq!(s[4].origin, Origin::Random);
    let data = observations(4);
    assert_eq!(
        engine.suggest(&AskContext::new(4, &data, &[]), 1).unwrap()[0].origin,
        Origin::Acquisition
    );
}

#[test]
fn map_and_fixed_hyperparameters_suggest_from_the_model() {
    use ubo::study::Hyperparameters;
    use ubo::study::engine::Origin;
    let data = observations(10);
    for mode in [
        Hyperparameters::Map,
        Hyperparameters::Fixed {
            length_scales: vec![0.3, 0.3],
            signal_variance: 1.0,
        },
    ] {
        let mut s = settings(4);
        s.hyperparameters = mode.clone();
        let mut engine = Engine::new(2, s.clone()).unwrap();
        let first = engine
            .suggest(&AskContext::new(10, &data, &[]), 1)
            .unwrap()
            .remove(0);
        assert_eq!(first.origin, Origin::Acquisition);
        assert!(first.x.iter().all(|c| (0.0..=1.0).contains(c)));
        // MAP keeps one particle to continue from; fixed hyperparameters keep nothing.
        let kept = engine.chain_state().map(|c| c.particles.len());
        match mode {
            Hyperparameters::Map => assert_eq!(kept, Some(1)),
            _ => assert_eq!(kept, None, "{mode:?}"),
        }
        let again = Engine::new(2, s)
            .unwrap()
            .suggest(&AskContext::new(10, &data, &[]), 1)
            .unwrap()
            .remove(0);
        assert_eq!(first, again, "{mode:?} is deterministic");
    }
}

/// Parallel work (chains, prediction tasks, the two sides of a slice bracket) is split so that
/// the bits do not depend on the number of threads, for MCMC and for a lone MAP chain.
#[test]
fn the_number_of_threads_does_not_change_the_bits() {
    use ubo::study::Hyperparameters;
    let data = observations(40);
    for mode in [Hyperparameters::default(), Hyperparameters::Map] {
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut s = settings(5);
            s.hyperparameters = mode.clone();
            pool.install(|| grown(s, &data, 30))
        };
        let one = run(1);
        assert_eq!(one, run(2), "{mode:?}");
        assert_eq!(one, run(3), "{mode:?}");
    }
}

/// A stop at any of a call's checks (the chains' sweeps, the global stage, the settle, the
/// local stage) fails the call with `Interrupted`, keeping only completed work beside the last
/// complete fit: the same call again gives what an uninterrupted one gives, on the same engine
/// and on one rebuilt from the stopped call's stored chain state (as the server does); a call
/// on more data gives what it gives had the stopped call never been made; a stop at the first
/// check changes nothing and a stop after the last fails nothing; for sampled and for fixed hyperparameters (whose
/// fit asks nothing), and for a batch of two (whose second point is maximised on fantasies of
/// the first).
#[test]
fn a_stopped_call_fails_and_the_next_gives_what_an_unstopped_one_gives() {
    use ubo::study::Hyperparameters;
    use ubo::study::engine::EngineError;
    let data = observations(11);
    let context = AskContext::new(10, &data[..10], &[]);
    let grown = AskContext::new(11, &data, &[]);
    for mode in [
        // Three sweeps an update, so that a stop can come part-way through a chain.
        Hyperparameters::Mcmc {
            particles: 10,
            burn_in: 100,
            sweeps: 3,
        },
        Hyperparameters::Fixed {
            length_scales: vec![0.3, 0.3],
            signal_variance: 1.0,
        },
    ] {
        let mut s = settings(6);
        s.hyperparameters = mode.clone();
        // Fitted once on nine observations, so that the call on ten advances the chain.
        let prepared = || {
            let mut engine = Engine::new(2, s.clone()).unwrap();
            engine
                .suggest(&AskContext::new(9, &data[..9], &[]), 1)
                .unwrap();
            engine
        };
        // An uninterrupted call: its suggestions, and how many checks it made.
        let (expected, checks) = {
            let counted = Arc::new(AtomicUsize::new(0));
            let counter = counted.clone();
            let mut engine = prepared();
            engine.set_stop(Arc::new(move || {
                counter.fetch_add(1, Ordering::Relaxed);
                false
            }));
            let expected = engine.suggest(&context, 2).unwrap();
            (expected, counted.load(Ordering::Relaxed))
        };
        assert!(checks >= 4, "{mode:?}: {checks} checks");
        // With no call on ten: the call on eleven from the fit on nine.
        let skipped = prepared().suggest(&grown, 1).unwrap();
        let mut late = prepared();
        late.set_stop(stopping_at(checks));
        assert_eq!(late.suggest(&context, 2), Ok(expected.clone()), "{mode:?}");
        for k in 0..checks {
            let mut engine = prepared();
            let before = engine.chain_state().cloned();
            engine.set_stop(stopping_at(k));
            let stopped = engine.suggest(&context, 2);
            assert_eq!(
                stopped,
                Err(EngineError::Interrupted),
                "{mode:?}, a stop at check {k} of {checks}"
            );
            // The complete fit is still the one on nine; any work kept is on ten.
            let kept = engine.chain_state().cloned();
            if let (Some(kept), Some(before)) = (&kept, &before) {
                assert_eq!(
                    (kept.observations, &kept.particles),
                    (before.observations, &before.particles),
                    "{mode:?}, check {k}"
                );
                assert!(
                    kept.unfinished
                        .as_ref()
                        .is_none_or(|u| u.observations == 10)
                );
            }
            if k == 0 {
                assert_eq!(kept, before, "{mode:?}");
            }
            // Through the stored JSON, as the server keeps it.
            let stored = kept.map(|c| serde_json::to_string(&c).unwrap());
            let restored = || {
                let chain = stored.as_ref().map(|j| serde_json::from_str(j).unwrap());
                Engine::restore(2, s.clone(), chain).unwrap()
            };
            assert_eq!(
                restored().suggest(&context, 2).unwrap(),
                expected,
                "{mode:?}, rebuilt after a stop at check {k}"
            );
            assert_eq!(
                restored().suggest(&grown, 1).unwrap(),
                skipped,
                "{mode:?}, on eleven after a stop on ten at check {k}"
            );
            engine.set_stop(stopping_at(usize::MAX));
            assert_eq!(
                engine.suggest(&context, 2).unwrap(),
                expected,
                "{mode:?}, after a stop at check {k}"
            );
        }
    }
}

/// A stop that comes before every call's burn-in is done (the server's time limit on a
/// study that imported many observations before its first model-based ask) does not make the
/// study start the fit again each time: each call keeps its sweeps in the chain state, the
/// sweeps still owed fall from call to call, and the call that finishes suggests what one
/// unstopped call suggests, from the same chain state; and a stopped fit that new data
/// overtake is dropped, so that a study's suggestions never depend on when a stop came.
#[test]
fn a_burn_in_stopped_again_and_again_ends_where_an_unstopped_one_does() {
    use ubo::study::engine::EngineError;
    let data = observations(12);
    let context = AskContext::new(12, &data, &[]);
    let s = settings(8);
    let mut unstopped = Engine::new(2, s.clone()).unwrap();
    let expected = unstopped.suggest(&context, 1).unwrap();
    let owed = |chain: &Option<ChainState>| chain.as_ref().map_or(usize::MAX, |c| c.sweeps_owed());
    let mut saved: Option<ChainState> = None;
    let mut stops = 0;
    let suggested = loop {
        let stored = saved.as_ref().map(|c| serde_json::to_string(c).unwrap());
        let chain = stored.map(|j| serde_json::from_str(&j).unwrap());
        let mut engine = Engine::restore(2, s.clone(), chain).unwrap();
        engine.set_stop(stopping_at(150));
        let result = engine.suggest(&context, 1);
        let chain = engine.chain_state().cloned();
        match result {
            Ok(suggested) => {
                assert_eq!(engine.chain_state(), unstopped.chain_state());
                break suggested;
            }
            Err(EngineError::Interrupted) => {
                assert!(owed(&chain) < owed(&saved), "stop {stops}: no progress");
                stops += 1;
            }
            Err(e) => panic!("{e}"),
        }
        saved = chain;
    };
    // 10 chains x 100 burn-in sweeps, at most 150 of them a call (a sweep per check).
    assert!(stops >= 6, "stopped {stops} times");
    assert_eq!(suggested, expected);

    // A stopped fit that new data overtake is dropped: the call on 13 observations suggests
    // what it would have without the stop.
    let more = observations(13);
    let grown = AskContext::new(13, &more, &[]);
    let mut stopped = Engine::new(2, s.clone()).unwrap();
    stopped.set_stop(stopping_at(150));
    assert!(stopped.suggest(&context, 1).is_err());
    assert!(stopped.chain_state().unwrap().sweeps_owed() > 0);
    let mut after = Engine::restore(2, s.clone(), stopped.chain_state().cloned()).unwrap();
    let mut never_stopped = Engine::new(2, s.clone()).unwrap();
    assert_eq!(
        after.suggest(&grown, 1).unwrap(),
        never_stopped.suggest(&grown, 1).unwrap()
    );
    assert_eq!(after.chain_state(), never_stopped.chain_state());
}

/// A stop that answers true from its `k`-th check on (counting from 0).
fn stopping_at(k: usize) -> Arc<dyn Fn() -> bool + Send + Sync> {
    let calls = AtomicUsize::new(0);
    Arc::new(move || calls.fetch_add(1, Ordering::Relaxed) >= k)
}

/// Every suggestion lies in the unit cube, also when the sigma points' spacing is longer than
/// the cube (input noise the whole range with a large k: no lattice, a Latin hypercube) and
/// every candidate is excluded (a separation wider than the cube: the farthest candidate).
#[test]
fn suggestions_stay_in_the_cube_when_the_noise_is_as_wide_as_it() {
    for seed in 0..10 {
        let mut s = EngineSettings::paper(1, Strategy::Ubo, seed);
        s.initial_design = 0;
        s.input_noise = vec![1.0];
        s.sigma_point_k = 100.0;
        s.min_separation = 10.0;
        let one = [Observation {
            x: vec![0.5],
            y: 1.0,
        }];
        let x = Engine::new(1, s)
            .unwrap()
            .suggest(&AskContext::new(0, &one, &[]), 1)
            .unwrap()
            .remove(0)
            .x;
        assert!(
            x.iter().all(|c| (0.0..=1.0).contains(c)),
            "seed {seed}: {x:?}"
        );
    }
}

/// Predictions and incumbents over more than one batch of points ask the stop between batches
/// (a predict of 1,000 points once ran to its end however long it took): a call stopped at
/// any of those checks, or in its fit, fails, and the same call again, on the engine or
/// restored from its stored chain, gives the bits of a call never stopped.
#[test]
fn predictions_and_incumbents_stop_between_batches_and_keep_their_bits() {
    use ubo::study::Hyperparameters;
    let data = observations(150);
    // About 4,500 points a batch here (3 particles, 150 observations, 5 sigma points).
    let points: Vec<Vec<f64>> = (0..10_000)
        .map(|i| vec![(i as f64 * 0.13) % 1.0, (i as f64 * 0.29) % 1.0])
        .collect();
    let mut s = settings(6);
    s.hyperparameters = Hyperparameters::Mcmc {
        particles: 3,
        burn_in: 4,
        sweeps: 1,
    };
    let counted = |call: &dyn Fn(&mut Engine)| {
        let checks = Arc::new(AtomicUsize::new(0));
        let mut engine = Engine::new(2, s.clone()).unwrap();
        let counter = checks.clone();
        engine.set_stop(Arc::new(move || {
            counter.fetch_add(1, Ordering::Relaxed);
            false
        }));
        call(&mut engine);
        checks.load(Ordering::Relaxed)
    };
    let predict_checks = counted(&|e| drop(e.predict(&data, &points).unwrap()));
    let incumbent_checks = counted(&|e| drop(e.incumbents(&data).unwrap()));
    // 10,000 points are three batches: two checks between them.
    assert_eq!(predict_checks - incumbent_checks, 2);
    let expected = Engine::new(2, s.clone())
        .unwrap()
        .predict(&data, &points)
        .unwrap();
    let expected_best = Engine::new(2, s.clone())
        .unwrap()
        .incumbents(&data)
        .unwrap();
    // A point's prediction does not depend on the batch it came in: points from inside the
    // first batch, predicted on their own, have the same bits.
    let alone = Engine::new(2, s.clone())
        .unwrap()
        .predict(&data, &points[1000..1500])
        .unwrap();
    assert_eq!(alone, expected[1000..1500]);
    // A stop in the fit's sweeps, at the last check of the fit, and between the batches.
    for k in [
        1,
        incumbent_checks - 1,
        predict_checks - 2,
        predict_checks - 1,
    ] {
        let mut engine = Engine::new(2, s.clone()).unwrap();
        engine.set_stop(stopping_at(k));
        assert!(
            engine.predict(&data, &points).is_err(),
            "stopped at check {k}"
        );
        let stored = engine.chain_state().cloned();
        engine.set_stop(Arc::new(|| false));
        assert_eq!(
            engine.predict(&data, &points).unwrap(),
            expected,
            "check {k}"
        );
        let mut restored = Engine::restore(2, s.clone(), stored.clone()).unwrap();
        assert_eq!(
            restored.incumbents(&data).unwrap(),
            expected_best,
            "check {k}"
        );
        let mut restored = Engine::restore(2, s.clone(), stored).unwrap();
        assert_eq!(
            restored.predict(&data, &points).unwrap(),
            expected,
            "check {k}"
        );
    }
}
