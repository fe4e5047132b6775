//! The boundary between the wire types (the API's JSON) and the domain: `From` conversions in
//! both directions, and the rendering of the application service's views.

use crate::app::{BestView, IncumbentView, Predictions, StudyRequest, StudyView, TrialView};
use crate::storage::{StudyRecord, TokenRecord};
use crate::study::outcome::{CollisionPenalty, PenaltyScale};
use crate::study::settings::{
    HyperparametersRequest, InputNoise, PenaltyRequest, SettingsRequest, SigmaPointBounds,
};
use crate::study::{Hyperparameters, Outcome, Parameter, Strategy, TrialOrigin, TrialState};
use crate::tokens::Scope;
use crate::wire;

/// Both directions of a conversion between a wire enum and a domain enum of the same variants.
macro_rules! same_variants {
    ($wire:ty, $domain:ty, [$($variant:ident),+ $(,)?]) => {
        impl From<$wire> for $domain {
            fn from(v: $wire) -> Self {
                match v {
                    $(<$wire>::$variant => <$domain>::$variant,)+
                }
            }
        }
        impl From<$domain> for $wire {
            fn from(v: $domain) -> Self {
                match v {
                    $(<$domain>::$variant => <$wire>::$variant,)+
                }
            }
        }
    };
}

same_variants!(wire::Strategy, Strategy, [Ubo, Bo]);
same_variants!(
    wire::SigmaPointBounds,
    SigmaPointBounds,
    [Unclipped, Clipped]
);
same_variants!(wire::PenaltyScale, PenaltyScale, [Qualities, Absolute]);
same_variants!(wire::TokenScope, Scope, [Read, Write, Admin]);
same_variants!(
    wire::TrialState,
    TrialState,
    [Pending, Completed, Failed, Abandoned, Expired]
);
same_variants!(
    wire::TrialOrigin,
    TrialOrigin,
    [InitialDesign, Acquisition, Random, Imported]
);

impl From<wire::ParameterSpec> for Parameter {
    fn from(p: wire::ParameterSpec) -> Self {
        Parameter {
            name: p.name,
            low: p.low,
            high: p.high,
        }
    }
}

impl From<&Parameter> for wire::ParameterSpec {
    fn from(p: &Parameter) -> Self {
        wire::ParameterSpec {
            name: p.name.clone(),
            low: p.low,
            high: p.high,
        }
    }
}

impl From<wire::InputNoise> for InputNoise {
    fn from(n: wire::InputNoise) -> Self {
        match n {
            wire::InputNoise::Uniform(s) => InputNoise::Uniform(s),
            wire::InputNoise::PerParameter(v) => InputNoise::PerParameter(v),
        }
    }
}

impl From<wire::CollisionPenalty> for PenaltyRequest {
    fn from(p: wire::CollisionPenalty) -> Self {
        PenaltyRequest {
            enabled: p.enabled,
            lambda: p.lambda,
            scale: p.scale.map(Into::into),
        }
    }
}

impl From<&CollisionPenalty> for wire::CollisionPenalty {
    fn from(p: &CollisionPenalty) -> Self {
        wire::CollisionPenalty {
            enabled: Some(p.enabled),
            lambda: Some(p.lambda),
            scale: Some(p.scale.into()),
        }
    }
}

impl From<wire::Hyperparameters> for HyperparametersRequest {
    fn from(h: wire::Hyperparameters) -> Self {
        let size = |n: Option<u32>| n.map(|n| n as usize);
        match h {
            wire::Hyperparameters::Mcmc {
                particles,
                burn_in,
                sweeps,
            } => HyperparametersRequest::Mcmc {
                particles: size(particles),
                burn_in: size(burn_in),
                sweeps: size(sweeps),
            },
            wire::Hyperparameters::Map {} => HyperparametersRequest::Map,
            wire::Hyperparameters::Fixed {
                length_scales,
                signal_variance,
            } => HyperparametersRequest::Fixed {
                length_scales,
                signal_variance,
            },
        }
    }
}

impl From<&Hyperparameters> for wire::Hyperparameters {
    fn from(h: &Hyperparameters) -> Self {
        let count = |n: usize| Some(n as u32);
        match h {
            Hyperparameters::Mcmc {
                particles,
                burn_in,
                sweeps,
            } => wire::Hyperparameters::Mcmc {
                particles: count(*particles),
                burn_in: count(*burn_in),
                sweeps: count(*sweeps),
            },
            Hyperparameters::Map => wire::Hyperparameters::Map {},
            Hyperparameters::Fixed {
                length_scales,
                signal_variance,
            } => wire::Hyperparameters::Fixed {
                length_scales: length_scales.clone(),
                signal_variance: *signal_variance,
            },
        }
    }
}

impl From<wire::StudyCreate> for StudyRequest {
    fn from(r: wire::StudyCreate) -> Self {
        StudyRequest {
            name: r.name,
            parameters: r.parameters.into_iter().map(Into::into).collect(),
            settings: SettingsRequest {
                strategy: r.strategy.map(Into::into),
                input_noise: r.input_noise.map(Into::into),
                sigma_point_k: r.sigma_point_k,
                sigma_points: r.sigma_points.map(Into::into),
                initial_design: r.initial_design.map(|n| n as usize),
                observation_noise: r.observation_noise,
                collision_penalty: r.collision_penalty.map(Into::into),
                hyperparameters: r.hyperparameters.map(Into::into),
                min_separation: r.min_separation,
                stagnation_jump: r.stagnation_jump.map(|n| n as usize),
                prior_mean_depth: r.prior_mean_depth,
                seed: r.seed,
            },
            budget: r.budget.map(u64::from),
            lease_seconds: r.lease_seconds,
            metadata: r.metadata,
        }
    }
}

