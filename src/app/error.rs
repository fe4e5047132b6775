//! Why an operation of the application service failed.

use super::engines::MAX_RUNNING_ENGINE_CALLS;
use crate::storage::StorageError;
use crate::study::counts::BudgetExhausted;
use crate::study::engine::EngineError;
use crate::study::{Id, Outcome, TrialState, Violation};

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
    /// An engine call ran past its time limit and was stopped; no trial was stored, but the
    /// work it completed on the model's fit was (see `kept`).
    #[error("{}", engine_timeout_detail(*study_id, *allowed, *by_request, *kept))]
    EngineTimeout {
        study_id: Id,
        /// The time the call had: the engine's time limit, or less when the request's own
        /// limit came first.
        allowed: std::time::Duration,
        /// Whether the request's limit, not the engine's, stopped the call.
        by_request: bool,
        /// None when nothing was kept; otherwise the chain sweeps the model's fit still owes
        /// (0: the fit is complete), stored so that the next call continues from there.
        kept: Option<usize>,
    },
    #[error("the server is shutting down; ask again once it is back")]
    ShuttingDown,
    /// A study stored before its settings' bounds existed, with a value beyond them.
    #[error(
        "study {study_id} was stored with settings beyond today's bounds ({reason}); its trials \
         can be read and told, but it cannot run the engine: create a new study and import them"
    )]
    SettingsOutOfBounds { study_id: Id, reason: String },
    /// A heartbeat for a trial that is no longer held: expired (`lease-expired`), or told or
    /// abandoned (`trial-finished`).
    #[error(
        "trial {trial_id} is {} (since {since}): it is no longer held, a heartbeat cannot \
         extend it; {}",
        state.as_str(),
        not_held_advice(*state)
    )]
    NotHeld {
        trial_id: Id,
        state: TrialState,
        since: String,
    },
    #[error("there is no token {0}")]
    TokenNotFound(Id),
    /// The study holds as many trials as a study may.
    #[error("study {study_id} holds {held} trials; a study holds at most {max}")]
    StudyFull { study_id: Id, held: u64, max: u64 },
}

/// What a client whose heartbeat found its trial in `state` can still do.
fn not_held_advice(state: TrialState) -> &'static str {
    match state {
        TrialState::Expired | TrialState::Pending => {
            "tell its outcome all the same (a late tell is accepted) or ask again"
        }
        TrialState::Completed | TrialState::Failed => "its outcome was told already",
        TrialState::Abandoned => "it was abandoned; ask again for another trial",
    }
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

/// An engine timeout's detail: what stopped the call, and what was kept of its work.
fn engine_timeout_detail(
    study_id: Id,
    allowed: std::time::Duration,
    by_request: bool,
    kept: Option<usize>,
) -> String {
    if by_request && allowed.is_zero() {
        return format!(
            "study {study_id}'s engine became free only when this request's --request-timeout \
             had (all but) run out (other calls ran first: on this study, or the server's \
             engine calls on other studies, of which it runs at most {MAX_RUNNING_ENGINE_CALLS} \
             at once), so its engine call did not run and nothing was stored: send the request \
             again"
        );
    }
    let by = if by_request {
        " (the time left of this request's --request-timeout, which came before the engine's \
         own limit)"
    } else {
        ""
    };
    // Tenths of a second, or milliseconds below one (a limit of 1 ms is not "0.0 s").
    let secs = allowed.as_secs_f64();
    let precision = if secs < 1.0 { 3 } else { 1 };
    format!(
        "the engine needed more than {secs:.precision$} s for study {study_id} and was \
         stopped{by}; {}",
        kept_detail(kept)
    )
}

/// What an engine timeout's detail says was kept of the call's work.
fn kept_detail(kept: Option<usize>) -> String {
    const TOO_LONG: &str = "settings (particles, burn_in, sweeps) or its number of observations \
        make one engine call too long for this server's --engine-timeout";
    match kept {
        None => format!("nothing was stored. The study's {TOO_LONG}"),
        Some(0) => format!(
            "no trial was stored, but the model's fit was: the same request again starts from \
             it. If it stops again, the study's {TOO_LONG}"
        ),
        Some(sweeps) => format!(
            "no trial was stored, but the hyperparameter fit's progress was ({sweeps} chain \
             sweeps still to run): the same request again continues it. If every try stops, \
             the study's {TOO_LONG}"
        ),
    }
}
