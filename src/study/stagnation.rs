//! The reference library's stagnation guard (BayesOpt's `force_jump`, on by default in the
//! paper's runs): when the result of a model-based iteration differs from the previous result
//! by less than the observation noise, (y_prev - y_next)^2 < sigma_eta^2, for more than
//! `stagnation_jump` consecutive iterations, the next query is a uniformly random point.
//!
//! Computed from the study's told trials in trial order, so that it needs no state of its own,
//! survives restarts and gives every replica the same answer: the count starts again after a
//! random jump, and no second jump is made while one is still pending.

/// One modelled trial, in trial order, as the guard sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub target: f64,
    /// Chosen by the acquisition (an iteration of the reference's loop).
    pub model_based: bool,
    /// A random jump.
    pub jump: bool,
}

/// How many consecutive model-based results at the end of `steps` are stuck. Each is compared
/// with the result before it that was not a jump: the reference resets its count at a jump but
/// keeps y_prev, the result of the iteration that triggered it (BayesOpt's `stepOptimization`).
pub fn stuck_iterations(steps: &[Step], observation_noise: f64) -> usize {
    let threshold = observation_noise * observation_noise;
    let mut stuck = 0;
    let mut previous: Option<f64> = None;
    for step in steps {
        if step.jump {
            stuck = 0;
            continue;
        }
        if step.model_based
            && let Some(prev) = previous
        {
            let flat = (prev - step.target).powi(2) < threshold;
            stuck = if flat { stuck + 1 } else { 0 };
        }
        previous = Some(step.target);
    }
    stuck
}

/// Whether the next suggestion is a random jump: the guard is on (`limit` > 0), more than
/// `limit` iterations are stuck, and no jump is pending.
pub fn jump_due(steps: &[Step], jump_pending: bool, observation_noise: f64, limit: usize) -> bool {
    limit > 0 && !jump_pending && stuck_iterations(steps, observation_noise) > limit
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(target: f64) -> Step {
        Step {
            target,
            model_based: true,
            jump: false,
        }
    }

    #[test]
    fn the_guard_fires_after_more_than_the_limit_of_flat_results_and_never_otherwise() {
        let noise = 1e-4;
        let design = Step {
            model_based: false,
            ..step(0.3)
        };
        // 20 flat iterations after a varied start: not yet; the 21st: jump.
        let mut steps = vec![design, step(0.1), step(0.5)];
        steps.extend((0..20).map(|i| step(0.5 + 5e-5 * (i % 2) as f64)));
        assert_eq!(stuck_iterations(&steps, noise), 20);
        assert!(!jump_due(&steps, false, noise, 20));
        steps.push(step(0.5));
        assert!(jump_due(&steps, false, noise, 20));
        assert!(!jump_due(&steps, true, noise, 20), "a jump is pending");
        assert!(!jump_due(&steps, false, noise, 0), "the guard is off");
        // One result that moves by more than the noise starts the count again.
        let mut moved = steps.clone();
        moved.push(step(0.6));
        assert_eq!(stuck_iterations(&moved, noise), 0);
        // So does the jump itself, whatever it found.
        let mut jumped = steps.clone();
        jumped.push(Step {
            jump: true,
            ..step(0.5)
        });
        assert_eq!(stuck_iterations(&jumped, noise), 0);
        // After a jump, a result is compared with the one before the jump, not the jump's:
        // back on the flat result it counts (the reference's y_prev), on the jump's it does not.
        let jump = Step {
            jump: true,
            ..step(0.9)
        };
        let mut back = steps.clone();
        back.extend([jump, step(0.5)]);
        assert_eq!(stuck_iterations(&back, noise), 1);
        let mut onto_jump = steps.clone();
        onto_jump.extend([jump, step(0.9)]);
        assert_eq!(stuck_iterations(&onto_jump, noise), 0);
        // Varied results never fire it.
        let varied: Vec<Step> = (0..200).map(|i| step((i as f64 * 0.37) % 1.0)).collect();
        assert!(!jump_due(&varied, false, noise, 20));
        // Flat initial-design or imported results do not count as iterations.
        let flat_design: Vec<Step> = (0..50).map(|_| design).collect();
        assert_eq!(stuck_iterations(&flat_design, noise), 0);
    }
}
