//! The optimisation settings of a study, with the paper's defaults.

use serde::{Deserialize, Serialize};

use super::outcome::CollisionPenalty;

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

/// Everything the engine needs to know about a study besides its data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngineSettings {
    pub strategy: Strategy,
    /// Standard deviation of the input noise per parameter, in unit-cube units (paper: 0.03).
    pub input_noise: Vec<f64>,
    /// The unscented transform's scale parameter k (paper eq. 5-6).
    pub sigma_point_k: f64,
    /// Number of Latin hypercube points served before any model-based point.
    pub initial_design: usize,
    /// Standard deviation of the observation noise on the raw target scale (paper: 1e-4).
    pub observation_noise: f64,
    pub collision_penalty: CollisionPenalty,
    pub hyperparameters: Hyperparameters,
    pub seed: u64,
}

impl EngineSettings {
    /// The paper's settings for a `dims`-dimensional study.
    pub fn paper(dims: usize, strategy: Strategy, seed: u64) -> Self {
        Self {
            strategy,
            input_noise: vec![0.03; dims],
            sigma_point_k: 1.0,
            initial_design: 20,
            observation_noise: 1e-4,
            collision_penalty: CollisionPenalty::default(),
            hyperparameters: Hyperparameters::default(),
            seed,
        }
    }
}
