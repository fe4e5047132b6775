//! What a trial can end in, and what enters the model for it.

use serde::{Deserialize, Serialize};

/// How large a collision's penalty is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PenaltyScale {
    /// The penalty follows the qualities the study has seen: a collision enters as
    /// `q_min - (q_max - q_min) (1 - exp(-lambda n_j))` (see [`QualityRange::scale`]), so that
    /// the penalty and the qualities stay on one scale whatever units the qualities come in.
    #[default]
    Qualities,
    /// The paper's eq. 7 as written: `-(1 - exp(-lambda n_j))`, whatever the qualities' scale.
    Absolute,
}

/// The collision penalty of the paper (eq. 7): a collision with `n_j` colliding links and palm
/// enters the model as `-(1 - exp(-lambda n_j))`, or, scaled by the qualities seen (the default,
/// ours), as `q_min - (q_max - q_min) (1 - exp(-lambda n_j))`. With the penalty off a collision
/// enters as 0, the paper's "no CP" variant, which cannot tell a collision from a grasp that
/// never touched.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CollisionPenalty {
    pub enabled: bool,
    pub lambda: f64,
    pub scale: PenaltyScale,
}

/// The paper's lambda.
pub const DEFAULT_LAMBDA: f64 = 0.1;

impl Default for CollisionPenalty {
    fn default() -> Self {
        Self {
            enabled: true,
            lambda: DEFAULT_LAMBDA,
            scale: PenaltyScale::default(),
        }
    }
}

/// The lowest and highest quality a study has observed, which scale the collision penalty.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QualityRange {
    range: Option<(f64, f64)>,
}

impl QualityRange {
    /// The range of `qualities` (none when there are none).
    pub fn of(qualities: impl IntoIterator<Item = f64>) -> Self {
        let mut range = Self::default();
        qualities.into_iter().for_each(|q| range.include(q));
        range
    }

    /// Adds one quality.
    pub fn include(&mut self, q: f64) {
        self.range = Some(match self.range {
            None => (q, q),
            Some((lo, hi)) => (lo.min(q), hi.max(q)),
        });
    }

    /// The anchor and size of a scaled penalty: (q_min, q_max - q_min). Until the qualities
    /// spread, the paper's absolute form: anchor 0, size the largest |q| seen, or 1.
    pub fn scale(&self) -> (f64, f64) {
        match self.range {
            Some((lo, hi)) if hi > lo => (lo, hi - lo),
            Some((q, _)) if q != 0.0 => (0.0, q.abs()),
            _ => (0.0, 1.0),
        }
    }
}

impl CollisionPenalty {
    /// The model target of a collision with `contacts` colliding links, given the qualities seen.
    pub fn target(&self, contacts: u32, qualities: &QualityRange) -> f64 {
        if !self.enabled {
            return 0.0;
        }
        let shape = 1.0 - (-self.lambda * f64::from(contacts)).exp();
        match self.scale {
            PenaltyScale::Absolute => -shape,
            PenaltyScale::Qualities => {
                let (anchor, size) = qualities.scale();
                anchor - size * shape
            }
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

/// The largest |quality| accepted. The model standardises qualities by their mean and
/// standard deviation: with |q| up to 1e100 the sum of the squares of a study's qualities stays
/// far inside the range of a 64-bit float (up to about 1e308), where larger ones overflow it
/// (1e200 squared is infinite) and leave the model without a finite mean.
pub const MAX_QUALITY: f64 = 1e100;

/// Why a told outcome is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OutcomeError {
    #[error(
        "a quality must be a finite number between -{MAX_QUALITY:e} and {MAX_QUALITY:e}, got {0}"
    )]
    Quality(f64),
    #[error("a failure reason must be at most {max} characters, got {got}", max = super::text::MAX_TEXT)]
    Reason { got: usize },
    /// A NUL character: no text column of PostgreSQL can store one, so neither backend takes it.
    #[error("a failure reason must not contain a NUL character (U+0000)")]
    ReasonNul,
}

impl OutcomeError {
    /// The pointer of the field at fault, inside the outcome object.
    pub fn pointer(&self) -> &'static str {
        match self {
            OutcomeError::Quality(_) => "/value",
            OutcomeError::Reason { .. } | OutcomeError::ReasonNul => "/reason",
        }
    }
}

