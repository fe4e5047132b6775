//! What a trial can end in, and what enters the model for it.

use serde::{Deserialize, Serialize};

/// The collision penalty of the paper (eq. 7): a collision with `n_j` colliding links and palm
/// enters the model as `-(1 - exp(-lambda n_j))`. With the penalty off a collision enters as 0,
/// the paper's "no CP" variant, which cannot tell a collision from a grasp that never touched.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CollisionPenalty {
    pub enabled: bool,
    pub lambda: f64,
}

impl Default for CollisionPenalty {
    fn default() -> Self {
        Self {
            enabled: true,
            lambda: 0.1,
        }
    }
}

impl CollisionPenalty {
    /// The model target of a collision with `contacts` colliding links.
    pub fn target(&self, contacts: u32) -> f64 {
        if self.enabled {
            -(1.0 - (-self.lambda * f64::from(contacts)).exp())
        } else {
            0.0
        }
    }
}

/// The observed result of a finished trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Outcome {
    /// A measured quality, maximised as is.
    Quality { value: f64 },
    /// The hand hit the object at placement; `contacts` links and palm intersected it.
    Collision { contacts: u32 },
    /// The trial could not be evaluated because of its parameters; left out of the model.
    Failed { reason: String },
    /// The trial was given up for reasons unrelated to its parameters; never modelled.
    Abandoned,
}

impl Outcome {
    /// The value this outcome contributes to the surrogate model, if any.
    pub fn target(&self, penalty: &CollisionPenalty) -> Option<f64> {
        match self {
            Outcome::Quality { value } => Some(*value),
            Outcome::Collision { contacts } => Some(penalty.target(*contacts)),
            Outcome::Failed { .. } | Outcome::Abandoned => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collision_penalty_follows_the_paper() {
        let on = CollisionPenalty::default();
        assert_eq!(on.target(0), 0.0);
        assert!((on.target(5) + (1.0 - (-0.5f64).exp())).abs() < 1e-15);
        assert!(on.target(20) < on.target(3));
        let off = CollisionPenalty {
            enabled: false,
            ..on
        };
        assert_eq!(off.target(7), 0.0);
    }

    #[test]
    fn failures_are_not_modelled() {
        let p = CollisionPenalty::default();
        assert_eq!(Outcome::Quality { value: 0.25 }.target(&p), Some(0.25));
        assert_eq!(
            Outcome::Failed {
                reason: "arm fault".into()
            }
            .target(&p),
            None
        );
        assert_eq!(Outcome::Abandoned.target(&p), None);
    }
}
