//! The engine on the known-answer RKHS function of Assael et al. (see
//! `shared/reference/algorithm.md`): plain BO should end on the narrow peak near 0.89, UBO on the
//! broad, robust peak near 0.0763.

use ubo::study::engine::AskContext;
use ubo::study::{Engine, EngineSettings, Observation, Strategy};

const NARROW: [(f64, f64); 14] = [
    (0.8, 3.0),
    (0.85, 4.0),
    (0.9, 2.0),
    (0.95, 1.0),
    (0.92, -1.0),
    (0.74, 2.0),
    (0.91, 2.0),
    (0.89, 3.0),
    (0.79, 3.0),
    (0.88, 2.0),
    (0.86, -1.0),
    (0.96, -2.0),
    (0.99, 4.0),
    (0.82, -3.0),
];
const BROAD: [(f64, f64); 5] = [
    (0.1, 4.0),
    (0.15, -1.0),
    (0.08, 2.0),
    (0.3, -2.0),
    (0.4, 1.0),
];

/// sum of weighted Gaussians of width w, each convolved with N(0, noise^2): the expectation of
/// f(x + eps) in closed form (noise = 0 gives f itself).
fn rkhs_expected(x: f64, noise: f64) -> f64 {
    let bump = |(c, a): (f64, f64), w: f64| {
        let s2 = w * w + noise * noise;
        a * w / s2.sqrt() * (-(x - c).powi(2) / (2.0 * s2)).exp()
    };
    NARROW.iter().map(|&p| bump(p, 0.01)).sum::<f64>()
        + BROAD.iter().map(|&p| bump(p, 0.1)).sum::<f64>()
}

fn rkhs(x: f64) -> f64 {
    rkhs_expected(x, 0.0)
}

/// 5 Latin hypercube points and 45 model-based iterations; returns the strategy's incumbent.
fn run(strategy: Strategy, seed: u64) -> f64 {
    let mut settings = EngineSettings::defaults(1, strategy, seed);
    settings.initial_design = 5;
    let mut engine = Engine::new(1, settings).unwrap();
    let mut observations = Vec::new();
    for asked in 0..50 {
        let x = engine
            .suggest(&AskContext::new(asked, &observations, &[]), 1)
            .unwrap()
            .remove(0)
            .x;
        let y = rkhs(x[0]);
        observations.push(Observation { x, y });
    }
    let incumbents = engine.incumbents(&observations).unwrap();
    let incumbent = match strategy {
        Strategy::Ubo => incumbents.unscented,
        Strategy::Bo => incumbents.observed,
    };
    incumbent.unwrap().x[0]
}

#[test]
fn the_closed_form_expectation_reproduces_the_reference_optima() {
    let argmax = |noise: f64| {
        (0..=100_000)
            .map(|i| i as f64 / 100_000.0)
            .map(|x| (x, rkhs_expected(x, noise)))
            .fold(
                (0.0, f64::NEG_INFINITY),
                |b, p| if p.1 > b.1 { p } else { b },
            )
    };
    let (x, f) = argmax(0.0);
    assert!(
        (x - 0.8924).abs() < 5e-4 && (f - 5.738).abs() < 2e-3,
        "{x} {f}"
    );
    let (x, e) = argmax(0.03);
    assert!(
        (x - 0.0763).abs() < 5e-4 && (e - 4.717).abs() < 2e-3,
        "{x} {e}"
    );
}

#[test]
fn ubo_finds_the_robust_optimum_and_bo_the_narrow_peak() {
    let seeds = 0..20u64;
    let ubo: Vec<f64> = seeds.clone().map(|s| run(Strategy::Ubo, s)).collect();
    let bo: Vec<f64> = seeds.map(|s| run(Strategy::Bo, s)).collect();
    let robust = ubo.iter().filter(|x| (*x - 0.0763).abs() <= 0.02).count();
    let narrow = bo.iter().filter(|x| (0.7..=1.0).contains(*x)).count();
    let expected = |xs: &[f64]| xs.iter().map(|&x| rkhs_expected(x, 0.03)).sum::<f64>() / 20.0;
    let (e_ubo, e_bo) = (expected(&ubo), expected(&bo));
    eprintln!("UBO incumbents {ubo:.4?}\nBO incumbents {bo:.4?}");
    eprintln!("robust {robust}/20, narrow {narrow}/20, E[f] UBO {e_ubo:.3} BO {e_bo:.3}");
    assert!(
        robust >= 16,
        "UBO within 0.02 of 0.0763 in {robust}/20 runs"
    );
    assert!(narrow >= 10, "BO in [0.7, 1.0] in {narrow}/20 runs");
    assert!(
        e_ubo > e_bo,
        "mean E[f] under input noise: UBO {e_ubo} vs BO {e_bo}"
    );
}
