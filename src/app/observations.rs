//! The observation log of one study: its trials as the engine needs them, kept between engine
//! calls and brought up to date from what changed in the database (the trials created since
//! the last look, and the trials that were pending then; a told trial never changes again, so
//! nothing else can have changed). This keeps the storage work of an ask proportional to what
//! happened since the previous one.

use std::collections::BTreeMap;

use crate::storage::{Db, StorageError, StudyRecord, TrialRecord};
use crate::study::engine::{AskContext, Observation};
use crate::study::outcome::QualityRange;
use crate::study::stagnation::{self, Step};
use crate::study::{EngineSettings, Id, Outcome, TrialCounts, TrialOrigin, TrialState};

/// A study's data as the engine takes it.
#[derive(Debug, Clone, Default)]
pub struct StudyData {
    /// How many points the study has handed out by ask.
    pub asked: usize,
    /// Completed trials in trial order with their model targets.
    pub observations: Vec<Observation>,
    /// The trial of each observation.
    pub observed_trials: Vec<Id>,
    /// The points of pending trials.
    pub pending: Vec<Vec<f64>>,
    /// Whether the stagnation guard calls for a random jump.
    pub jump: bool,
}

impl StudyData {
    /// What the engine is told when asked for points.
    pub fn ask_context(&self) -> AskContext<'_> {
        AskContext {
            asked: self.asked,
            observations: &self.observations,
            pending: &self.pending,
            jump: self.jump,
        }
    }
}

/// A trial as the log keeps it: its point, origin, state and, once told, its outcome.
#[derive(Debug, Clone)]
struct Logged {
    point: Vec<f64>,
    origin: TrialOrigin,
    state: TrialState,
    outcome: Option<Outcome>,
}

#[derive(Debug, Default)]
pub struct ObservationLog {
    /// The largest trial id applied; every trial up to it is known.
    last_seen: Id,
    completed: BTreeMap<Id, Logged>,
    /// Trials that can still change: pending, or expired (a late tell may still come).
    untold: BTreeMap<Id, Logged>,
    qualities: QualityRange,
    counts: TrialCounts,
}

impl ObservationLog {
    /// Applies what changed in the database since the last refresh.
    pub async fn refresh(&mut self, db: &Db, study: &StudyRecord) -> Result<(), StorageError> {
        let watched: Vec<Id> = self.untold.keys().copied().collect();
        let changed = db
            .trials_changed(study.id, self.last_seen, &watched)
            .await?;
        for trial in changed {
            self.apply(trial);
        }
        Ok(())
    }

    fn apply(&mut self, trial: TrialRecord) {
        if trial.id > self.last_seen {
            self.last_seen = trial.id;
            self.counts.add(trial.state, trial.origin, 1);
        } else if let Some(was) = self.untold.remove(&trial.id) {
            self.counts.moved(trial.origin, was.state, trial.state);
        }
        let logged = Logged {
            point: trial.point,
            origin: trial.origin,
            state: trial.state,
            outcome: trial.outcome,
        };
        match trial.state {
            TrialState::Pending | TrialState::Expired => {
                self.untold.insert(trial.id, logged);
            }
            TrialState::Completed => {
                if let Some(q) = logged.outcome.as_ref().and_then(Outcome::quality) {
                    self.qualities.include(q);
                }
                self.completed.insert(trial.id, logged);
            }
            TrialState::Failed | TrialState::Abandoned => {}
        }
    }

    /// The study's trial counts.
    pub fn counts(&self) -> &TrialCounts {
        &self.counts
    }

    /// The study's data under `settings`: model targets (the collision penalty scaled by the
    /// qualities seen so far), pending points and the stagnation guard's verdict.
    pub fn data(&self, settings: &EngineSettings) -> StudyData {
        let penalty = &settings.collision_penalty;
        let targets: Vec<(Id, &Logged, f64)> = self
            .completed
            .iter()
            .filter_map(|(id, t)| {
                let y = t.outcome.as_ref()?.target(penalty, &self.qualities)?;
                Some((*id, t, y))
            })
            .collect();
        let steps: Vec<Step> = targets
            .iter()
            .map(|(_, t, y)| Step {
                target: *y,
                model_based: t.origin == TrialOrigin::Acquisition,
                jump: t.origin == TrialOrigin::Random,
            })
            .collect();
        let pending = || {
            self.untold
                .values()
                .filter(|t| t.state == TrialState::Pending)
        };
        let jump_pending = pending().any(|t| t.origin == TrialOrigin::Random);
        StudyData {
            asked: self.counts.asked as usize,
            observations: targets
                .iter()
                .map(|(_, t, y)| Observation {
                    x: t.point.clone(),
                    y: *y,
                })
                .collect(),
            observed_trials: targets.iter().map(|(id, _, _)| *id).collect(),
            pending: pending().map(|t| t.point.clone()).collect(),
            jump: stagnation::jump_due(
                &steps,
                jump_pending,
                settings.observation_noise,
                settings.stagnation_jump,
            ),
        }
    }
}
