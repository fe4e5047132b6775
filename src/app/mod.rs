//! The application service: the operations of the API (create, ask, tell, import, best,
//! predict, delete and the reads), between the HTTP handlers and the study rules. It owns the
//! database, the engine pool and the observation logs, takes and returns domain types, and
//! fails with an [`AppError`]; it knows nothing of HTTP.
//!
//! Everything that needs a study's engine (ask, best, predict) runs under the study's lock:
//! load the study and its data, call the engine off the async threads, persist what changed.

mod engines;
mod error;
mod gate;
mod observations;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use engines::EngineSlot;
pub use engines::{
    DEFAULT_ENGINE_TIMEOUT, ENGINE_POOL_CAPACITY, EngineCalls, EngineLimits, EnginePool,
    MAX_RUNNING_ENGINE_CALLS,
};
pub use error::AppError;
pub use gate::{Denied, Gate};
pub use observations::{ObservationLog, StudyData};

use crate::storage::{AskedTrial, Db, NewStudy, StudyLock, StudyRecord, TellResult, TrialRecord};
use crate::study::counts::MAX_TRIALS;
use crate::study::engine::{EngineError, Incumbent, Origin, Prediction, Suggestion};
use crate::study::lease;
use crate::study::outcome::QualityRange;
use crate::study::settings::SettingsRequest;
use crate::study::text::{self, MAX_TEXT};
use crate::study::{
    Engine, EngineSettings, Id, Outcome, Parameter, Space, TrialCounts, TrialOrigin, TrialState,
    Violation,
};

/// The most trials one ask may create.
pub const MAX_ASK: u32 = 64;

/// The most points one predict may evaluate.
pub const MAX_PREDICT: usize = 1000;

/// The most bytes a study's metadata may take, as compact JSON: labels (the object, the robot,
/// the operator), not data. Every read of the study parses it again, and a page of studies holds
/// up to a thousand, so without a bound one study's metadata near the request body's limit
/// would cost every list of studies a thousand times that.
pub const MAX_METADATA_BYTES: usize = 16 * 1024;

/// A study to create, as a request gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRequest {
    pub name: String,
    pub parameters: Vec<Parameter>,
    pub settings: SettingsRequest,
    pub budget: Option<u64>,
    /// Seconds an asked trial is held without a heartbeat (default
    /// [`lease::DEFAULT_LEASE_SECONDS`]).
    pub lease_seconds: Option<u32>,
    /// A JSON object kept with the study (an empty one when absent).
    pub metadata: Option<serde_json::Value>,
}

impl StudyRequest {
    /// The study to store: every field checked (all that is wrong, each at its pointer) and
    /// every absent setting at its default.
    pub fn checked(self) -> Result<NewStudy, Vec<Violation>> {
        let mut violations = Vec::new();
        let name = self.name.trim().to_owned();
        if let Err(detail) = text::check("name", &name, MAX_TEXT) {
            violations.push(Violation::new("/name", detail));
        }
        let space = Space::new(self.parameters)
            .map_err(|e| violations.push(Violation::new(e.pointer(), e.to_string())))
            .ok();
        let settings = space.as_ref().and_then(|space| {
            EngineSettings::resolve(space.dims(), self.settings)
                .map_err(|e| violations.push(Violation::new(e.pointer(), e.to_string())))
                .ok()
        });
        if let Some(budget) = self.budget
            && budget > MAX_TRIALS
        {
            violations.push(Violation::new(
                "/budget",
                format!(
                    "budget must be at most {MAX_TRIALS} (the most trials a study holds), got {budget}"
                ),
            ));
        }
        let lease_seconds = self.lease_seconds.unwrap_or(lease::DEFAULT_LEASE_SECONDS);
        if !(1..=lease::MAX_LEASE_SECONDS).contains(&lease_seconds) {
            violations.push(Violation::new(
                "/lease_seconds",
                format!(
                    "lease_seconds must be a whole number from 1 to {}, got {lease_seconds}",
                    lease::MAX_LEASE_SECONDS
                ),
            ));
        }
        let metadata = self
            .metadata
            .unwrap_or_else(|| serde_json::Value::Object(Default::default()));
        if !metadata.is_object() {
            violations.push(Violation::new(
                "/metadata",
                "metadata must be a JSON object",
            ));
        } else {
            let bytes = serde_json::to_vec(&metadata).map_or(usize::MAX, |b| b.len());
            if bytes > MAX_METADATA_BYTES {
                violations.push(Violation::new(
                    "/metadata",
                    format!(
                        "metadata must take at most {MAX_METADATA_BYTES} bytes as compact JSON, \
                         got {bytes}"
                    ),
                ));
            }
        }
        match (space, settings) {
            (Some(space), Some(settings)) if violations.is_empty() => Ok(NewStudy {
                name,
                space,
                settings,
                budget: self.budget,
                lease_seconds,
                metadata,
            }),
            _ => Err(violations),
        }
    }
}

