//! The model data of one study, kept between engine calls and brought up to date from what
//! changed in the database: the trials created since the last look, and the trials that were
//! pending then. A told trial never changes again, so nothing else can have changed. This keeps
//! the storage work of an ask proportional to what happened since the previous one.

use std::collections::BTreeMap;

use crate::storage::{Db, StorageError, StudyRecord, TrialRecord};
use crate::study::engine::Observation;
use crate::study::outcome::QualityRange;
use crate::study::stagnation::{self, Step};
use crate::study::{EngineSettings, Outcome};
use crate::wire::{Id, TrialOrigin, TrialState};

/// What the engine needs of a study's trials.
#[derive(Debug, Clone, Default)]
pub struct ModelData {
    /// Completed trials in trial order with their model targets.
    pub observations: Vec<Observation>,
    /// The trial of each observation.
    pub observed_trials: Vec<Id>,
    /// The points of pending trials.
    pub pending: Vec<Vec<f64>>,
    /// Whether the stagnation guard calls for a random jump.
    pub jump: bool,
}

/// A completed trial as the model sees it.
#[derive(Debug, Clone)]
struct Modelled {
    point: Vec<f64>,
    outcome: Outcome,
    origin: TrialOrigin,
}

/// A pending trial.
#[derive(Debug, Clone)]
struct Pending {
    point: Vec<f64>,
    origin: TrialOrigin,
}

#[derive(Debug, Default)]
pub struct ModelCache {
    /// The largest trial id applied; every trial up to it is known.
    last_seen: Id,
    modelled: BTreeMap<Id, Modelled>,
    pending: BTreeMap<Id, Pending>,
    qualities: QualityRange,
    /// Trials created by ask.
    asked: u64,
    /// Trials created by ask and abandoned.
    asked_abandoned: u64,
}

impl ModelCache {
    /// Applies what changed in the database since the last refresh.
    pub async fn refresh(&mut self, db: &Db, study: &StudyRecord) -> Result<(), StorageError> {
        let watched: Vec<Id> = self.pending.keys().copied().collect();
        let changed = db
            .trials_changed(study.id, self.last_seen, &watched)
            .await?;
        for trial in changed {
            self.apply(trial);
        }
        Ok(())
    }

    fn apply(&mut self, trial: TrialRecord) {
        let asked = trial.origin != TrialOrigin::Imported;
        if trial.id > self.last_seen {
            self.last_seen = trial.id;
            self.asked += u64::from(asked);
        }
        self.pending.remove(&trial.id);
        match (trial.state, trial.outcome) {
            (TrialState::Pending, _) => {
                let pending = Pending {
                    point: trial.point,
                    origin: trial.origin,
                };
                self.pending.insert(trial.id, pending);
            }
            (TrialState::Completed, Some(outcome)) => {
                if let Some(q) = outcome.quality() {
                    self.qualities.include(q);
                }
                let modelled = Modelled {
                    point: trial.point,
                    outcome,
                    origin: trial.origin,
                };
                self.modelled.insert(trial.id, modelled);
            }
            // Seen once: either new, or leaving the watched pending trials.
            (TrialState::Abandoned, _) => self.asked_abandoned += u64::from(asked),
            (TrialState::Completed | TrialState::Failed, _) => {}
        }
    }

    /// Trials created by ask, abandoned ones included: where the initial design stands.
    pub fn asked(&self) -> u64 {
        self.asked
    }

    /// Trials created by ask and not abandoned: what the budget counts.
    pub fn budget_used(&self) -> u64 {
        self.asked - self.asked_abandoned
    }

    /// The model data under `settings`: targets (the collision penalty scaled by the qualities
    /// seen so far), pending points and the stagnation guard's verdict.
    pub fn data(&self, settings: &EngineSettings) -> ModelData {
        let penalty = &settings.collision_penalty;
        let targets: Vec<(Id, &Modelled, f64)> = self
            .modelled
            .iter()
            .filter_map(|(id, m)| Some((*id, m, m.outcome.target(penalty, &self.qualities)?)))
            .collect();
        let steps: Vec<Step> = targets
            .iter()
            .map(|(_, m, y)| Step {
                target: *y,
                model_based: m.origin == TrialOrigin::Acquisition,
                jump: m.origin == TrialOrigin::Random,
            })
            .collect();
        let jump_pending = self
            .pending
            .values()
            .any(|p| p.origin == TrialOrigin::Random);
        ModelData {
            jump: stagnation::jump_due(
                &steps,
                jump_pending,
                settings.observation_noise,
                settings.stagnation_jump,
            ),
            observations: targets
                .iter()
                .map(|(_, m, y)| Observation {
                    x: m.point.clone(),
                    y: *y,
                })
                .collect(),
            observed_trials: targets.iter().map(|(id, _, _)| *id).collect(),
            pending: self.pending.values().map(|p| p.point.clone()).collect(),
        }
    }
}
