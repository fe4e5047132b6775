//! Between wire types and the study rules: validation of what comes in, rendering of what goes
//! out. Everything a request carries is checked here before it reaches storage or the engine.

use crate::storage::{NewStudy, StudyRecord, TrialCounts, TrialRecord};
use crate::study::engine::{SettingsError, validate};
use crate::study::outcome::{PenaltyScale, QualityRange};
use crate::study::settings::SigmaPointBounds;
use crate::study::space::SpaceError;
use crate::study::{
    self, CollisionPenalty, EngineSettings, Hyperparameters, Outcome, Parameter, Space, Strategy,
};
use crate::wire;

use super::error::ApiError;

/// The longest study name, client id or failure reason accepted.
const MAX_TEXT: usize = 1000;

/// Validates a create request and fills in the defaults.
pub fn new_study(request: wire::StudyCreate) -> Result<NewStudy, ApiError> {
    let name = request.name.trim();
    if name.is_empty() || name.len() > MAX_TEXT {
        return Err(ApiError::invalid(
            "/name",
            format!("name must be 1 to {MAX_TEXT} characters, not blank"),
        ));
    }
    let parameters = request
        .parameters
        .iter()
        .map(|p| Parameter {
            name: p.name.clone(),
            low: p.low,
            high: p.high,
        })
        .collect();
    let space = Space::new(parameters).map_err(space_error)?;
    let dims = space.dims();
    let strategy = match request.strategy {
        wire::Strategy::Ubo => Strategy::Ubo,
        wire::Strategy::Bo => Strategy::Bo,
    };
    let defaults =
        EngineSettings::defaults(dims, strategy, request.seed.unwrap_or_else(rand::random));
    let metadata = request
        .metadata
        .unwrap_or_else(|| serde_json::Value::Object(Default::default()));
    if !metadata.is_object() {
        return Err(ApiError::invalid(
            "/metadata",
            "metadata must be a JSON object",
        ));
    }
    let penalty = request.collision_penalty.unwrap_or_default();
    let settings = EngineSettings {
        input_noise: match request.input_noise {
            None => defaults.input_noise.clone(),
            Some(wire::InputNoise::Uniform(s)) => vec![s; dims],
            Some(wire::InputNoise::PerParameter(v)) => v,
        },
        sigma_point_k: request.sigma_point_k.unwrap_or(defaults.sigma_point_k),
        sigma_points: request
            .sigma_points
            .map_or(defaults.sigma_points, sigma_point_bounds),
        initial_design: request
            .initial_design
            .map_or(defaults.initial_design, |n| n as usize),
        observation_noise: request
            .observation_noise
            .unwrap_or(defaults.observation_noise),
        collision_penalty: CollisionPenalty {
            enabled: penalty.enabled,
            lambda: penalty.lambda,
            scale: match penalty.scale {
                wire::PenaltyScale::Qualities => PenaltyScale::Qualities,
                wire::PenaltyScale::Absolute => PenaltyScale::Absolute,
            },
        },
        min_separation: request.min_separation.unwrap_or(defaults.min_separation),
        stagnation_jump: request
            .stagnation_jump
            .map_or(defaults.stagnation_jump, |n| n as usize),
        hyperparameters: match request.hyperparameters {
            None => defaults.hyperparameters.clone(),
            Some(wire::Hyperparameters::Mcmc {
                particles,
                burn_in,
                sweeps,
            }) => mcmc(&defaults.hyperparameters, particles, burn_in, sweeps),
            Some(wire::Hyperparameters::Map) => Hyperparameters::Map,
            Some(wire::Hyperparameters::Fixed {
                length_scales,
                signal_variance,
            }) => Hyperparameters::Fixed {
                length_scales,
                signal_variance,
            },
        },
        ..defaults
    };
    validate(dims, &settings).map_err(settings_error)?;
    Ok(NewStudy {
        name: name.to_owned(),
        space,
        settings,
        budget: request.budget.map(u64::from),
        metadata,
    })
}

/// MCMC settings with the given numbers, the engine's defaults for the others.
fn mcmc(
    defaults: &Hyperparameters,
    particles: Option<u32>,
    burn_in: Option<u32>,
    sweeps: Option<u32>,
) -> Hyperparameters {
    let (p, b, s) = match defaults {
        Hyperparameters::Mcmc {
            particles,
            burn_in,
            sweeps,
        } => (*particles, *burn_in, *sweeps),
        _ => (10, 100, 1),
    };
    Hyperparameters::Mcmc {
        particles: particles.map_or(p, |n| n as usize),
        burn_in: burn_in.map_or(b, |n| n as usize),
        sweeps: sweeps.map_or(s, |n| n as usize),
    }
}

