//! Hand-written decoders for the wire types whose derived decoders would lose the path of
//! the field at fault: the two internally tagged objects, [`Outcome`] (tag `kind`) and
//! [`Hyperparameters`] (tag `mode`), and the untagged [`InputNoise`].
//!
//! serde's derived decoders for these buffer what they read (an internally tagged enum every
//! field but the tag, while it looks for the tag; an untagged one the whole value, to try each
//! variant in turn), so a deserializer that tracks paths (the server names the field at fault
//! in its problem bodies) loses the path below them: `{"kind": "collision", "contacts": -1}`
//! was refused at `/outcome`, and `"input_noise": [0.1, "a"]` at `/input_noise` with "data did
//! not match any variant". These decoders read each field straight into its type, so the same
//! refusals are at `/outcome/contacts` and `/input_noise/1`, saying what was expected.
//!
//! They take and refuse what the derived decoders took and refused: for the tagged objects,
//! unknown, repeated and missing fields are errors, and so is a field of another variant;
//! what lets a field be read before the tag is known is that no two variants share a field
//! name. (Unlike the derived decoders, they take the tagged objects only as JSON objects, not
//! as arrays, which the API never documented.) Encoding stays derived.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor};

use crate::{Hyperparameters, InputNoise, Outcome};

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

/// Skips the value of a field no variant has, remembering the first such name.
fn skip_unknown<'de, A: MapAccess<'de>>(
    map: &mut A,
    unknown: &mut Option<String>,
    name: String,
) -> Result<(), A::Error> {
    unknown.get_or_insert(name);
    map.next_value::<IgnoredAny>()?;
    Ok(())
}

/// A required field's value.
fn required<T, E: de::Error>(slot: Option<T>, name: &'static str) -> Result<T, E> {
    slot.ok_or_else(|| E::missing_field(name))
}

/// Refuses a field that is present but is not one of the variant's `fields`: a field of
/// another variant, or one that no variant has.
fn only<E: de::Error>(
    fields: &'static [&'static str],
    present: &[(&str, bool)],
    unknown: &Option<String>,
) -> Result<(), E> {
    let foreign = present
        .iter()
        .find(|(name, here)| *here && !fields.contains(name))
        .map(|(name, _)| *name);
    match foreign.or(unknown.as_deref()) {
        Some(name) => Err(E::unknown_field(name, fields)),
        None => Ok(()),
    }
}

/// The tag's values. Read as identifiers, as the derived decoder read them: a tag that is not a
/// string is an invalid type at the tag's own path.
#[derive(Deserialize)]
#[serde(variant_identifier, rename_all = "snake_case")]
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
                let mut unknown = None;
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "kind" => once(&mut map, &mut kind, "kind")?,
                        "value" => once(&mut map, &mut value, "value")?,
                        "contacts" => once(&mut map, &mut contacts, "contacts")?,
                        "reason" => once(&mut map, &mut reason, "reason")?,
                        _ => skip_unknown(&mut map, &mut unknown, key)?,
                    }
                }
                let present = [
                    ("value", value.is_some()),
                    ("contacts", contacts.is_some()),
                    ("reason", reason.is_some()),
                ];
                Ok(match required(kind, "kind")? {
                    OutcomeKind::Quality => {
                        only(&["value"], &present, &unknown)?;
                        Outcome::Quality {
                            value: required(value, "value")?,
                        }
                    }
                    OutcomeKind::Collision => {
                        only(&["contacts"], &present, &unknown)?;
                        Outcome::Collision {
                            contacts: required(contacts, "contacts")?,
                        }
                    }
                    OutcomeKind::Failed => {
                        only(&["reason"], &present, &unknown)?;
                        Outcome::Failed {
                            reason: required(reason, "reason")?,
                        }
                    }
                    OutcomeKind::Abandoned => {
                        only(&[], &present, &unknown)?;
                        Outcome::Abandoned {}
                    }
                })
            }
        }

        deserializer.deserialize_map(OutcomeVisitor)
    }
}

