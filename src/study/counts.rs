//! How many trials a study has by state, and the budget rule.

use super::trial::{TrialOrigin, TrialState};

/// The most trials a study holds (asked and imported). The model's cost grows with the cube of
/// its observations: at 1000, one ask with the default MCMC model takes seconds on two cores;
/// far beyond, an ask would take longer than a client waits. A budget is at most this.
pub const MAX_TRIALS: u64 = 1000;

/// A study's trials counted by state, and those handed out by ask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrialCounts {
    pub pending: u64,
    pub completed: u64,
    pub failed: u64,
    pub abandoned: u64,
    pub expired: u64,
    /// Trials created by ask (imported ones are not): where the initial design stands.
    pub asked: u64,
    /// Trials created by ask and given back since: abandoned, or expired (their lease ran out).
    pub asked_given_back: u64,
}

/// The budget does not allow an ask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a budget of {budget} trials and {left} left; asked for {count}")]
pub struct BudgetExhausted {
    pub budget: u64,
    pub left: u64,
    pub count: u64,
}

impl TrialCounts {
    /// Counts `n` trials in `state` from `origin`.
    pub fn add(&mut self, state: TrialState, origin: TrialOrigin, n: u64) {
        *self.of_state(state) += n;
        if origin.asked() {
            self.asked += n;
            if gives_back(state) {
                self.asked_given_back += n;
            }
        }
    }

    /// A trial from `origin` moved from `from` to `to`.
    pub fn moved(&mut self, origin: TrialOrigin, from: TrialState, to: TrialState) {
        *self.of_state(from) -= 1;
        *self.of_state(to) += 1;
        if origin.asked() {
            self.asked_given_back += u64::from(gives_back(to));
            self.asked_given_back -= u64::from(gives_back(from));
        }
    }

    fn of_state(&mut self, state: TrialState) -> &mut u64 {
        match state {
            TrialState::Pending => &mut self.pending,
            TrialState::Completed => &mut self.completed,
            TrialState::Failed => &mut self.failed,
            TrialState::Abandoned => &mut self.abandoned,
            TrialState::Expired => &mut self.expired,
        }
    }

    pub fn total(&self) -> u64 {
        self.pending + self.completed + self.failed + self.abandoned + self.expired
    }

    /// What a budget counts: the trials handed out by ask and not given back (an abandoned or
    /// expired trial gives its place back; imported trials never take one).
    pub fn budget_used(&self) -> u64 {
        self.asked - self.asked_given_back
    }

    /// The trials ask may still hand out under `budget` (none without a budget).
    pub fn budget_left(&self, budget: Option<u64>) -> Option<u64> {
        budget.map(|b| b.saturating_sub(self.budget_used()))
    }

    /// Whether `count` more trials fit the budget.
    pub fn check_budget(&self, budget: Option<u64>, count: u64) -> Result<(), BudgetExhausted> {
        match (budget, self.budget_left(budget)) {
            (Some(budget), Some(left)) if count > left => Err(BudgetExhausted {
                budget,
                left,
                count,
            }),
            _ => Ok(()),
        }
    }
}

/// Whether a trial in `state` gave its place in the budget back.
fn gives_back(state: TrialState) -> bool {
    matches!(state, TrialState::Abandoned | TrialState::Expired)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abandoned_trials_give_their_place_back_and_imports_take_none() {
        let mut c = TrialCounts::default();
        c.add(TrialState::Completed, TrialOrigin::InitialDesign, 3);
        c.add(TrialState::Pending, TrialOrigin::Acquisition, 2);
        c.add(TrialState::Completed, TrialOrigin::Imported, 5);
        assert_eq!((c.asked, c.budget_used(), c.total()), (5, 5, 10));
        c.moved(
            TrialOrigin::Acquisition,
            TrialState::Pending,
            TrialState::Abandoned,
        );
        assert_eq!((c.pending, c.abandoned, c.budget_used()), (1, 1, 4));
        assert_eq!(c.budget_left(Some(6)), Some(2));
        assert_eq!(c.budget_left(None), None);
        assert!(c.check_budget(Some(6), 2).is_ok());
        assert_eq!(
            c.check_budget(Some(6), 3),
            Err(BudgetExhausted {
                budget: 6,
                left: 2,
                count: 3
            })
        );
        assert!(c.check_budget(None, 1000).is_ok());
        // An expired trial gives its place back too, and takes it again when told late.
        c.moved(
            TrialOrigin::Acquisition,
            TrialState::Pending,
            TrialState::Expired,
        );
        assert_eq!((c.pending, c.expired, c.budget_used()), (0, 1, 3));
        c.moved(
            TrialOrigin::Acquisition,
            TrialState::Expired,
            TrialState::Completed,
        );
        assert_eq!((c.expired, c.completed, c.budget_used()), (0, 9, 4));
    }
}
