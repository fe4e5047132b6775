//! The optimisation engine of one study: from settings and observations to the next points,
//! the incumbents and predictions. Synchronous and free of I/O; all points are in the unit cube.

use serde::{Deserialize, Serialize};

use super::settings::{EngineSettings, Hyperparameters};

/// One modelled observation: a unit-cube point and its model target (quality, or penalised
/// collision; see [`super::outcome::Outcome::target`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub x: Vec<f64>,
    pub y: f64,
}

/// Where a suggested point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Origin {
    /// Point `index` of the Latin hypercube initial design.
    InitialDesign { index: usize },
    /// The maximiser of the acquisition function.
    Acquisition,
}

/// A point proposed for evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Suggestion {
    pub x: Vec<f64>,
    pub origin: Origin,
}

/// An observed point singled out as the current best.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Incumbent {
    /// Index into the observations passed in.
    pub index: usize,
    pub x: Vec<f64>,
    /// For the observed incumbent: its target. For the unscented one: u(x) (paper eq. 8).
    pub value: f64,
}

/// Both incumbents: BO's best observed target and UBO's best unscented outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Incumbents {
    pub observed: Option<Incumbent>,
    pub unscented: Option<Incumbent>,
}

/// The mixture's prediction at one point, on the raw target scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    pub mean: f64,
    pub std: f64,
    /// Expected improvement over the strategy's incumbent value.
    pub ei: f64,
    /// Unscented expected improvement (sigma-point average of EI).
    pub uei: f64,
}

/// The persistent part of the hyperparameter sampler: the chain's last state. Storage keeps it
/// so that a restarted server continues a study exactly where it stopped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainState {
    /// Number of observations of the last fit.
    pub observations: usize,
    /// The particles of the last fit, each the log hyperparameters in sampler order.
    pub particles: Vec<Vec<f64>>,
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
    #[error("fixed hyperparameters need {dims} positive length-scales and a positive signal variance")]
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

/// The engine of one study. It caches the fitted model between calls; everything it returns is a
/// deterministic function of its settings, the chain state it was restored with, and the
/// sequence of calls it received.
pub struct Engine {
    dims: usize,
    settings: EngineSettings,
    chain: Option<ChainState>,
}

impl Engine {
    /// A new engine for a `dims`-dimensional study.
    pub fn new(dims: usize, settings: EngineSettings) -> Result<Self, SettingsError> {
        Self::restore(dims, settings, None)
    }

    /// An engine that continues a saved hyperparameter chain.
    pub fn restore(
        dims: usize,
        settings: EngineSettings,
        chain: Option<ChainState>,
    ) -> Result<Self, SettingsError> {
        validate(dims, &settings)?;
        Ok(Self {
            dims,
            settings,
            chain,
        })
    }

    pub fn dims(&self) -> usize {
        self.dims
    }

    pub fn settings(&self) -> &EngineSettings {
        &self.settings
    }

    /// The chain state to persist after a call that refitted the model.
    pub fn chain_state(&self) -> Option<&ChainState> {
        self.chain.as_ref()
    }

    /// Proposes `count` points. `asked` is how many points this study has handed out before
    /// (initial-design points are served while `asked < initial_design`); `pending` are points
    /// handed out and not yet told, entered as fantasies at the mixture mean so that every
    /// suggestion differs from them.
    pub fn suggest(
        &mut self,
        asked: usize,
        observations: &[Observation],
        pending: &[Vec<f64>],
        count: usize,
    ) -> Vec<Suggestion> {
        let _ = (asked, observations, pending, count);
        todo!("engine under construction")
    }

    /// Both incumbents for these observations (none when there are none).
    pub fn incumbents(&mut self, observations: &[Observation]) -> Incumbents {
        let _ = observations;
        todo!("engine under construction")
    }

    /// The mixture's mean, standard deviation, EI and UEI at `points`.
    pub fn predict(&mut self, observations: &[Observation], points: &[Vec<f64>]) -> Vec<Prediction> {
        let _ = (observations, points);
        todo!("engine under construction")
    }
}
