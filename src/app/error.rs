//! Why an operation of the application service failed.

use crate::storage::StorageError;
use crate::study::counts::BudgetExhausted;
use crate::study::engine::EngineError;
use crate::study::{Id, Outcome, Violation};

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error("study {0} does not exist")]
    StudyNotFound(Id),
    #[error("study {study_id} has no trial {trial_id}")]
    TrialNotFound { study_id: Id, trial_id: Id },
    #[error("study {study_id} has {exhausted}")]
    BudgetExhausted {
        study_id: Id,
        exhausted: BudgetExhausted,
    },
    #[error(
        "trial {trial_id} was already told a different outcome: {}",
        outcome_json(stored)
    )]
    OutcomeConflict { trial_id: Id, stored: Outcome },
    #[error("study {0} has no completed trial yet; the model needs at least one")]
    NoObservations(Id),
    /// The request's values are unusable; each violation points at one.
    #[error("{}", summary(.0))]
    Invalid(Vec<Violation>),
    #[error(transparent)]
    Storage(#[from] StorageError),
    #[error("the optimisation engine failed: {0}")]
    Engine(#[from] EngineError),
}

impl AppError {
    /// One violation at `pointer`.
    pub fn invalid(pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        AppError::Invalid(vec![Violation::new(pointer, detail)])
    }
}

/// The outcome as the API shows it.
fn outcome_json(outcome: &Outcome) -> String {
    serde_json::to_string(outcome).unwrap_or_default()
}

fn summary(violations: &[Violation]) -> String {
    violations
        .iter()
        .map(|v| v.detail.as_str())
        .collect::<Vec<_>>()
        .join("; ")
}
