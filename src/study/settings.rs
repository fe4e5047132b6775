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
    /// the mixture. On the first fit every chain runs `burn_in` sweeps from the prior's centre;
    /// when the data grow, every chain continues from its last state for `sweeps` sweeps per
    /// new observation (at most `max(burn_in, sweeps)`), or burns in again (at least `burn_in`
    /// sweeps) once the observations have doubled since its last burn-in (see
    /// [`crate::study::engine::advance_schedule`]).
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
/// sweep per chain and new observation.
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
    /// The depth of the GP's bowl-shaped prior mean, in standard deviations of the outputs:
    /// the mean falls from 0 at the box's centre to -depth at its corners (see
    /// [`crate::math::prior_mean`]); 0 is the paper's zero mean.
    pub prior_mean_depth: f64,
    pub seed: u64,
}

/// Default of [`EngineSettings::min_separation`].
pub const DEFAULT_MIN_SEPARATION: f64 = 0.5;

/// Default of [`EngineSettings::stagnation_jump`]: BayesOpt's `force_jump` default.
pub const DEFAULT_STAGNATION_JUMP: usize = 20;

/// Default of [`EngineSettings::prior_mean_depth`], chosen on the grasp experiment (see the
/// README's "The engine's choices").
pub const DEFAULT_PRIOR_MEAN_DEPTH: f64 = 1.0;

impl EngineSettings {
    /// This product's defaults for a `dims`-dimensional study: the paper's method (UEI, the
    /// unscented incumbent, MCMC hyperparameters, unclipped sigma points, the collision
    /// penalty's shape, the reference library's stagnation guard) with the three changes that
    /// stop it wasting trials: suggestions kept apart, the penalty scaled by the qualities seen,
    /// and a prior mean that falls towards the box's faces.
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
            prior_mean_depth: DEFAULT_PRIOR_MEAN_DEPTH,
            seed,
        }
    }

    /// The paper's set-up as its runs had it: the absolute penalty, no separation beyond
    /// distinct pending points, a zero prior mean, and BayesOpt's default stagnation guard.
    pub fn paper(dims: usize, strategy: Strategy, seed: u64) -> Self {
        Self {
            collision_penalty: CollisionPenalty {
                scale: PenaltyScale::Absolute,
                ..CollisionPenalty::default()
            },
            min_separation: 0.0,
            prior_mean_depth: 0.0,
            ..Self::defaults(dims, strategy, seed)
        }
    }
}

/// The bounds of every numeric setting, each with its reason. They keep what one study can
/// cost (memory, and the engine's work per ask) bounded whatever a client asks for.
pub mod bounds {
    /// Latin hypercube points served first. The design is built in memory on the first ask
    /// (8 bytes a coordinate: 1000 points of 16 parameters are 128 KB); a design of more points
    /// than a study may hold would never be finished. The paper uses 20.
    pub const INITIAL_DESIGN: usize = crate::study::counts::MAX_TRIALS as usize;
    /// MCMC chains. Each particle is a Gaussian process with its own Cholesky factor (8 MB at
    /// 1000 observations) and its own likelihood evaluations; the reference keeps 10.
    pub const PARTICLES: usize = 64;
    /// Slice-sampling sweeps of a burn-in (the first fit's, and again each time the observations
    /// double): each is about six likelihood evaluations (a Cholesky factorisation each) per
    /// hyperparameter and particle; the reference burns in 100.
    pub const BURN_IN: usize = 2000;
    /// Sweeps per new observation; the default is 1 (a refit sweeps at most
    /// `max(burn_in, sweeps)`).
    pub const SWEEPS: usize = 100;
    /// Input noise, a standard deviation in unit-cube units: beyond the whole range it says
    /// nothing more (the paper's is 0.03).
    pub const INPUT_NOISE: f64 = 1.0;
    /// The unscented transform's k: the sigma points sit sqrt(d + k) standard deviations out;
    /// the paper's is 1.
    pub const SIGMA_POINT_K: f64 = 100.0;
    /// Observation noise (a standard deviation, in quality units), in (0, this]: the same bound
    /// as a quality's (see [`crate::study::outcome::MAX_QUALITY`]).
    pub const OBSERVATION_NOISE: f64 = crate::study::outcome::MAX_QUALITY;
    /// The penalty's lambda: exp(-100 n) is 0 for every collision already.
    pub const LAMBDA: f64 = 100.0;
    /// Separation, in input-noise standard deviations: 10 keeps suggestions a third of the
    /// range apart with the paper's noise; more leaves no room for a search.
    pub const MIN_SEPARATION: f64 = 10.0;
    /// The stagnation guard's limit: at most the trials a study may hold.
    pub const STAGNATION_JUMP: usize = crate::study::counts::MAX_TRIALS as usize;
    /// The prior mean's depth, in output standard deviations: at 10 a corner is believed worse
    /// than any quality seen by far more than the qualities spread; deeper says nothing more.
    pub const PRIOR_MEAN_DEPTH: f64 = 10.0;
    /// Fixed length-scales in unit-cube units: from a thousandth of the range to a thousand
    /// ranges (the MCMC's own range is 0.005 to 20).
    pub const LENGTH_SCALE: (f64, f64) = (1e-3, 1e3);
    /// A fixed signal variance, on standardised outputs (the MCMC's own range is 1e-3 to 1e3).
    pub const SIGNAL_VARIANCE: (f64, f64) = (1e-6, 1e6);
}