fn space_error(e: SpaceError) -> ApiError {
    let pointer = match &e {
        SpaceError::DuplicateName(name) | SpaceError::Bounds { name, .. } => {
            format!("/parameters/{}", escape_pointer(name))
        }
        _ => "/parameters".to_owned(),
    };
    ApiError::invalid(pointer, e.to_string())
}

fn settings_error(e: SettingsError) -> ApiError {
    let pointer = match e {
        SettingsError::InputNoiseLength { .. } | SettingsError::InputNoise => "/input_noise",
        SettingsError::SigmaPointK => "/sigma_point_k",
        SettingsError::ObservationNoise => "/observation_noise",
        SettingsError::Lambda => "/collision_penalty/lambda",
        SettingsError::Particles => "/hyperparameters/particles",
        SettingsError::MinSeparation => "/min_separation",
        SettingsError::FixedHyperparameters { .. } => "/hyperparameters",
    };
    ApiError::invalid(pointer, e.to_string())
}

fn escape_pointer(key: &str) -> String {
    key.replace('~', "~0").replace('/', "~1")
}

/// A told outcome, checked: a quality must be finite, a failure needs a reason.
pub fn outcome(outcome: wire::Outcome, pointer: &str) -> Result<Outcome, ApiError> {
    Ok(match outcome {
        wire::Outcome::Quality { value } if !value.is_finite() => {
            return Err(ApiError::invalid(
                format!("{pointer}/value"),
                "a quality must be a finite number",
            ));
        }
        wire::Outcome::Quality { value } => Outcome::Quality { value },
        wire::Outcome::Collision { contacts } => Outcome::Collision { contacts },
        wire::Outcome::Failed { reason } if reason.len() > MAX_TEXT => {
            return Err(ApiError::invalid(
                format!("{pointer}/reason"),
                format!("a failure reason must be at most {MAX_TEXT} characters"),
            ));
        }
        wire::Outcome::Failed { reason } => Outcome::Failed { reason },
        wire::Outcome::Abandoned => Outcome::Abandoned,
    })
}

/// A client id, checked.
pub fn client_id(client_id: Option<String>) -> Result<Option<String>, ApiError> {
    match client_id {
        Some(id) if id.is_empty() || id.len() > MAX_TEXT => Err(ApiError::invalid(
            "/client_id",
            format!("client_id must be 1 to {MAX_TEXT} characters"),
        )),
        other => Ok(other),
    }
}

pub fn outcome_to_wire(outcome: &Outcome) -> wire::Outcome {
    match outcome {
        Outcome::Quality { value } => wire::Outcome::Quality { value: *value },
        Outcome::Collision { contacts } => wire::Outcome::Collision {
            contacts: *contacts,
        },
        Outcome::Failed { reason } => wire::Outcome::Failed {
            reason: reason.clone(),
        },
        Outcome::Abandoned => wire::Outcome::Abandoned,
    }
}

/// A point given by parameter name, mapped into the unit cube. Every parameter must be present,
/// no other name may be, and each value must be finite and inside its bounds.
pub fn unit_point(
    space: &Space,
    assignment: &wire::Assignment,
    pointer: &str,
) -> Result<Vec<f64>, ApiError> {
    let mut errors = Vec::new();
    for name in assignment.keys() {
        if !space.parameters().iter().any(|p| &p.name == name) {
            errors.push(wire::FieldError {
                pointer: format!("{pointer}/{}", escape_pointer(name)),
                detail: format!("the study has no parameter '{name}'"),
            });
        }
    }
    let mut values = Vec::with_capacity(space.dims());
    for p in space.parameters() {
        match assignment.get(&p.name) {
            Some(v) => values.push(*v),
            None => errors.push(wire::FieldError {
                pointer: format!("{pointer}/{}", escape_pointer(&p.name)),
                detail: format!("parameter '{}' is missing", p.name),
            }),
        }
    }
    if errors.is_empty() {
        match space.to_unit(&values) {
            Ok(unit) => return Ok(unit),
            Err(e) => errors.push(wire::FieldError {
                pointer: match &e {
                    SpaceError::OutOfBounds { name, .. } | SpaceError::NotFinite { name } => {
                        format!("{pointer}/{}", escape_pointer(name))
                    }
                    _ => pointer.to_owned(),
                },
                detail: e.to_string(),
            }),
        }
    }
    let detail = errors
        .iter()
        .map(|e| e.detail.as_str())
        .collect::<Vec<_>>()
        .join("; ");
    Err(ApiError::Invalid { detail, errors })
}

