//! Search spaces: named parameters with bounds in the user's units, mapped to the unit cube.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::text::{self, Violation};

/// One named, bounded, continuous parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    pub name: String,
    pub low: f64,
    pub high: f64,
}

impl Parameter {
    /// A value in user units in the unit interval, (v - low) / (high - low), checking that it
    /// is finite and inside the bounds.
    fn to_unit(&self, v: f64) -> Result<f64, SpaceError> {
        if !v.is_finite() {
            return Err(SpaceError::NotFinite {
                name: self.name.clone(),
            });
        }
        if v < self.low || v > self.high {
            return Err(SpaceError::OutOfBounds {
                name: self.name.clone(),
                value: v,
                low: self.low,
                high: self.high,
            });
        }
        Ok((v - self.low) / (self.high - self.low))
    }
}

/// Why a space or a point does not fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpaceError {
    #[error("a study needs between 1 and {max} parameters, got {got}")]
    Dimension { got: usize, max: usize },
    #[error("parameter '{name}' is defined twice")]
    DuplicateName { index: usize, name: String },
    #[error("parameter {index}: {detail}")]
    Name { index: usize, detail: String },
    #[error(
        "parameter '{name}': bounds must be finite with low < high and a width that is finite \
         and at least {MIN_RELATIVE_WIDTH:e} of their magnitude, got [{low}, {high}]"
    )]
    Bounds {
        index: usize,
        name: String,
        low: f64,
        high: f64,
    },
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

/// The narrowest accepted bounds, relative to their magnitude: the unit cube then maps onto
/// millions of distinct values of the parameter (a 64-bit float resolves about 2.2e-16 of it).
pub const MIN_RELATIVE_WIDTH: f64 = 1e-9;

/// The longest parameter name, in characters (see [`super::text::length`]).
pub const MAX_NAME: usize = 128;

impl SpaceError {
    /// The JSON pointer of the create request's field at fault (`parameters` is an array
    /// there, so the pointer names the entry's index).
    pub fn pointer(&self) -> String {
        match self {
            SpaceError::Name { index, .. } | SpaceError::DuplicateName { index, .. } => {
                format!("/parameters/{index}/name")
            }
            SpaceError::Bounds { index, .. } => format!("/parameters/{index}"),
            _ => "/parameters".to_owned(),
        }
    }
}

