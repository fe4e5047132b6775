//! Decoders for the API's two internally tagged objects: [`Outcome`] (tag `kind`) and
//! [`Hyperparameters`] (tag `mode`).
//!
//! serde's derived decoder for an internally tagged enum buffers the whole object before it
//! reads the tag, so a deserializer that tracks paths (the server names the field at fault in
//! its problem bodies) loses the path below the object: `{"kind": "collision", "contacts": -1}`
//! was refused at `/outcome`. These decoders read each field straight into its type, so the
//! same refusal is at `/outcome/contacts`. They take and refuse what the derived decoders
//! took and refused for objects: unknown, repeated and missing fields are errors, and so is a
//! field of another variant. What lets a field be read before the tag is known is that no two
//! variants share a field name. (Unlike the derived decoders, they take only JSON objects, not
//! arrays, which the API never documented.) Encoding stays derived.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, Deserializer, MapAccess, Visitor};

use crate::{Hyperparameters, Outcome};

/// Reads the value of a field that may appear once.
fn once<'de, A, T>(map: &mut A, slot: &mut Option<T>, name: &'static str) -> Result<(), A::Error>
where
    A: MapAccess<'de>,
    T: Deserialize<'de>,
{
    if slot.is_some() {
        return Err(de::Error::duplicate_field(name));
    }
    *slot = Some(map.next_value()?);
    Ok(())
}

/// A required field's value.
fn required<T, E: de::Error>(slot: Option<T>, name: &'static str) -> Result<T, E> {
    slot.ok_or_else(|| E::missing_field(name))
}

/// Refuses a field that is present but is not one of the variant's `fields`.
fn only<E: de::Error>(fields: &'static [&'static str], present: &[(&str, bool)]) -> Result<(), E> {
    match present
        .iter()
        .find(|(name, here)| *here && !fields.contains(name))
    {
        Some((name, _)) => Err(E::unknown_field(name, fields)),
        None => Ok(()),
    }
}

#[derive(Deserialize)]
#[serde(field_identifier, rename_all = "snake_case")]
enum OutcomeField {
    Kind,
    Value,
    Contacts,
    Reason,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum OutcomeKind {
    Quality,
    Collision,
    Failed,
    Abandoned,
}

impl<'de> Deserialize<'de> for Outcome {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct OutcomeVisitor;

        impl<'de> Visitor<'de> for OutcomeVisitor {
            type Value = Outcome;

            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an outcome object with a `kind`")
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Outcome, A::Error> {
                let (mut kind, mut value, mut contacts, mut reason) = (None, None, None, None);
                while let Some(field) = map.next_key()? {
                    match field {
                        OutcomeField::Kind => once(&mut map, &mut kind, "kind")?,
                        OutcomeField::Value => once(&mut map, &mut value, "value")?,
                        OutcomeField::Contacts => once(&mut map, &mut contacts, "contacts")?,
                        OutcomeField::Reason => once(&mut map, &mut reason, "reason")?,
                    }
                }
                let present = [
                    ("value", value.is_some()),
                    ("contacts", contacts.is_some()),
                    ("reason", reason.is_some()),
                ];
                Ok(match required(kind, "kind")? {
                    OutcomeKind::Quality => {
                        only(&["value"], &present)?;
                        Outcome::Quality {
                            value: required(value, "value")?,
                        }
                    }
                    OutcomeKind::Collision => {
                        only(&["contacts"], &present)?;
                        Outcome::Collision {
                            contacts: required(contacts, "contacts")?,
                        }
                    }
                    OutcomeKind::Failed => {
                        only(&["reason"], &present)?;
                        Outcome::Failed {
                            reason: required(reason, "reason")?,
                        }
                    }
                    OutcomeKind::Abandoned => {
                        only(&[], &present)?;
                        Outcome::Abandoned {}
                    }
                })
            }
        }

        deserializer.deserialize_map(OutcomeVisitor)
    }
}

#[derive(Deserialize)]
#[serde(field_identifier, rename_all = "snake_case")]
enum HyperparametersField {
    Mode,
    Particles,
    BurnIn,
    Sweeps,
    LengthScales,
    SignalVariance,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum HyperparametersMode {
    Mcmc,
    Map,
    Fixed,
}

impl<'de> Deserialize<'de> for Hyperparameters {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct HyperparametersVisitor;