/// A study and its trial counts.
#[derive(Debug, Clone)]
pub struct StudyView {
    pub study: StudyRecord,
    pub counts: TrialCounts,
}

/// A trial and what it contributes to the model now (none while pending, failed or abandoned).
#[derive(Debug, Clone)]
pub struct TrialView {
    pub trial: TrialRecord,
    pub target: Option<f64>,
}

/// The trials handed out by one ask.
#[derive(Debug, Clone)]
pub struct Asked {
    pub study: Arc<StudyRecord>,
    pub trials: Vec<TrialRecord>,
    /// The client's unfinished trials from an earlier ask.
    pub resumed: bool,
    /// The engine's share of the time (none when nothing was computed).
    pub engine_time: Option<Duration>,
}

/// An observed trial singled out as the current best.
#[derive(Debug, Clone, PartialEq)]
pub struct IncumbentView {
    pub trial_id: Id,
    pub unit: Vec<f64>,
    /// The trial's model target.
    pub target: f64,
    /// For the observed incumbent its target; for the unscented one u(x).
    pub value: f64,
}

/// Both incumbents of a study.
#[derive(Debug, Clone)]
pub struct BestView {
    pub study: Arc<StudyRecord>,
    pub observations: u64,
    pub observed: Option<IncumbentView>,
    pub unscented: Option<IncumbentView>,
}

/// The model's predictions at points given in the user's units.
#[derive(Debug, Clone)]
pub struct Predictions {
    /// The points, as given and in the unit cube, with the prediction at each.
    pub points: Vec<(BTreeMap<String, f64>, Vec<f64>, Prediction)>,
}

/// The application service.
pub struct StudyService {
    db: Db,
    engines: EnginePool,
    limits: EngineLimits,
}

impl StudyService {
    /// The service over `db`, its engine calls bounded by `limits`.
    pub fn new(db: Db, limits: EngineLimits) -> Self {
        Self {
            db,
            engines: EnginePool::default(),
            limits,
        }
    }

    /// Stops every running engine call at its next step and refuses new ones: the server is
    /// shutting down.
    pub fn shut_down(&self) {
        self.limits
            .shutdown
            .store(true, std::sync::atomic::Ordering::Relaxed);
    }

    /// The database, for operations outside studies (health, metrics).
    pub fn db(&self) -> &Db {
        &self.db
    }

    /// The engine pool.
    pub fn engines(&self) -> &EnginePool {
        &self.engines
    }

    /// The server's engine calls, running and waiting (for the metrics).
    pub fn engine_calls(&self) -> &EngineCalls {
        &self.limits.calls
    }

    /// Makes an API token: the record, and the secret to show once.
    pub async fn create_token(
        &self,
        name: &str,
        scope: crate::tokens::Scope,
    ) -> Result<(crate::storage::TokenRecord, String), AppError> {
        text::check("name", name, MAX_TEXT).map_err(|detail| AppError::invalid("/name", detail))?;
        let token = crate::tokens::generate();
        let record = self.db.create_token(name, scope, &token.hash).await?;
        tracing::info!(
            token = record.id,
            name,
            scope = scope.as_str(),
            "token created"
        );
        Ok((record, token.secret))
    }