impl Space {
    /// The most parameters a study may have: the engine's global stage spends 500 acquisition
    /// evaluations per dimension and the sigma points are 2d + 1 per candidate.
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
            text::check("a parameter name", &p.name, MAX_NAME)
                .map_err(|detail| SpaceError::Name { index: i, detail })?;
            if parameters[..i].iter().any(|q| q.name == p.name) {
                return Err(SpaceError::DuplicateName {
                    index: i,
                    name: p.name.clone(),
                });
            }
            let width = p.high - p.low;
            let magnitude = p.low.abs().max(p.high.abs());
            let usable = p.low.is_finite()
                && p.high.is_finite()
                && width.is_finite()
                && width > 0.0
                && width >= MIN_RELATIVE_WIDTH * magnitude;
            if !usable {
                return Err(SpaceError::Bounds {
                    index: i,
                    name: p.name.clone(),
                    low: p.low,
                    high: p.high,
                });
            }
        }
        Ok(Self { parameters })
    }

    /// A point given by parameter name, mapped into the unit cube. Every parameter must be
    /// present, no other name may be, and each value must be finite and inside its bounds; the
    /// violations point at the names (`/<name>`, relative to the point).
    pub fn unit_point(
        &self,
        assignment: &BTreeMap<String, f64>,
    ) -> Result<Vec<f64>, Vec<Violation>> {
        let at = |name: &str| format!("/{}", text::pointer_segment(name));
        let mut errors: Vec<Violation> = assignment
            .keys()
            .filter(|name| !self.parameters.iter().any(|p| &p.name == *name))
            .map(|name| Violation::new(at(name), format!("the study has no parameter '{name}'")))
            .collect();
        let mut values = Vec::with_capacity(self.dims());
        for p in &self.parameters {
            match assignment.get(&p.name) {
                Some(v) => values.push(*v),
                None => errors.push(Violation::new(
                    at(&p.name),
                    format!("parameter '{}' is missing", p.name),
                )),
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let mut unit = Vec::with_capacity(self.dims());
        for (p, v) in self.parameters.iter().zip(values) {
            match p.to_unit(v) {
                Ok(u) => unit.push(u),
                Err(e) => errors.push(Violation::new(at(&p.name), e.to_string())),
            }
        }
        if errors.is_empty() {
            Ok(unit)
        } else {
            Err(errors)
        }
    }

    /// A unit-cube point in the user's units, by parameter name.
    pub fn assignment(&self, unit: &[f64]) -> BTreeMap<String, f64> {
        self.parameters
            .iter()
            .map(|p| p.name.clone())
            .zip(self.from_unit(unit))
            .collect()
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
            .map(|(p, &v)| p.to_unit(v))
            .collect()
    }

    /// Maps a unit-cube point to user units, low + u (high - low), within [low, high]: that sum
    /// can round an ulp past `high` (low -0.1, high 0.2, u = 1 gives 0.20000000000000004),
    /// and a point the server hands out must pass its own bounds check (and a robot's), so it
    /// is clamped; `high` where the sum rounds to infinity (bounds near the largest float),
    /// which JSON cannot carry.
    pub fn from_unit(&self, unit: &[f64]) -> Vec<f64> {
        self.parameters
            .iter()
            .zip(unit)
            .map(|(p, &u)| {
                let x = p.low + u.clamp(0.0, 1.0) * (p.high - p.low);
                if x.is_finite() {
                    x.clamp(p.low, p.high)
                } else {
                    p.high
                }
            })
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
    fn points_handed_out_pass_the_bounds_check() {
        // -0.1 + 1.0 * (0.2 - -0.1) rounds to 0.20000000000000004, an ulp past the bound.
        let s = Space::new(vec![Parameter {
            name: "x".into(),
            low: -0.1,
            high: 0.2,
        }])
        .unwrap();
        let p = &s.parameters()[0];
        assert!(
            p.low + (p.high - p.low) > p.high,
            "the sum itself overshoots"
        );
        for u in [0.0, 1.0, 0.5, 1.0 - f64::EPSILON] {
            let x = s.from_unit(&[u]);
            assert!(s.to_unit(&x).is_ok(), "{x:?} from unit {u} is refused");
        }
        assert_eq!(s.from_unit(&[1.0]), vec![0.2]);
    }

    #[test]
    fn points_near_the_largest_float_stay_within_their_bounds() {
        let (low, high) = (6.169_587_656_864_476e307, f64::MAX);
        let s = Space::new(vec![Parameter {
            name: "x".into(),
            low,
            high,
        }])
        .unwrap();
        assert!(
            !(low + (high - low)).is_finite(),
            "the sum itself overflows"
        );
        assert_eq!(s.from_unit(&[1.0]), vec![high]);
        let back = s.from_unit(&s.to_unit(&[high]).unwrap());
        assert!(back[0].is_finite() && (low..=high).contains(&back[0]));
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
        let bounds = |low: f64, high: f64| {
            Space::new(vec![Parameter {
                name: "a".into(),
                low,
                high,
            }])
        };
        for (low, high) in [
            (1.0, 1.0),
            (-1e308, 1e308),
            (1e10, 1e10 + 1e-3),
            (0.0, f64::NAN),
        ] {
            assert!(
                matches!(bounds(low, high), Err(SpaceError::Bounds { .. })),
                "[{low}, {high}]"
            );
        }
        assert!(bounds(1e10, 1e10 + 100.0).is_ok() && bounds(0.0, 1e-30).is_ok());
        let named = |name: &str| {
            Space::new(vec![Parameter {
                name: name.into(),
                low: 0.0,
                high: 1.0,
            }])
        };
        for bad in ["", " ", "a\0b", &"n".repeat(129)] {
            let e = named(bad).unwrap_err();
            assert_eq!(e.pointer(), "/parameters/0/name", "{bad:?}");
        }
        let pts = space();
        let named_point = |pairs: &[(&str, f64)]| -> BTreeMap<String, f64> {
            pairs.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect()
        };
        assert_eq!(
            pts.unit_point(&named_point(&[("dx", 0.0), ("dy", 0.05)])),
            Ok(vec![0.5, 0.5])
        );
        let errors = pts
            .unit_point(&named_point(&[("dx", 0.0), ("dz", 1.0)]))
            .unwrap_err();
        let pointers: Vec<&str> = errors.iter().map(|e| e.pointer.as_str()).collect();
        assert_eq!(pointers, ["/dz", "/dy"]);
    }
}