        impl<'de> Visitor<'de> for HyperparametersVisitor {
            type Value = Hyperparameters;

            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a hyperparameters object with a `mode`")
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Hyperparameters, A::Error> {
                use HyperparametersField as F;
                let mut mode = None;
                // The MCMC counts are optional and may be null: `Some(None)` is a null.
                let mut particles: Option<Option<u32>> = None;
                let mut burn_in: Option<Option<u32>> = None;
                let mut sweeps: Option<Option<u32>> = None;
                let (mut length_scales, mut signal_variance) = (None, None);
                while let Some(field) = map.next_key()? {
                    match field {
                        F::Mode => once(&mut map, &mut mode, "mode")?,
                        F::Particles => once(&mut map, &mut particles, "particles")?,
                        F::BurnIn => once(&mut map, &mut burn_in, "burn_in")?,
                        F::Sweeps => once(&mut map, &mut sweeps, "sweeps")?,
                        F::LengthScales => once(&mut map, &mut length_scales, "length_scales")?,
                        F::SignalVariance => {
                            once(&mut map, &mut signal_variance, "signal_variance")?
                        }
                    }
                }
                let present = [
                    ("particles", particles.is_some()),
                    ("burn_in", burn_in.is_some()),
                    ("sweeps", sweeps.is_some()),
                    ("length_scales", length_scales.is_some()),
                    ("signal_variance", signal_variance.is_some()),
                ];
                Ok(match required(mode, "mode")? {
                    HyperparametersMode::Mcmc => {
                        only(&["particles", "burn_in", "sweeps"], &present)?;
                        Hyperparameters::Mcmc {
                            particles: particles.flatten(),
                            burn_in: burn_in.flatten(),
                            sweeps: sweeps.flatten(),
                        }
                    }
                    HyperparametersMode::Map => {
                        only(&[], &present)?;
                        Hyperparameters::Map {}
                    }
                    HyperparametersMode::Fixed => {
                        only(&["length_scales", "signal_variance"], &present)?;
                        Hyperparameters::Fixed {
                            length_scales: required(length_scales, "length_scales")?,
                            signal_variance: required(signal_variance, "signal_variance")?,
                        }
                    }
                })
            }
        }

        deserializer.deserialize_map(HyperparametersVisitor)
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;
    use serde_json::{Value, json};

    use crate::{Hyperparameters, Outcome};

    /// What serde derives for the two enums, to hold the hand-written decoders to.
    #[derive(Debug, PartialEq, Deserialize)]
    #[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
    enum DerivedOutcome {
        Quality { value: f64 },
        Collision { contacts: u32 },
        Failed { reason: String },
        Abandoned {},
    }

    #[derive(Debug, PartialEq, Deserialize)]
    #[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
    enum DerivedHyperparameters {
        Mcmc {
            #[serde(default)]
            particles: Option<u32>,
            #[serde(default)]
            burn_in: Option<u32>,
            #[serde(default)]
            sweeps: Option<u32>,
        },
        Map {},
        Fixed {
            length_scales: Vec<f64>,
            signal_variance: f64,
        },
    }

    /// Every object built from `tag`'s values and the given fields and values (each field
    /// absent or with one of its values), plus an unknown field.
    fn objects(tag: &str, tags: &[&str], fields: &[(&str, Vec<Value>)]) -> Vec<Value> {
        let mut out: Vec<serde_json::Map<String, Value>> = vec![serde_json::Map::new()];
        let mut with_tag = Vec::new();
        for o in &out {
            with_tag.push(o.clone());
            for t in tags {
                let mut o = o.clone();
                o.insert(tag.to_owned(), json!(t));
                with_tag.push(o);
            }
        }
        out = with_tag;
        for (name, values) in fields {
            let mut next = Vec::new();
            for o in &out {
                next.push(o.clone());
                for v in values {
                    let mut o = o.clone();
                    o.insert((*name).to_owned(), v.clone());
                    next.push(o);
                }
            }
            out = next;
        }
        let mut unknown = out[out.len() - 1].clone();
        unknown.insert("extra".to_owned(), json!(1));
        out.push(unknown);
        out.into_iter().map(Value::Object).collect()
    }

    fn agree<Hand, Derived>(objects: &[Value], same: impl Fn(&Hand, &Derived) -> bool) -> usize
    where
        Hand: for<'de> Deserialize<'de> + std::fmt::Debug,
        Derived: for<'de> Deserialize<'de> + std::fmt::Debug,
    {
        let mut taken = 0;
        for object in objects {
            let hand = serde_json::from_value::<Hand>(object.clone());
            let derived = serde_json::from_value::<Derived>(object.clone());
            match (&hand, &derived) {
                (Ok(h), Ok(d)) => {
                    assert!(same(h, d), "{object}: {h:?} against {d:?}");
                    taken += 1;
                }
                (Err(_), Err(_)) => {}
                _ => panic!("{object}: {hand:?} against {derived:?}"),
            }
        }
        taken
    }

