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

/// The default MCMC: the reference library's 10 particles and 100 burn-in sweeps, then one
/// sweep per chain each time the data change.
pub const DEFAULT_PARTICLES: usize = 10;
pub const DEFAULT_BURN_IN: usize = 100;
pub const DEFAULT_SWEEPS: usize = 1;

impl Default for Hyperparameters {
    fn default() -> Self {
        Hyperparameters::Mcmc {
            particles: DEFAULT_PARTICLES,
            burn_in: DEFAULT_BURN_IN,
            sweeps: DEFAULT_SWEEPS,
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

/// Why settings are unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingsError {
    #[error("input_noise has {got} entries, the study has {dims} parameters")]
    InputNoiseLength { got: usize, dims: usize },
    #[error("input_noise must be finite and non-negative")]
    InputNoise,
    #[error("sigma_point_k must be finite and non-negative")]
    SigmaPointK,
    #[error("observation_noise must be finite and positive")]
    ObservationNoise,
    #[error("collision penalty lambda must be finite and non-negative")]
    Lambda,
    #[error("MCMC needs at least one particle")]
    Particles,
    #[error("min_separation must be finite and non-negative")]
    MinSeparation,
    #[error(
        "fixed hyperparameters need {dims} positive length-scales and a positive signal variance"
    )]
    FixedHyperparameters { dims: usize },
}

/// Validates settings for a `dims`-dimensional study.
pub fn validate(dims: usize, s: &EngineSettings) -> Result<(), SettingsError> {
    if s.input_noise.len() != dims {
        return Err(SettingsError::InputNoiseLength {
            got: s.input_noise.len(),
            dims,
        });
    }
    if !s.input_noise.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err(SettingsError::InputNoise);
    }
    if !(s.sigma_point_k.is_finite() && s.sigma_point_k >= 0.0) {
        return Err(SettingsError::SigmaPointK);
    }
    if !(s.observation_noise.is_finite() && s.observation_noise > 0.0) {
        return Err(SettingsError::ObservationNoise);
    }
    let lambda = s.collision_penalty.lambda;
    if !(lambda.is_finite() && lambda >= 0.0) {
        return Err(SettingsError::Lambda);
    }
    if !(s.min_separation.is_finite() && s.min_separation >= 0.0) {
        return Err(SettingsError::MinSeparation);
    }
    match &s.hyperparameters {
        Hyperparameters::Mcmc { particles, .. } if *particles == 0 => Err(SettingsError::Particles),
        Hyperparameters::Fixed {
            length_scales,
            signal_variance,
        } if length_scales.len() != dims
            || !length_scales.iter().all(|l| l.is_finite() && *l > 0.0)
            || !(signal_variance.is_finite() && *signal_variance > 0.0) =>
        {
            Err(SettingsError::FixedHyperparameters { dims })
        }
        _ => Ok(()),
    }
}

impl SettingsError {
    /// The JSON pointer of the create request's field at fault.
    pub fn pointer(&self) -> &'static str {
        match self {
            SettingsError::InputNoiseLength { .. } | SettingsError::InputNoise => "/input_noise",
            SettingsError::SigmaPointK => "/sigma_point_k",
            SettingsError::ObservationNoise => "/observation_noise",
            SettingsError::Lambda => "/collision_penalty/lambda",
            SettingsError::Particles => "/hyperparameters/particles",
            SettingsError::MinSeparation => "/min_separation",
            SettingsError::FixedHyperparameters { .. } => "/hyperparameters",
        }
    }
}

/// Input noise as a request gives it: one standard deviation for every parameter, or one each.
#[derive(Debug, Clone, PartialEq)]
pub enum InputNoise {
    Uniform(f64),
    PerParameter(Vec<f64>),
}

/// The collision penalty as a request gives it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PenaltyRequest {
    pub enabled: Option<bool>,
    pub lambda: Option<f64>,
    pub scale: Option<PenaltyScale>,
}

/// The hyperparameter mode as a request gives it.
#[derive(Debug, Clone, PartialEq)]
pub enum HyperparametersRequest {
    Mcmc {
        particles: Option<usize>,
        burn_in: Option<usize>,
        sweeps: Option<usize>,
    },
    Map,
    Fixed {
        length_scales: Vec<f64>,
        signal_variance: f64,
    },
}

/// A study's settings as a create request gives them: what is absent takes the default.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SettingsRequest {
    pub strategy: Option<Strategy>,
    pub input_noise: Option<InputNoise>,
    pub sigma_point_k: Option<f64>,
    pub sigma_points: Option<SigmaPointBounds>,
    pub initial_design: Option<usize>,
    pub observation_noise: Option<f64>,
    pub collision_penalty: Option<PenaltyRequest>,
    pub hyperparameters: Option<HyperparametersRequest>,
    pub min_separation: Option<f64>,
    pub stagnation_jump: Option<usize>,
    pub seed: Option<u64>,
}

impl EngineSettings {
    /// The settings of a `dims`-dimensional study: `request`'s values, [`EngineSettings::defaults`]
    /// for the others, a fresh random seed when none is given; checked.
    pub fn resolve(dims: usize, request: SettingsRequest) -> Result<Self, SettingsError> {
        let seed = request.seed.unwrap_or_else(rand::random);
        let defaults = Self::defaults(dims, request.strategy.unwrap_or_default(), seed);
        let penalty = request.collision_penalty.unwrap_or_default();
        let hyperparameters = match request.hyperparameters {
            None => defaults.hyperparameters.clone(),
            Some(HyperparametersRequest::Mcmc {
                particles,
                burn_in,
                sweeps,
            }) => Hyperparameters::Mcmc {
                particles: particles.unwrap_or(DEFAULT_PARTICLES),
                burn_in: burn_in.unwrap_or(DEFAULT_BURN_IN),
                sweeps: sweeps.unwrap_or(DEFAULT_SWEEPS),
            },
            Some(HyperparametersRequest::Map) => Hyperparameters::Map,
            Some(HyperparametersRequest::Fixed {
                length_scales,
                signal_variance,
            }) => Hyperparameters::Fixed {
                length_scales,
                signal_variance,
            },
        };
        let settings = Self {
            input_noise: match request.input_noise {
                None => defaults.input_noise.clone(),
                Some(InputNoise::Uniform(s)) => vec![s; dims],
                Some(InputNoise::PerParameter(v)) => v,
            },
            sigma_point_k: request.sigma_point_k.unwrap_or(defaults.sigma_point_k),
            sigma_points: request.sigma_points.unwrap_or(defaults.sigma_points),
            initial_design: request.initial_design.unwrap_or(defaults.initial_design),
            observation_noise: request
                .observation_noise
                .unwrap_or(defaults.observation_noise),
            collision_penalty: CollisionPenalty {
                enabled: penalty
                    .enabled
                    .unwrap_or(defaults.collision_penalty.enabled),
                lambda: penalty.lambda.unwrap_or(defaults.collision_penalty.lambda),
                scale: penalty.scale.unwrap_or(defaults.collision_penalty.scale),
            },
            hyperparameters,
            min_separation: request.min_separation.unwrap_or(defaults.min_separation),
            stagnation_jump: request.stagnation_jump.unwrap_or(defaults.stagnation_jump),
            ..defaults
        };
        validate(dims, &settings)?;
        Ok(settings)
    }
}
