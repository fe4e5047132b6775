//! Trials: where one is in its life and where its point came from.

use super::outcome::Outcome;

/// Identifier of a study or a trial.
pub type Id = i64;

/// Where a trial is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrialState {
    /// Asked, not yet told.
    Pending,
    /// Told a quality or a collision; in the model.
    Completed,
    /// Could not be evaluated because of its parameters; left out of the model.
    Failed,
    /// Given up for reasons unrelated to its parameters; never modelled, never re-suggested.
    Abandoned,
    /// Its lease ran out before a tell (see [`super::lease`]): no longer held, out of the
    /// budget and the fantasies, its point free again; a late tell is still accepted.
    Expired,
}

impl TrialState {
    pub const ALL: [TrialState; 5] = [
        TrialState::Pending,
        TrialState::Completed,
        TrialState::Failed,
        TrialState::Abandoned,
        TrialState::Expired,
    ];

    /// The state's name in storage and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            TrialState::Pending => "pending",
            TrialState::Completed => "completed",
            TrialState::Failed => "failed",
            TrialState::Abandoned => "abandoned",
            TrialState::Expired => "expired",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|state| state.as_str() == s)
    }

    /// Whether the trial is waiting for a tell (pending, or expired and still tellable).
    pub fn untold(self) -> bool {
        matches!(self, TrialState::Pending | TrialState::Expired)
    }

    /// The state a trial told `outcome` is in.
    pub fn of(outcome: &Outcome) -> Self {
        match outcome {
            Outcome::Quality { .. } | Outcome::Collision { .. } => TrialState::Completed,
            Outcome::Failed { .. } => TrialState::Failed,
            Outcome::Abandoned => TrialState::Abandoned,
        }
    }
}

/// Where a trial's point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrialOrigin {
    /// A Latin hypercube point of the initial design, handed out by ask.
    InitialDesign,
    /// The maximiser of the acquisition function, handed out by ask.
    Acquisition,
    /// A uniform random point, handed out by ask: past the initial design while nothing is
    /// modelled yet, or the stagnation guard's jump.
    Random,
    /// Told without ask.
    Imported,
}

impl TrialOrigin {
    pub const ALL: [TrialOrigin; 4] = [
        TrialOrigin::InitialDesign,
        TrialOrigin::Acquisition,
        TrialOrigin::Random,
        TrialOrigin::Imported,
    ];

    /// The origin's name in storage and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            TrialOrigin::InitialDesign => "initial_design",
            TrialOrigin::Acquisition => "acquisition",
            TrialOrigin::Random => "random",
            TrialOrigin::Imported => "imported",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|origin| origin.as_str() == s)
    }

    /// Whether the trial was handed out by ask (and so counts towards the budget).
    pub fn asked(self) -> bool {
        self != TrialOrigin::Imported
    }
}