/// A unit-cube point in the user's units, by parameter name.
pub fn assignment(space: &Space, unit: &[f64]) -> wire::Assignment {
    space
        .parameters()
        .iter()
        .map(|p| p.name.clone())
        .zip(space.from_unit(unit))
        .collect()
}

fn sigma_point_bounds(bounds: wire::SigmaPointBounds) -> SigmaPointBounds {
    match bounds {
        wire::SigmaPointBounds::Clipped => SigmaPointBounds::Clipped,
        wire::SigmaPointBounds::Unclipped => SigmaPointBounds::Unclipped,
    }
}

/// A pending trial (it has no target yet).
pub fn pending_trial(record: &TrialRecord, study: &StudyRecord) -> wire::Trial {
    trial(record, study, &QualityRange::default())
}

/// A trial, its target computed with the qualities the study has seen.
pub fn trial(record: &TrialRecord, study: &StudyRecord, qualities: &QualityRange) -> wire::Trial {
    wire::Trial {
        id: record.id,
        study_id: record.study_id,
        state: record.state,
        origin: record.origin,
        design_index: record.design_index,
        client_id: record.client_id.clone(),
        parameters: assignment(&study.space, &record.point),
        unit: record.point.clone(),
        outcome: record.outcome.as_ref().map(outcome_to_wire),
        target: record
            .outcome
            .as_ref()
            .and_then(|o| o.target(&study.settings.collision_penalty, qualities)),
        created_at: record.created_at.clone(),
        finished_at: record.finished_at.clone(),
    }
}

pub fn progress(study: &StudyRecord, c: &TrialCounts) -> wire::Progress {
    wire::Progress {
        pending: c.pending,
        completed: c.completed,
        failed: c.failed,
        abandoned: c.abandoned,
        total: c.total(),
        asked: c.asked,
        budget: study.budget,
        budget_left: study
            .budget
            .map(|b| b.saturating_sub(c.asked_not_abandoned)),
    }
}

pub fn study(record: &StudyRecord, counts: &TrialCounts) -> wire::Study {
    let s = &record.settings;
    wire::Study {
        id: record.id,
        name: record.name.clone(),
        parameters: record
            .space
            .parameters()
            .iter()
            .map(|p| wire::ParameterSpec {
                name: p.name.clone(),
                low: p.low,
                high: p.high,
            })
            .collect(),
        settings: wire::StudySettings {
            strategy: strategy(s.strategy),
            input_noise: s.input_noise.clone(),
            sigma_point_k: s.sigma_point_k,
            sigma_points: match s.sigma_points {
                SigmaPointBounds::Clipped => wire::SigmaPointBounds::Clipped,
                SigmaPointBounds::Unclipped => wire::SigmaPointBounds::Unclipped,
            },
            initial_design: s.initial_design as u32,
            observation_noise: s.observation_noise,
            collision_penalty: wire::CollisionPenalty {
                enabled: s.collision_penalty.enabled,
                lambda: s.collision_penalty.lambda,
                scale: match s.collision_penalty.scale {
                    PenaltyScale::Qualities => wire::PenaltyScale::Qualities,
                    PenaltyScale::Absolute => wire::PenaltyScale::Absolute,
                },
            },
            min_separation: s.min_separation,
            stagnation_jump: s.stagnation_jump as u32,
            hyperparameters: match &s.hyperparameters {
                Hyperparameters::Mcmc {
                    particles,
                    burn_in,
                    sweeps,
                } => wire::Hyperparameters::Mcmc {
                    particles: Some(*particles as u32),
                    burn_in: Some(*burn_in as u32),
                    sweeps: Some(*sweeps as u32),
                },
                Hyperparameters::Map => wire::Hyperparameters::Map,
                Hyperparameters::Fixed {
                    length_scales,
                    signal_variance,
                } => wire::Hyperparameters::Fixed {
                    length_scales: length_scales.clone(),
                    signal_variance: *signal_variance,
                },
            },
            seed: s.seed,
        },
        metadata: record.metadata.clone(),
        created_at: record.created_at.clone(),
        progress: progress(record, counts),
    }
}

pub fn strategy(strategy: study::Strategy) -> wire::Strategy {
    match strategy {
        Strategy::Ubo => wire::Strategy::Ubo,
        Strategy::Bo => wire::Strategy::Bo,
    }
}