impl Outcome {
    /// The outcome, if the model and storage can take it: a quality finite and within
    /// [`MAX_QUALITY`], a failure reason of bounded length without NUL characters.
    pub fn checked(self) -> Result<Self, OutcomeError> {
        match &self {
            Outcome::Quality { value } if value.is_nan() || value.abs() > MAX_QUALITY => {
                Err(OutcomeError::Quality(*value))
            }
            Outcome::Failed { reason } => match super::text::length(reason) {
                got if got > super::text::MAX_TEXT => Err(OutcomeError::Reason { got }),
                _ if reason.contains('\0') => Err(OutcomeError::ReasonNul),
                _ => Ok(self),
            },
            _ => Ok(self),
        }
    }

    /// The value this outcome contributes to the surrogate model, if any, given the range of
    /// the qualities the study has seen.
    pub fn target(&self, penalty: &CollisionPenalty, qualities: &QualityRange) -> Option<f64> {
        match self {
            Outcome::Quality { value } => Some(*value),
            Outcome::Collision { contacts } => Some(penalty.target(*contacts, qualities)),
            Outcome::Failed { .. } | Outcome::Abandoned => None,
        }
    }

    /// The measured quality, for quality outcomes.
    pub fn quality(&self) -> Option<f64> {
        match self {
            Outcome::Quality { value } => Some(*value),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_absolute_penalty_follows_the_paper() {
        let on = CollisionPenalty {
            scale: PenaltyScale::Absolute,
            ..CollisionPenalty::default()
        };
        let seen = QualityRange::of([0.0, 0.03]);
        assert_eq!(on.target(0, &seen), 0.0);
        assert!((on.target(5, &seen) + (1.0 - (-0.5f64).exp())).abs() < 1e-15);
        assert!(on.target(20, &seen) < on.target(3, &seen));
        let off = CollisionPenalty {
            enabled: false,
            ..on
        };
        assert_eq!(off.target(7, &seen), 0.0);
    }

    #[test]
    fn the_scaled_penalty_follows_the_qualities() {
        let p = CollisionPenalty::default();
        let shape = |n: f64| 1.0 - (-0.1 * n).exp();
        // Grasp qualities in [0, 0.03]: a collision sits below 0 by a share of 0.03.
        let seen = QualityRange::of([0.01, 0.0, 0.03]);
        assert!((p.target(5, &seen) + 0.03 * shape(5.0)).abs() < 1e-15);
        // The same qualities in other units (x 1000, shifted by 7) give the same standardised
        // picture: the penalty moves and scales with them.
        let other = QualityRange::of([17.0, 7.0, 37.0]);
        assert!((p.target(5, &other) - (7.0 - 30.0 * shape(5.0))).abs() < 1e-12);
        assert!(p.target(9, &seen) < p.target(2, &seen));
        // Before the qualities spread: the paper's anchor, sized by the one quality, else 1.
        assert!((p.target(5, &QualityRange::of([0.2])) + 0.2 * shape(5.0)).abs() < 1e-15);
        assert!((p.target(5, &QualityRange::default()) + shape(5.0)).abs() < 1e-15);
        let mut grown = QualityRange::default();
        [0.01, 0.0, 0.03].into_iter().for_each(|q| grown.include(q));
        assert_eq!(grown, seen);
    }

    #[test]
    fn qualities_the_model_cannot_represent_are_refused() {
        let q = |value| Outcome::Quality { value }.checked();
        assert!(q(1e100).is_ok() && q(-1e100).is_ok() && q(0.03).is_ok());
        for bad in [1e200, -2e101, f64::NAN, f64::INFINITY] {
            assert!(q(bad).is_err(), "{bad}");
        }
        let long = Outcome::Failed {
            reason: "x".repeat(1001),
        };
        assert_eq!(long.checked().unwrap_err().pointer(), "/reason");
    }

    #[test]
    fn failures_are_not_modelled() {
        let p = CollisionPenalty::default();
        let seen = QualityRange::default();
        assert_eq!(
            Outcome::Quality { value: 0.25 }.target(&p, &seen),
            Some(0.25)
        );
        assert_eq!(
            Outcome::Failed {
                reason: "arm fault".into()
            }
            .target(&p, &seen),
            None
        );
        assert_eq!(Outcome::Abandoned.target(&p, &seen), None);
    }
}
