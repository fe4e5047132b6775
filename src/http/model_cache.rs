//! The model data of one study, kept between engine calls and brought up to date from what
//! changed in the database: the trials created since the last look, and the trials that were
//! pending then. A told trial never changes again, so nothing else can have changed. This keeps
//! the storage work of an ask proportional to what happened since the previous one.

use std::collections::BTreeMap;

use crate::storage::{Db, StorageError, StudyRecord, TrialRecord};
use crate::study::engine::Observation;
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
}

#[derive(Debug, Default)]
pub struct ModelCache {
    /// The largest trial id applied; every trial up to it is known.
    last_seen: Id,
    observations: BTreeMap<Id, Observation>,
    pending: BTreeMap<Id, Vec<f64>>,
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
            self.apply(trial, study);
        }
        Ok(())
    }

    fn apply(&mut self, trial: TrialRecord, study: &StudyRecord) {
        let asked = trial.origin != TrialOrigin::Imported;
        if trial.id > self.last_seen {
            self.last_seen = trial.id;
            self.asked += u64::from(asked);
        }
        self.pending.remove(&trial.id);
        match trial.state {
            TrialState::Pending => {
                self.pending.insert(trial.id, trial.point);
            }
            TrialState::Completed => {
                let penalty = &study.settings.collision_penalty;
                if let Some(y) = trial.outcome.as_ref().and_then(|o| o.target(penalty)) {
                    let observation = Observation { x: trial.point, y };
                    self.observations.insert(trial.id, observation);
                }
            }
            // Seen once: either new, or leaving the watched pending trials.
            TrialState::Abandoned => self.asked_abandoned += u64::from(asked),
            TrialState::Failed => {}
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

    pub fn data(&self) -> ModelData {
        ModelData {
            observations: self.observations.values().cloned().collect(),
            observed_trials: self.observations.keys().copied().collect(),
            pending: self.pending.values().cloned().collect(),
        }
    }
}