/// Why settings are unusable: the request's field and the rule it breaks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} {rule}, got {got}")]
pub struct SettingsError {
    pointer: &'static str,
    field: &'static str,
    rule: String,
    got: String,
}

impl SettingsError {
    fn new(pointer: &'static str, rule: impl Into<String>, got: impl std::fmt::Display) -> Self {
        Self {
            pointer,
            field: pointer.rsplit('/').next().unwrap_or(pointer),
            rule: rule.into(),
            got: got.to_string(),
        }
    }

    /// The JSON pointer of the create request's field at fault.
    pub fn pointer(&self) -> &'static str {
        self.pointer
    }
}

/// `value` in `[low, high]`, or the error for `pointer`.
fn within(pointer: &'static str, value: f64, low: f64, high: f64) -> Result<(), SettingsError> {
    if (low..=high).contains(&value) {
        return Ok(());
    }
    Err(SettingsError::new(
        pointer,
        format!("must be a number from {low} to {high}"),
        value,
    ))
}

/// A count in `[min, max]`, or the error for `pointer`.
fn count(pointer: &'static str, value: usize, min: usize, max: usize) -> Result<(), SettingsError> {
    if (min..=max).contains(&value) {
        return Ok(());
    }
    Err(SettingsError::new(
        pointer,
        format!("must be a whole number from {min} to {max}"),
        value,
    ))
}

/// Checks settings for a `dims`-dimensional study against [`bounds`].
pub fn validate(dims: usize, s: &EngineSettings) -> Result<(), SettingsError> {
    let per_parameter = |pointer, n: usize| {
        if n == dims {
            return Ok(());
        }
        Err(SettingsError::new(
            pointer,
            format!("must have one entry per parameter ({dims})"),
            format!("{n} entries"),
        ))
    };
    per_parameter("/input_noise", s.input_noise.len())?;
    for sd in &s.input_noise {
        within("/input_noise", *sd, 0.0, bounds::INPUT_NOISE)?;
    }
    within(
        "/sigma_point_k",
        s.sigma_point_k,
        0.0,
        bounds::SIGMA_POINT_K,
    )?;
    count(
        "/initial_design",
        s.initial_design,
        0,
        bounds::INITIAL_DESIGN,
    )?;
    let noise = s.observation_noise;
    if !(noise > 0.0 && noise <= bounds::OBSERVATION_NOISE) {
        return Err(SettingsError::new(
            "/observation_noise",
            format!(
                "must be positive and at most {:e}",
                bounds::OBSERVATION_NOISE
            ),
            noise,
        ));
    }
    let lambda = s.collision_penalty.lambda;
    within("/collision_penalty/lambda", lambda, 0.0, bounds::LAMBDA)?;
    within(
        "/min_separation",
        s.min_separation,
        0.0,
        bounds::MIN_SEPARATION,
    )?;
    count(
        "/stagnation_jump",
        s.stagnation_jump,
        0,
        bounds::STAGNATION_JUMP,
    )?;
    within(
        "/prior_mean_depth",
        s.prior_mean_depth,
        0.0,
        bounds::PRIOR_MEAN_DEPTH,
    )?;
    match &s.hyperparameters {
        Hyperparameters::Mcmc {
            particles,
            burn_in,
            sweeps,
        } => {
            count(
                "/hyperparameters/particles",
                *particles,
                1,
                bounds::PARTICLES,
            )?;
            count("/hyperparameters/burn_in", *burn_in, 0, bounds::BURN_IN)?;
            count("/hyperparameters/sweeps", *sweeps, 0, bounds::SWEEPS)?;
        }
        Hyperparameters::Map => {}
        Hyperparameters::Fixed {
            length_scales,
            signal_variance,
        } => {
            per_parameter("/hyperparameters/length_scales", length_scales.len())?;
            let (lo, hi) = bounds::LENGTH_SCALE;
            for l in length_scales {
                within("/hyperparameters/length_scales", *l, lo, hi)?;
            }
            let (lo, hi) = bounds::SIGNAL_VARIANCE;
            within("/hyperparameters/signal_variance", *signal_variance, lo, hi)?;
        }
    }
    Ok(())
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
    pub prior_mean_depth: Option<f64>,
    pub seed: Option<u64>,
}

/// The bits of a drawn seed: every integer up to 2^53 is a double.
const DRAWN_SEED_BITS: u32 = 53;

impl EngineSettings {
    /// The settings of a `dims`-dimensional study: `request`'s values, [`EngineSettings::defaults`]
    /// for the others, a fresh random seed when none is given (below 2^53, so that JavaScript,
    /// jq and every JSON parser that reads numbers as doubles copies it back exactly); checked.
    pub fn resolve(dims: usize, request: SettingsRequest) -> Result<Self, SettingsError> {
        let seed = request
            .seed
            .unwrap_or_else(|| rand::random::<u64>() >> (64 - DRAWN_SEED_BITS));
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
            prior_mean_depth: request
                .prior_mean_depth
                .unwrap_or(defaults.prior_mean_depth),
            ..defaults
        };
        validate(dims, &settings)?;
        Ok(settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drawn seed survives a trip through a double (JavaScript's and jq's numbers).
    #[test]
    fn a_drawn_seed_is_exact_as_a_double() {
        for _ in 0..1000 {
            let seed = EngineSettings::resolve(2, SettingsRequest::default())
                .unwrap()
                .seed;
            assert!(seed < 1 << 53 && seed as f64 as u64 == seed, "{seed}");
        }
    }
}