    /// Every token (never their secrets).
    pub async fn tokens(&self) -> Result<Vec<crate::storage::TokenRecord>, AppError> {
        Ok(self.db.tokens().await?)
    }

    /// Revokes the token `id`.
    pub async fn revoke_token(&self, id: Id) -> Result<crate::storage::TokenRecord, AppError> {
        let revoked = self
            .db
            .revoke_token(id)
            .await?
            .ok_or(AppError::TokenNotFound(id))?;
        tracing::info!(token = id, "token revoked");
        Ok(revoked)
    }

    /// Checks a create request, fills in the defaults and stores the study.
    pub async fn create(&self, request: StudyRequest) -> Result<StudyView, AppError> {
        let new = request.checked().map_err(AppError::Invalid)?;
        let study = self.db.create_study(&new).await?;
        tracing::info!(study = study.id, name = %study.name, "study created");
        Ok(StudyView {
            study,
            counts: TrialCounts::default(),
        })
    }

    /// The study `id`, or [`AppError::StudyNotFound`].
    pub async fn study(&self, id: Id) -> Result<StudyRecord, AppError> {
        self.db.study(id).await?.ok_or(AppError::StudyNotFound(id))
    }

    /// The study `id` and its trial counts (leases that ran out counted as expired).
    pub async fn study_view(&self, id: Id) -> Result<StudyView, AppError> {
        let study = self.study(id).await?;
        self.db.expire_leases(Some(id)).await?;
        let counts = self.db.counts(id).await?;
        Ok(StudyView { study, counts })
    }

    /// One page of studies in creation order, and the number of all studies (leases that ran
    /// out counted as expired, but for those another statement is expiring or telling at that
    /// moment: the list does not wait for them, as one study's calls do).
    pub async fn studies(
        &self,
        limit: u32,
        offset: u64,
    ) -> Result<(Vec<StudyView>, u64), AppError> {
        self.db.expire_leases(None).await?;
        let (studies, total) = self.db.studies(limit, offset).await?;
        let views = studies
            .into_iter()
            .map(|(study, counts)| StudyView { study, counts })
            .collect();
        Ok((views, total))
    }

    /// Deletes a study and its trials.
    pub async fn delete(&self, id: Id) -> Result<(), AppError> {
        let slot = self.engines.slot(id);
        let mut slot = slot.lock().await;
        let deleted = self.db.delete_study(id).await?;
        slot.mark_deleted();
        self.engines.forget(id);
        if !deleted {
            return Err(AppError::StudyNotFound(id));
        }
        tracing::info!(study = id, "study deleted");
        Ok(())
    }