impl From<&StudyRecord> for wire::StudySettings {
    fn from(study: &StudyRecord) -> Self {
        let s = &study.settings;
        wire::StudySettings {
            strategy: s.strategy.into(),
            input_noise: s.input_noise.clone(),
            sigma_point_k: s.sigma_point_k,
            sigma_points: s.sigma_points.into(),
            initial_design: s.initial_design as u32,
            observation_noise: s.observation_noise,
            collision_penalty: (&s.collision_penalty).into(),
            hyperparameters: (&s.hyperparameters).into(),
            min_separation: s.min_separation,
            stagnation_jump: s.stagnation_jump as u32,
            prior_mean_depth: s.prior_mean_depth,
            seed: s.seed,
            lease_seconds: study.lease_seconds,
        }
    }
}

impl From<wire::Outcome> for Outcome {
    fn from(o: wire::Outcome) -> Self {
        match o {
            wire::Outcome::Quality { value } => Outcome::Quality { value },
            wire::Outcome::Collision { contacts } => Outcome::Collision { contacts },
            wire::Outcome::Failed { reason } => Outcome::Failed { reason },
            wire::Outcome::Abandoned {} => Outcome::Abandoned,
        }
    }
}

impl From<&Outcome> for wire::Outcome {
    fn from(o: &Outcome) -> Self {
        match o {
            Outcome::Quality { value } => wire::Outcome::Quality { value: *value },
            Outcome::Collision { contacts } => wire::Outcome::Collision {
                contacts: *contacts,
            },
            Outcome::Failed { reason } => wire::Outcome::Failed {
                reason: reason.clone(),
            },
            Outcome::Abandoned => wire::Outcome::Abandoned {},
        }
    }
}

impl From<&StudyView> for wire::Progress {
    fn from(v: &StudyView) -> Self {
        let c = &v.counts;
        wire::Progress {
            pending: c.pending,
            completed: c.completed,
            failed: c.failed,
            abandoned: c.abandoned,
            expired: c.expired,
            total: c.total(),
            asked: c.asked,
            budget: v.study.budget,
            budget_left: c.budget_left(v.study.budget),
        }
    }
}

impl From<&StudyView> for wire::Study {
    fn from(v: &StudyView) -> Self {
        let s = &v.study;
        wire::Study {
            id: s.id,
            name: s.name.clone(),
            parameters: s.space.parameters().iter().map(Into::into).collect(),
            settings: s.into(),
            metadata: s.metadata.clone(),
            created_at: s.created_at.clone(),
            progress: v.into(),
        }
    }
}

/// A trial of `study` as the API shows it.
pub fn trial(study: &StudyRecord, view: &TrialView) -> wire::Trial {
    let t = &view.trial;
    wire::Trial {
        id: t.id,
        study_id: t.study_id,
        state: t.state.into(),
        origin: t.origin.into(),
        design_index: t.design_index,
        client_id: t.client_id.clone(),
        parameters: study.space.assignment(&t.point),
        unit: t.point.clone(),
        outcome: t.outcome.as_ref().map(Into::into),
        target: view.target,
        created_at: t.created_at.clone(),
        finished_at: t.finished_at.clone(),
        lease_expires_at: t.lease_expires_at.clone(),
    }
}

/// A trial of `study` that has no target (a pending one).
pub fn untold_trial(study: &StudyRecord, record: &crate::storage::TrialRecord) -> wire::Trial {
    trial(
        study,
        &TrialView {
            trial: record.clone(),
            target: None,
        },
    )
}

impl From<&BestView> for wire::Best {
    fn from(b: &BestView) -> Self {
        let incumbent = |i: &IncumbentView| wire::Incumbent {
            trial_id: i.trial_id,
            parameters: b.study.space.assignment(&i.unit),
            unit: i.unit.clone(),
            target: i.target,
            value: i.value,
        };
        wire::Best {
            strategy: b.study.settings.strategy.into(),
            observations: b.observations,
            observed: b.observed.as_ref().map(incumbent),
            unscented: b.unscented.as_ref().map(incumbent),
        }
    }
}

impl From<Predictions> for wire::PredictResponse {
    fn from(p: Predictions) -> Self {
        wire::PredictResponse {
            predictions: p
                .points
                .into_iter()
                .map(|(parameters, unit, p)| wire::PointPrediction {
                    parameters,
                    unit,
                    mean: p.mean,
                    std: p.std,
                    ei: p.ei,
                    uei: p.uei,
                })
                .collect(),
        }
    }
}

impl From<&TokenRecord> for wire::Token {
    fn from(t: &TokenRecord) -> Self {
        wire::Token {
            id: t.id,
            name: t.name.clone(),
            scope: t.scope.into(),
            created_at: t.created_at.clone(),
            revoked_at: t.revoked_at.clone(),
        }
    }
}