    #[test]
    fn outcomes_decode_as_the_derived_decoder_did() {
        let objects = objects(
            "kind",
            &["quality", "collision", "failed", "abandoned", "great"],
            &[
                ("value", vec![json!(0.25), json!("NaN")]),
                ("contacts", vec![json!(3), json!(-1)]),
                ("reason", vec![json!("jam"), json!(null)]),
            ],
        );
        let taken = agree::<Outcome, DerivedOutcome>(&objects, |h, d| match (h, d) {
            (Outcome::Quality { value: a }, DerivedOutcome::Quality { value: b }) => a == b,
            (Outcome::Collision { contacts: a }, DerivedOutcome::Collision { contacts: b }) => {
                a == b
            }
            (Outcome::Failed { reason: a }, DerivedOutcome::Failed { reason: b }) => a == b,
            (Outcome::Abandoned {}, DerivedOutcome::Abandoned {}) => true,
            _ => false,
        });
        // One of each kind: the quality, the collision and the failure with their good value,
        // and the abandoned trial with no field.
        assert_eq!(taken, 4);
    }

    #[test]
    fn hyperparameters_decode_as_the_derived_decoder_did() {
        let objects = objects(
            "mode",
            &["mcmc", "map", "fixed", "mle"],
            &[
                ("particles", vec![json!(10), json!(null), json!(-1)]),
                ("burn_in", vec![json!(100)]),
                ("length_scales", vec![json!([0.5, 1.0]), json!(0.5)]),
                ("signal_variance", vec![json!(2.0)]),
            ],
        );
        let taken =
            agree::<Hyperparameters, DerivedHyperparameters>(&objects, |h, d| match (h, d) {
                (
                    Hyperparameters::Mcmc {
                        particles,
                        burn_in,
                        sweeps,
                    },
                    DerivedHyperparameters::Mcmc {
                        particles: p,
                        burn_in: b,
                        sweeps: s,
                    },
                ) => (particles, burn_in, sweeps) == (p, b, s),
                (Hyperparameters::Map {}, DerivedHyperparameters::Map {}) => true,
                (
                    Hyperparameters::Fixed {
                        length_scales,
                        signal_variance,
                    },
                    DerivedHyperparameters::Fixed {
                        length_scales: l,
                        signal_variance: s,
                    },
                ) => (length_scales, signal_variance) == (l, s),
                _ => false,
            });
        // MCMC with particles absent, 10 or null, times burn-in absent or 100: 6; map: 1;
        // fixed with its two good fields: 1.
        assert_eq!(taken, 8);
    }

    #[test]
    fn a_repeated_field_is_refused() {
        let repeated = r#"{"kind": "quality", "value": 1, "value": 2}"#;
        let error = serde_json::from_str::<Outcome>(repeated).unwrap_err();
        assert!(
            error.to_string().contains("duplicate field `value`"),
            "{error}"
        );
        let repeated = r#"{"mode": "map", "mode": "map"}"#;
        let error = serde_json::from_str::<Hyperparameters>(repeated).unwrap_err();
        assert!(
            error.to_string().contains("duplicate field `mode`"),
            "{error}"
        );
    }

    #[test]
    fn a_field_of_another_variant_is_named() {
        let error = serde_json::from_value::<Outcome>(
            json!({"kind": "quality", "value": 1, "contacts": 2}),
        )
        .unwrap_err();
        assert!(
            error
                .to_string()
                .contains("unknown field `contacts`, expected `value`"),
            "{error}"
        );
    }

    #[test]
    fn every_variant_survives_a_round_trip() {
        let outcomes = [
            Outcome::Quality { value: -0.125 },
            Outcome::Collision { contacts: 4 },
            Outcome::Failed {
                reason: "gripper jam".to_owned(),
            },
            Outcome::Abandoned {},
        ];
        for o in outcomes {
            let text = serde_json::to_string(&o).unwrap();
            assert_eq!(serde_json::from_str::<Outcome>(&text).unwrap(), o, "{text}");
        }
        let settings = [
            Hyperparameters::Mcmc {
                particles: Some(10),
                burn_in: None,
                sweeps: Some(2),
            },
            Hyperparameters::Map {},
            Hyperparameters::Fixed {
                length_scales: vec![0.25, 2.0],
                signal_variance: 1.5,
            },
        ];
        for h in settings {
            let text = serde_json::to_string(&h).unwrap();
            assert_eq!(
                serde_json::from_str::<Hyperparameters>(&text).unwrap(),
                h,
                "{text}"
            );
        }
    }
}
