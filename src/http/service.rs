//! The operations that need a study's engine (ask, best, predict), each run under the study's
//! lock: load the study and its model data, call the engine off the async threads, persist what
//! changed, render the answer.

use std::sync::Arc;
use std::time::Duration;

use crate::storage::{AskedTrial, StudyRecord};
use crate::study::engine::{AskContext, Incumbent, Origin, Suggestion};
use crate::wire::{self, Id, TrialOrigin};

use super::AppState;
use super::convert;
use super::error::ApiError;

/// The most trials one ask may create.
pub const MAX_ASK: u32 = 64;

/// The most points one predict may evaluate.
pub const MAX_PREDICT: usize = 1000;

/// The answer to an ask, and the engine's share of its time (none when nothing was computed).
pub struct Asked {
    pub response: wire::AskResponse,
    pub engine_time: Option<Duration>,
}

/// Hands out `count` new trials, or the client's unfinished ones if it holds any.
pub async fn ask(
    state: &AppState,
    study_id: Id,
    request: wire::AskRequest,
) -> Result<Asked, ApiError> {
    let count = request.count;
    if !(1..=MAX_ASK).contains(&count) {
        return Err(ApiError::invalid(
            "/count",
            format!("count must be between 1 and {MAX_ASK}, got {count}"),
        ));
    }
    let client_id = convert::client_id(request.client_id)?;
    let slot = state.engines.slot(study_id);
    let mut slot = slot.lock().await;
    let study = slot.study(&state.db, study_id).await?;
    if let Some(client) = &client_id {
        let held = state.db.client_pending(study_id, client).await?;
        if !held.is_empty() {
            return Ok(Asked {
                response: wire::AskResponse {
                    trials: held
                        .iter()
                        .map(|t| convert::pending_trial(t, &study))
                        .collect(),
                    resumed: true,
                },
                engine_time: None,
            });
        }
    }
    let model = slot.model(&state.db, &study).await?;
    check_budget(&study, model.budget_used(), count)?;
    let asked = model.asked() as usize;
    let data = model.data(&study.settings);
    let run = slot
        .run(&study, move |engine| {
            let context = AskContext {
                asked,
                observations: &data.observations,
                pending: &data.pending,
                jump: data.jump,
            };
            engine.suggest(&context, count as usize)
        })
        .await?;
    let trials = match asked_trials(&study, run.value, count) {
        Ok(trials) => trials,
        Err(e) => {
            slot.reset();
            return Err(e);
        }
    };
    let stored = state
        .db
        .insert_asked(study_id, client_id.as_deref(), &trials, run.refit.as_ref())
        .await;
    let stored = match stored {
        Ok(stored) => stored,
        Err(e) => {
            // The engine moved on but its state was not saved: rebuild it from what was.
            slot.reset();
            return Err(e.into());
        }
    };
    Ok(Asked {
        response: wire::AskResponse {
            trials: stored
                .iter()
                .map(|t| convert::pending_trial(t, &study))
                .collect(),
            resumed: false,
        },
        engine_time: Some(run.elapsed),
    })
}

/// Ask may hand out trials while those asked and not abandoned stay within the budget.
fn check_budget(study: &StudyRecord, used: u64, count: u32) -> Result<(), ApiError> {
    let Some(budget) = study.budget else {
        return Ok(());
    };
    let left = budget.saturating_sub(used);
    if u64::from(count) <= left {
        return Ok(());
    }
    Err(ApiError::BudgetExhausted {
        detail: format!(
            "study {} has a budget of {budget} trials and {left} left; asked for {count}",
            study.id
        ),
    })
}