    /// Hands out `count` new trials, or the client's unfinished ones if it holds any. The
    /// engine call stops by `answer_by` (the request's own limit) as well as by its time limit.
    pub async fn ask(
        &self,
        id: Id,
        count: u32,
        client_id: Option<String>,
        answer_by: Instant,
    ) -> Result<Asked, AppError> {
        if !(1..=MAX_ASK).contains(&count) {
            return Err(AppError::invalid(
                "/count",
                format!("count must be between 1 and {MAX_ASK}, got {count}"),
            ));
        }
        if let Some(client) = &client_id {
            text::check("client_id", client, text::MAX_CLIENT_ID)
                .map_err(|detail| AppError::invalid("/client_id", detail))?;
        }
        // A study that does not exist gets no engine slot (each would push a live engine out).
        self.study(id).await?;
        let slot = self.engines.slot(id);
        let mut slot = slot.lock().await;
        // Held from reading the pending points to storing the new ones, across servers.
        let lock = self.db.lock_study(id).await?;
        // Trials whose lease ran out leave the fantasies and the budget before anything is read.
        self.db.expire_leases(Some(id)).await?;
        let study = slot.study(&self.db, id).await?;
        if let Some(client) = &client_id {
            let held = self.db.client_pending(id, client).await?;
            if !held.is_empty() {
                return Ok(Asked {
                    study,
                    trials: held,
                    resumed: true,
                    engine_time: None,
                });
            }
        }
        let log = slot.log(&self.db, &study).await?;
        log.counts()
            .check_budget(study.budget, u64::from(count))
            .map_err(|exhausted| AppError::BudgetExhausted {
                study_id: id,
                exhausted,
            })?;
        check_room(id, log.counts(), u64::from(count))?;
        let data = log.data(&study.settings);
        let (run, lock) = slot
            .run(
                &self.db,
                lock,
                &study,
                &self.limits,
                answer_by,
                move |engine| engine.suggest(&data.ask_context(), count as usize),
            )
            .await?;
        let trials = match asked_trials(&study, run.value, count) {
            Ok(trials) => trials,
            Err(e) => {
                slot.reset();
                return Err(e);
            }
        };
        let stored = self
            .db
            .insert_asked(
                lock,
                client_id.as_deref(),
                &trials,
                study.lease_seconds,
                run.refit.as_ref(),
            )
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
            study,
            trials: stored,
            resumed: false,
            engine_time: Some(run.elapsed),
        })
    }

    /// Tells a trial's outcome. Telling the outcome it already has returns it unchanged.
    pub async fn tell(
        &self,
        id: Id,
        trial_id: Id,
        outcome: Outcome,
    ) -> Result<(StudyRecord, TrialView), AppError> {
        let outcome = checked(outcome, "/outcome")?;
        let study = self.study(id).await?;
        let trial = match self.db.tell(id, trial_id, &outcome).await? {
            TellResult::Told(trial) => trial,
            TellResult::AlreadyFinished(trial) if trial.outcome.as_ref() == Some(&outcome) => trial,
            TellResult::AlreadyFinished(trial) => {
                return Err(AppError::OutcomeConflict {
                    trial_id,
                    stored: trial.outcome.unwrap_or(Outcome::Abandoned),
                });
            }
            TellResult::NotFound => {
                return Err(AppError::TrialNotFound {
                    study_id: id,
                    trial_id,
                });
            }
        };
        let view = self.view(&study, trial).await?;
        Ok((study, view))
    }

    /// Extends a pending trial's lease by the study's `lease_seconds` from now.
    pub async fn heartbeat(
        &self,
        id: Id,
        trial_id: Id,
    ) -> Result<(StudyRecord, TrialView), AppError> {
        let study = self.study(id).await?;
        self.db.expire_leases(Some(id)).await?;
        let Some((trial, extended)) = self.db.heartbeat(id, trial_id, study.lease_seconds).await?
        else {
            return Err(AppError::TrialNotFound {
                study_id: id,
                trial_id,
            });
        };
        if !extended {
            return Err(AppError::NotHeld {
                trial_id,
                state: trial.state,
                since: trial.finished_at.unwrap_or_default(),
            });
        }
        let view = self.view(&study, trial).await?;
        Ok((study, view))
    }

    /// Adds a finished trial at a point given in the user's units (tell without ask). Like
    /// an ask, it holds the study from counting its trials to storing the new one, so that
    /// concurrent imports and asks cannot take it past [`MAX_TRIALS`].
    pub async fn import(
        &self,
        id: Id,
        parameters: &BTreeMap<String, f64>,
        outcome: Outcome,
    ) -> Result<(StudyRecord, TrialView), AppError> {
        let study = self.study(id).await?;
        let point =
            unit_point(&study.space, parameters, "/parameters").map_err(AppError::Invalid)?;
        let outcome = checked(outcome, "/outcome")?;
        let slot = self.engines.slot(id);
        let mut slot = slot.lock().await;
        let lock = self.db.lock_study(id).await?;
        // Deleted while this waited for the lock (here or on another server): not found.
        slot.study(&self.db, id).await?;
        check_room(id, &self.db.counts(id).await?, 1)?;
        let trial = self.db.import(lock, &point, &outcome).await?;
        let view = self.view(&study, trial).await?;
        Ok((study, view))
    }

    /// One page of a study's trials in trial order, optionally only those in `state`, and the
    /// number of all such trials.
    pub async fn trials(
        &self,
        id: Id,
        state: Option<TrialState>,
        limit: u32,
        offset: u64,
    ) -> Result<(StudyRecord, Vec<TrialView>, u64), AppError> {
        let study = self.study(id).await?;
        self.db.expire_leases(Some(id)).await?;
        let (trials, total) = self.db.trials(id, state, limit, offset).await?;
        let qualities = self.db.quality_range(id).await?;
        let views = trials
            .into_iter()
            .map(|trial| view_with(&study, &qualities, trial))
            .collect();
        Ok((study, views, total))
    }

    /// One trial of a study.
    pub async fn trial(&self, id: Id, trial_id: Id) -> Result<(StudyRecord, TrialView), AppError> {
        let study = self.study(id).await?;
        self.db.expire_leases(Some(id)).await?;
        let trial = self
            .db
            .trial(id, trial_id)
            .await?
            .ok_or(AppError::TrialNotFound {
                study_id: id,
                trial_id,
            })?;
        let view = self.view(&study, trial).await?;
        Ok((study, view))
    }

    /// A trial as the API shows it. Only a collision's target depends on the qualities the
    /// study has seen (the penalty's scale), so only then are they read.
    async fn view(&self, study: &StudyRecord, trial: TrialRecord) -> Result<TrialView, AppError> {
        let qualities = match trial.outcome {
            Some(Outcome::Collision { .. }) => self.db.quality_range(study.id).await?,
            _ => QualityRange::default(),
        };
        Ok(view_with(study, &qualities, trial))
    }

    /// Both incumbents of the study (a refit stops by `answer_by`, as in [`Self::ask`]).
    pub async fn best(&self, id: Id, answer_by: Instant) -> Result<BestView, AppError> {
        self.study(id).await?;
        let slot = self.engines.slot(id);
        let mut slot = slot.lock().await;
        let lock = self.db.lock_study(id).await?;
        let study = slot.study(&self.db, id).await?;
        let data = slot.data(&self.db, &study).await?;
        let mut best = BestView {
            study: study.clone(),
            observations: data.observations.len() as u64,
            observed: None,
            unscented: None,
        };
        if data.observations.is_empty() {
            return Ok(best);
        }
        let observations = Arc::new(data.observations);
        let incumbents = {
            let observations = observations.clone();
            self.read_model(&mut slot, lock, &study, answer_by, move |engine| {
                engine.incumbents(&observations)
            })
            .await?
        };
        let incumbent = |i: &Incumbent| -> Result<IncumbentView, AppError> {
            let trial_id = *data.observed_trials.get(i.index).ok_or_else(|| {
                EngineError::Contract(format!("incumbent index {} out of range", i.index))
            })?;
            Ok(IncumbentView {
                trial_id,
                unit: i.x.clone(),
                target: observations[i.index].y,
                value: i.value,
            })
        };
        best.observed = incumbents.observed.as_ref().map(incumbent).transpose()?;
        best.unscented = incumbents.unscented.as_ref().map(incumbent).transpose()?;
        Ok(best)
    }

    /// The model's predictions at points given in the user's units (a refit stops by
    /// `answer_by`, as in [`Self::ask`]).
    pub async fn predict(
        &self,
        id: Id,
        points: Vec<BTreeMap<String, f64>>,
        answer_by: Instant,
    ) -> Result<Predictions, AppError> {
        let n = points.len();
        if !(1..=MAX_PREDICT).contains(&n) {
            return Err(AppError::invalid(
                "/points",
                format!("give between 1 and {MAX_PREDICT} points, got {n}"),
            ));
        }
        self.study(id).await?;
        let slot = self.engines.slot(id);
        let mut slot = slot.lock().await;
        let lock = self.db.lock_study(id).await?;
        let study = slot.study(&self.db, id).await?;
        // Every point's violations, not the first point's only.
        let mut units = Vec::with_capacity(points.len());
        let mut violations = Vec::new();
        for (i, p) in points.iter().enumerate() {
            match unit_point(&study.space, p, &format!("/points/{i}")) {
                Ok(unit) => units.push(unit),
                Err(errors) => violations.extend(errors),
            }
        }
        if !violations.is_empty() {
            return Err(AppError::Invalid(violations));
        }
        let data = slot.data(&self.db, &study).await?;
        if data.observations.is_empty() {
            return Err(AppError::NoObservations(id));
        }
        let units = Arc::new(units);
        let predictions = {
            let units = units.clone();
            self.read_model(&mut slot, lock, &study, answer_by, move |engine| {
                engine.predict(&data.observations, &units)
            })
            .await?
        };
        let points = points
            .into_iter()
            .zip(units.iter().cloned())
            .zip(predictions)
            .map(|((given, unit), p)| (given, unit, p))
            .collect();
        Ok(Predictions { points })
    }

    /// Runs a call that reads the model (best, predict) on the study's engine, stopped by its
    /// time limit or `answer_by`, and saves the chain state a refit moved (releasing `lock`).
    async fn read_model<R: Send + 'static>(
        &self,
        slot: &mut EngineSlot,
        lock: StudyLock,
        study: &StudyRecord,
        answer_by: Instant,
        call: impl FnOnce(&mut Engine) -> Result<R, EngineError> + Send + 'static,
    ) -> Result<R, AppError> {
        let (run, lock) = slot
            .run(&self.db, lock, study, &self.limits, answer_by, call)
            .await?;
        if let Err(e) = self.db.save_chain(lock, run.refit.as_ref()).await {
            // The engine moved on but its state was not saved: rebuild it from what was.
            slot.reset();
            return Err(e.into());
        }
        Ok(run.value)
    }
}

