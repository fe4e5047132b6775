//! Search spaces: named parameters with bounds in the user's units, mapped to the unit cube.

use serde::{Deserialize, Serialize};

/// One named, bounded, continuous parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    pub name: String,
    pub low: f64,
    pub high: f64,
}

/// Why a space or a point does not fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpaceError {
    #[error("a study needs between 1 and {max} parameters, got {got}")]
    Dimension { got: usize, max: usize },
    #[error("parameter '{0}' is defined twice")]
    DuplicateName(String),
    #[error("parameter name must not be empty")]
    EmptyName,
    #[error("parameter '{name}': bounds must be finite with low < high, got [{low}, {high}]")]
    Bounds { name: String, low: f64, high: f64 },
    #[error("point has {got} coordinates, the space has {expected}")]
    Length { got: usize, expected: usize },
    #[error("parameter '{name}' = {value} is outside [{low}, {high}]")]
    OutOfBounds {
        name: String,
        value: f64,
        low: f64,
        high: f64,
    },
    #[error("parameter '{name}' is not a finite number")]
    NotFinite { name: String },
}

/// An ordered list of parameters; point coordinates follow this order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Space {
    parameters: Vec<Parameter>,
}

impl Space {
    /// The most parameters a study may have.
    pub const MAX_DIMENSIONS: usize = 16;

    pub fn new(parameters: Vec<Parameter>) -> Result<Self, SpaceError> {
        let got = parameters.len();
        if got == 0 || got > Self::MAX_DIMENSIONS {
            return Err(SpaceError::Dimension {
                got,
                max: Self::MAX_DIMENSIONS,
            });
        }
        for (i, p) in parameters.iter().enumerate() {
            if p.name.is_empty() {
                return Err(SpaceError::EmptyName);
            }
            if parameters[..i].iter().any(|q| q.name == p.name) {
                return Err(SpaceError::DuplicateName(p.name.clone()));
            }
            if !(p.low.is_finite() && p.high.is_finite() && p.low < p.high) {
                return Err(SpaceError::Bounds {
                    name: p.name.clone(),
                    low: p.low,
                    high: p.high,
                });
            }
        }
        Ok(Self { parameters })
    }

    pub fn parameters(&self) -> &[Parameter] {
        &self.parameters
    }

    pub fn dims(&self) -> usize {
        self.parameters.len()
    }

    /// Maps a point in user units into the unit cube, checking it lies inside the bounds.
    pub fn to_unit(&self, point: &[f64]) -> Result<Vec<f64>, SpaceError> {
        self.check_length(point)?;
        self.parameters
            .iter()
            .zip(point)
            .map(|(p, &v)| {
                if !v.is_finite() {
                    return Err(SpaceError::NotFinite {
                        name: p.name.clone(),
                    });
                }
                if v < p.low || v > p.high {
                    return Err(SpaceError::OutOfBounds {
                        name: p.name.clone(),
                        value: v,
                        low: p.low,
                        high: p.high,
                    });
                }
                Ok((v - p.low) / (p.high - p.low))
            })
            .collect()
    }

    /// Maps a unit-cube point to user units.
    pub fn from_unit(&self, unit: &[f64]) -> Vec<f64> {
        self.parameters
            .iter()
            .zip(unit)
            .map(|(p, &u)| p.low + u.clamp(0.0, 1.0) * (p.high - p.low))
            .collect()
    }

    fn check_length(&self, point: &[f64]) -> Result<(), SpaceError> {
        if point.len() != self.dims() {
            return Err(SpaceError::Length {
                got: point.len(),
                expected: self.dims(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space() -> Space {
        Space::new(vec![
            Parameter {
                name: "dx".into(),
                low: -0.04,
                high: 0.04,
            },
            Parameter {
                name: "dy".into(),
                low: 0.0,
                high: 0.1,
            },
        ])
        .unwrap()
    }

    #[test]
    fn unit_mapping_round_trips() {
        let s = space();
        let u = s.to_unit(&[0.0, 0.025]).unwrap();
        assert!((u[0] - 0.5).abs() < 1e-12 && (u[1] - 0.25).abs() < 1e-12);
        let back = s.from_unit(&u);
        assert!((back[0]).abs() < 1e-12 && (back[1] - 0.025).abs() < 1e-12);
    }

    #[test]
    fn bad_points_and_spaces_are_refused() {
        let s = space();
        assert!(matches!(
            s.to_unit(&[0.05, 0.0]),
            Err(SpaceError::OutOfBounds { .. })
        ));
        assert!(matches!(s.to_unit(&[0.0]), Err(SpaceError::Length { .. })));
        assert!(matches!(
            s.to_unit(&[f64::NAN, 0.0]),
            Err(SpaceError::NotFinite { .. })
        ));
        assert!(Space::new(vec![]).is_err());
        let p = Parameter {
            name: "a".into(),
            low: 1.0,
            high: 1.0,
        };
        assert!(matches!(
            Space::new(vec![p]),
            Err(SpaceError::Bounds { .. })
        ));
    }
}
