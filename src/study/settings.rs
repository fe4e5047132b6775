//! The optimisation settings of a study: the paper's set-up, and this product's defaults where
//! they differ (each difference is measured; see the README's "The engine's choices").

use serde::{Deserialize, Serialize};

use super::outcome::{CollisionPenalty, PenaltyScale};

/// Which acquisition function and incumbent a study uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Unscented EI and the unscented incumbent (paper sec. 3).
    #[default]
    Ubo,
    /// Plain EI and the best observed value (paper sec. 2).
    Bo,
}

/// How the GP's kernel hyperparameters are chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum Hyperparameters {
    /// Marginalised by slice sampling: `particles` independent chains, whose current states form
    /// the mixture. On the first fit every chain runs `burn_in` sweeps from the prior mean; when
    /// the data change, every chain continues from its last state for `sweeps` sweeps.
    Mcmc {
        particles: usize,
        burn_in: usize,
        sweeps: usize,
    },
    /// The single most probable hyperparameters (posterior mode), found by a seeded search.
    Map,
    /// Fixed length-scales (unit-cube units) and signal variance (standardised units).
    Fixed {
        length_scales: Vec<f64>,
        signal_variance: f64,
    },
}

impl Default for Hyperparameters {
    fn default() -> Self {
        Hyperparameters::Mcmc {
            particles: 10,
            burn_in: 100,
            sweeps: 1,
        }
    }
}

/// Where the sigma points of a candidate near the box boundary lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SigmaPointBounds {
    /// Sigma points may leave the unit cube and the GP extrapolates there (the method authors'
    /// code): the arm's error really does carry the hand past the bounds, but no observation
    /// can ever reduce the model's uncertainty out there.
    #[default]
    Unclipped,
    /// Each sigma point is clamped into the unit cube, onto the face it crossed.
    Clipped,
}

/// Everything the engine needs to know about a study besides its data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngineSettings {
    pub strategy: Strategy,
    /// Standard deviation of the input noise per parameter, in unit-cube units (paper: 0.03).
    pub input_noise: Vec<f64>,
    /// The unscented transform's scale parameter k (paper eq. 5-6).
    pub sigma_point_k: f64,
    pub sigma_points: SigmaPointBounds,
    /// Number of Latin hypercube points served before any model-based point.
    pub initial_design: usize,
    /// Standard deviation of the observation noise on the raw target scale (paper: 1e-4).
    pub observation_noise: f64,
    pub collision_penalty: CollisionPenalty,
    pub hyperparameters: Hyperparameters,
    /// The smallest distance between a model-based suggestion and any observed or pending point,
    /// in standard deviations of the input noise (see [`super::engine::Separation`]); 0 lets the
    /// engine suggest an observed point again (replicates), for noisy observations.
    pub min_separation: f64,
    /// The reference library's stagnation guard (BayesOpt's `force_jump`): after more than this
    /// many consecutive model-based results that differ from the previous result by less than the
    /// observation noise, the next point is uniformly random. 0 turns it off.
    pub stagnation_jump: usize,
    pub seed: u64,
}

/// Default of [`EngineSettings::min_separation`].
pub const DEFAULT_MIN_SEPARATION: f64 = 0.5;

/// Default of [`EngineSettings::stagnation_jump`]: BayesOpt's `force_jump` default.
pub const DEFAULT_STAGNATION_JUMP: usize = 20;

impl EngineSettings {
    /// This product's defaults for a `dims`-dimensional study: the paper's method (UEI, the
    /// unscented incumbent, MCMC hyperparameters, unclipped sigma points, the collision
    /// penalty's shape, the reference library's stagnation guard) with the two changes that stop
    /// it wasting trials: suggestions kept apart, and the penalty scaled by the qualities seen.
    pub fn defaults(dims: usize, strategy: Strategy, seed: u64) -> Self {
        Self {
            strategy,
            input_noise: vec![0.03; dims],
            sigma_point_k: 1.0,
            sigma_points: SigmaPointBounds::default(),
            initial_design: 20,
            observation_noise: 1e-4,
            collision_penalty: CollisionPenalty::default(),
            hyperparameters: Hyperparameters::default(),
            min_separation: DEFAULT_MIN_SEPARATION,
            stagnation_jump: DEFAULT_STAGNATION_JUMP,
            seed,
        }
    }

    /// The paper's set-up as its runs had it: the absolute penalty, no separation beyond
    /// distinct pending points, and BayesOpt's default stagnation guard.
    pub fn paper(dims: usize, strategy: Strategy, seed: u64) -> Self {
        Self {
            collision_penalty: CollisionPenalty {
                scale: PenaltyScale::Absolute,
                ..CollisionPenalty::default()
            },
            min_separation: 0.0,
            ..Self::defaults(dims, strategy, seed)
        }
    }
}