/// The engine's suggestions as trials to store, after checking they are what was asked for.
fn asked_trials(
    study: &StudyRecord,
    suggestions: Vec<Suggestion>,
    count: u32,
) -> Result<Vec<AskedTrial>, ApiError> {
    if suggestions.len() != count as usize {
        return Err(ApiError::Engine(format!(
            "asked for {count} suggestions, got {}",
            suggestions.len()
        )));
    }
    suggestions
        .into_iter()
        .map(|s| {
            let inside = s.x.len() == study.space.dims()
                && s.x.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v));
            if !inside {
                return Err(ApiError::Engine(format!(
                    "suggested a point outside the unit cube: {:?}",
                    s.x
                )));
            }
            let (origin, design_index) = match s.origin {
                Origin::InitialDesign { index } => (TrialOrigin::InitialDesign, Some(index as u32)),
                Origin::Acquisition => (TrialOrigin::Acquisition, None),
                Origin::Random => (TrialOrigin::Random, None),
            };
            Ok(AskedTrial {
                origin,
                design_index,
                point: s.x,
            })
        })
        .collect()
}

/// Both incumbents of the study.
pub async fn best(state: &AppState, study_id: Id) -> Result<wire::Best, ApiError> {
    let slot = state.engines.slot(study_id);
    let mut slot = slot.lock().await;
    let study = slot.study(&state.db, study_id).await?;
    let data = slot.model_data(&state.db, &study).await?;
    let mut best = wire::Best {
        strategy: convert::strategy(study.settings.strategy),
        observations: data.observations.len() as u64,
        observed: None,
        unscented: None,
    };
    if data.observations.is_empty() {
        return Ok(best);
    }
    let observations = Arc::new(data.observations);
    let run = {
        let observations = observations.clone();
        slot.run(&study, move |engine| engine.incumbents(&observations))
            .await?
    };
    save_refit(state, &study, run.refit.as_ref()).await?;
    let incumbent = |i: &Incumbent| -> Result<wire::Incumbent, ApiError> {
        let trial_id = *data
            .observed_trials
            .get(i.index)
            .ok_or_else(|| ApiError::Engine(format!("incumbent index {} out of range", i.index)))?;
        Ok(wire::Incumbent {
            trial_id,
            parameters: convert::assignment(&study.space, &i.x),
            unit: i.x.clone(),
            target: observations[i.index].y,
            value: i.value,
        })
    };
    best.observed = run.value.observed.as_ref().map(incumbent).transpose()?;
    best.unscented = run.value.unscented.as_ref().map(incumbent).transpose()?;
    Ok(best)
}

/// The model's predictions at the given points.
pub async fn predict(
    state: &AppState,
    study_id: Id,
    request: wire::PredictRequest,
) -> Result<wire::PredictResponse, ApiError> {
    let n = request.points.len();
    if !(1..=MAX_PREDICT).contains(&n) {
        return Err(ApiError::invalid(
            "/points",
            format!("give between 1 and {MAX_PREDICT} points, got {n}"),
        ));
    }
    let slot = state.engines.slot(study_id);
    let mut slot = slot.lock().await;
    let study = slot.study(&state.db, study_id).await?;
    let units = request
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| convert::unit_point(&study.space, p, &format!("/points/{i}")))
        .collect::<Result<Vec<_>, _>>()?;
    let data = slot.model_data(&state.db, &study).await?;
    if data.observations.is_empty() {
        return Err(ApiError::NoObservations(study_id));
    }
    let units = Arc::new(units);
    let run = {
        let units = units.clone();
        slot.run(&study, move |engine| {
            engine.predict(&data.observations, &units)
        })
        .await?
    };
    save_refit(state, &study, run.refit.as_ref()).await?;
    let predictions = request
        .points
        .into_iter()
        .zip(units.iter())
        .zip(run.value)
        .map(|((parameters, unit), p)| wire::PointPrediction {
            parameters,
            unit: unit.clone(),
            mean: p.mean,
            std: p.std,
            ei: p.ei,
            uei: p.uei,
        })
        .collect();
    Ok(wire::PredictResponse { predictions })
}

async fn save_refit(
    state: &AppState,
    study: &StudyRecord,
    refit: Option<&crate::study::engine::ChainState>,
) -> Result<(), ApiError> {
    if let Some(chain) = refit {
        state.db.save_chain(study.id, chain).await?;
    }
    Ok(())
}