/// Whether `count` more trials fit the study (at most [`MAX_TRIALS`]).
fn check_room(id: Id, counts: &TrialCounts, count: u64) -> Result<(), AppError> {
    let held = counts.total();
    if held + count > MAX_TRIALS {
        return Err(AppError::StudyFull {
            study_id: id,
            held,
            max: MAX_TRIALS,
        });
    }
    Ok(())
}

/// `trial` with its target under `qualities`.
fn view_with(study: &StudyRecord, qualities: &QualityRange, trial: TrialRecord) -> TrialView {
    let penalty = &study.settings.collision_penalty;
    let target = trial
        .outcome
        .as_ref()
        .and_then(|o| o.target(penalty, qualities));
    TrialView { trial, target }
}

/// A told outcome, checked; a violation points into the request's outcome at `pointer`.
fn checked(outcome: Outcome, pointer: &str) -> Result<Outcome, AppError> {
    outcome
        .checked()
        .map_err(|e| AppError::invalid(format!("{pointer}{}", e.pointer()), e.to_string()))
}

/// A point given by parameter name, in the unit cube; violations point below `pointer`.
fn unit_point(
    space: &Space,
    assignment: &BTreeMap<String, f64>,
    pointer: &str,
) -> Result<Vec<f64>, Vec<Violation>> {
    space.unit_point(assignment).map_err(|violations| {
        violations
            .into_iter()
            .map(|v| Violation::new(format!("{pointer}{}", v.pointer), v.detail))
            .collect()
    })
}

/// The engine's suggestions as trials to store, after checking they are what was asked for.
fn asked_trials(
    study: &StudyRecord,
    suggestions: Vec<Suggestion>,
    count: u32,
) -> Result<Vec<AskedTrial>, AppError> {
    if suggestions.len() != count as usize {
        return Err(EngineError::Contract(format!(
            "asked for {count} suggestions, got {}",
            suggestions.len()
        ))
        .into());
    }
    suggestions
        .into_iter()
        .map(|s| {
            let inside = s.x.len() == study.space.dims()
                && s.x.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v));
            if !inside {
                return Err(EngineError::Contract(format!(
                    "suggested a point outside the unit cube: {:?}",
                    s.x
                ))
                .into());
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