/// The tag's values, read as identifiers (see [`OutcomeKind`]).
#[derive(Deserialize)]
#[serde(variant_identifier, rename_all = "snake_case")]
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
                let mut mode = None;
                // The MCMC counts are optional and may be null: `Some(None)` is a null.
                let mut particles: Option<Option<u32>> = None;
                let mut burn_in: Option<Option<u32>> = None;
                let mut sweeps: Option<Option<u32>> = None;
                let (mut length_scales, mut signal_variance) = (None, None);
                let mut unknown = None;
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "mode" => once(&mut map, &mut mode, "mode")?,
                        "particles" => once(&mut map, &mut particles, "particles")?,
                        "burn_in" => once(&mut map, &mut burn_in, "burn_in")?,
                        "sweeps" => once(&mut map, &mut sweeps, "sweeps")?,
                        "length_scales" => once(&mut map, &mut length_scales, "length_scales")?,
                        "signal_variance" => {
                            once(&mut map, &mut signal_variance, "signal_variance")?
                        }
                        _ => skip_unknown(&mut map, &mut unknown, key)?,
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
                        only(&["particles", "burn_in", "sweeps"], &present, &unknown)?;
                        Hyperparameters::Mcmc {
                            particles: particles.flatten(),
                            burn_in: burn_in.flatten(),
                            sweeps: sweeps.flatten(),
                        }
                    }
                    HyperparametersMode::Map => {
                        only(&[], &present, &unknown)?;
                        Hyperparameters::Map {}
                    }
                    HyperparametersMode::Fixed => {
                        only(&["length_scales", "signal_variance"], &present, &unknown)?;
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

impl<'de> Deserialize<'de> for InputNoise {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct InputNoiseVisitor;

        impl<'de> Visitor<'de> for InputNoiseVisitor {
            type Value = InputNoise;

            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number, or a list of numbers with one per parameter")
            }

            fn visit_f64<E: de::Error>(self, v: f64) -> Result<InputNoise, E> {
                Ok(InputNoise::Uniform(v))
            }

            fn visit_u64<E: de::Error>(self, v: u64) -> Result<InputNoise, E> {
                Ok(InputNoise::Uniform(v as f64))
            }

            fn visit_i64<E: de::Error>(self, v: i64) -> Result<InputNoise, E> {
                Ok(InputNoise::Uniform(v as f64))
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<InputNoise, A::Error> {
                // The length is checked against the study's parameters later; the body's size
                // limit bounds it here.
                let mut values = Vec::new();
                while let Some(v) = seq.next_element()? {
                    values.push(v);
                }
                Ok(InputNoise::PerParameter(values))
            }
        }

        deserializer.deserialize_any(InputNoiseVisitor)
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};
    use serde_json::{Value, json};

    use crate::{Hyperparameters, InputNoise, Outcome};

    /// What serde derives for the three types, to hold the hand-written decoders to (encoded
    /// as the wire types encode).
    #[derive(Debug, Deserialize, Serialize)]
    #[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
    enum DerivedOutcome {
        Quality { value: f64 },
        Collision { contacts: u32 },
        Failed { reason: String },
        Abandoned {},
    }

    #[derive(Debug, Deserialize, Serialize)]
    #[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
    enum DerivedHyperparameters {
        Mcmc {
            #[serde(default, skip_serializing_if = "Option::is_none")]
            particles: Option<u32>,
            #[serde(default, skip_serializing_if = "Option::is_none")]
            burn_in: Option<u32>,
            #[serde(default, skip_serializing_if = "Option::is_none")]
            sweeps: Option<u32>,
        },
        Map {},
        Fixed {
            length_scales: Vec<f64>,
            signal_variance: f64,
        },
    }

    #[derive(Debug, Deserialize, Serialize)]
    #[serde(untagged)]
    enum DerivedInputNoise {
        Uniform(f64),
        PerParameter(Vec<f64>),
    }

    /// Every object built from the tag (absent or one of `tags`) and the given fields (each
    /// absent or with one of its values), each also with a field no variant has.
    fn objects(tag: &str, tags: &[Value], fields: &[(&str, Vec<Value>)]) -> Vec<Value> {
        let mut out = vec![serde_json::Map::new()];
        for (name, values) in std::iter::once((tag, tags.to_vec())).chain(fields.iter().cloned()) {
            let mut next = Vec::new();
            for o in &out {
                next.push(o.clone());
                for v in &values {
                    let mut o = o.clone();
                    o.insert(name.to_owned(), v.clone());
                    next.push(o);
                }
            }
            out = next;
        }
        let with_unknown = out.iter().map(|o| {
            let mut o = o.clone();
            o.insert("extra".to_owned(), json!(1));
            o
        });
        let all: Vec<_> = out.iter().cloned().chain(with_unknown).collect();
        all.into_iter().map(Value::Object).collect()
    }

    /// Decodes every object's text with both decoders, as the server does (`from_str`): both
    /// take it and agree on the value (compared by encoding each, which the mirrors do as the
    /// wire types do), or both refuse it with an error of the same category (data or syntax,
    /// which the server answers with 422 and 400). Returns how many were taken.
    fn agree<Hand, Derived>(objects: &[Value]) -> usize
    where
        Hand: for<'de> Deserialize<'de> + Serialize + std::fmt::Debug,
        Derived: for<'de> Deserialize<'de> + Serialize + std::fmt::Debug,
    {
        let mut taken = 0;
        for object in objects {
            let text = object.to_string();
            let hand = serde_json::from_str::<Hand>(&text);
            let derived = serde_json::from_str::<Derived>(&text);
            match (&hand, &derived) {
                (Ok(h), Ok(d)) => {
                    assert_eq!(
                        serde_json::to_value(h).unwrap(),
                        serde_json::to_value(d).unwrap(),
                        "{text}: {h:?} against {d:?}"
                    );
                    taken += 1;
                }
                (Err(h), Err(d)) => {
                    assert_eq!(h.classify(), d.classify(), "{text}: {h} against {d}")
                }
                _ => panic!("{text}: {hand:?} against {derived:?}"),
            }
        }
        taken
    }

    #[test]
    fn outcomes_decode_as_the_derived_decoder_did() {
        let objects = objects(
            "kind",
            &[
                json!("quality"),
                json!("collision"),
                json!("failed"),
                json!("abandoned"),
                json!("great"),
                json!(1),
                json!({"quality": null}),
            ],
            &[
                ("value", vec![json!(0.25), json!("NaN")]),
                ("contacts", vec![json!(3), json!(-1)]),
                ("reason", vec![json!("jam"), json!(null)]),
            ],
        );
        let taken = agree::<Outcome, DerivedOutcome>(&objects);
        // One of each kind: the quality, the collision and the failure with their good value,
        // and the abandoned trial with no field.
        assert_eq!(taken, 4);
    }

    #[test]
    fn hyperparameters_decode_as_the_derived_decoder_did() {
        let objects = objects(
            "mode",
            &[
                json!("mcmc"),
                json!("map"),
                json!("fixed"),
                json!("mle"),
                json!(null),
            ],
            &[
                ("particles", vec![json!(10), json!(null), json!(-1)]),
                ("burn_in", vec![json!(100)]),
                ("sweeps", vec![json!(2)]),
                ("length_scales", vec![json!([0.5, 1.0]), json!(0.5)]),
                ("signal_variance", vec![json!(2.0)]),
            ],
        );
        let taken = agree::<Hyperparameters, DerivedHyperparameters>(&objects);
        // MCMC with particles absent, 10 or null, burn-in absent or 100, sweeps absent or 2:
        // 12; map: 1; fixed with its two good fields: 1.
        assert_eq!(taken, 14);
    }

    #[test]
    fn input_noise_decodes_as_the_derived_decoder_did() {
        let values = [
            json!(0.03),
            json!(0),
            json!(-1),
            json!(18446744073709551615u64),
            json!([]),
            json!([0.01, 0.02, 3]),
            json!([0.01, "a"]),
            json!([[0.01]]),
            json!("0.03"),
            json!(null),
            json!({"x": 0.03}),
            json!(true),
        ];
        let taken = agree::<InputNoise, DerivedInputNoise>(&values);
        assert_eq!(taken, 6);
        let error = serde_json::from_str::<InputNoise>("[0.01, \"a\"]").unwrap_err();
        assert!(
            error
                .to_string()
                .contains("invalid type: string \"a\", expected f64"),
            "{error}"
        );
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
        // A field no variant has is named with the fields of the variant told.
        let error = serde_json::from_value::<Outcome>(json!({"kind": "abandoned", "extra": 1}))
            .unwrap_err();
        assert!(
            error
                .to_string()
                .contains("unknown field `extra`, there are no fields"),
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
