//! JSON for `u64` fields that can exceed 2⁵³ — times (CLOCK_MONOTONIC passes 2⁵³ ns after
//! 104 days of uptime), the `TICK_NONE` marker, fingerprints and CPU masks — so that readers whose
//! numbers are doubles (Foxglove, JavaScript, Python's `json` is exact but many tools are not)
//! read them exactly: a JSON number up to 2⁵³, a decimal string above. Reading accepts both.
//! Counters (`seq`, `tick`, versions) stay plain numbers: they cannot reach 2⁵³ in practice.
//!
//! JSON has no NaN or infinity, and serde_json writes them as `null`, which no `f64` reads
//! back: one bad sensor value would make a recording unreadable. Every `f64` field is written
//! with [`float`]: a finite value as a number, a non-finite one as the string `"NaN"`,
//! `"Infinity"` or `"-Infinity"` (JavaScript's spellings), which the schema ([`Float`]) allows
//! and reading turns back into the same value.

use schemars::gen::SchemaGenerator;
use schemars::schema::{InstanceType, Schema, SchemaObject, SingleOrVec};
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Largest integer a double holds exactly.
pub const EXACT_LIMIT: u64 = 1 << 53;

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Repr {
    Number(u64),
    Text(String),
}

fn to_repr(v: u64) -> Repr {
    if v <= EXACT_LIMIT {
        Repr::Number(v)
    } else {
        Repr::Text(v.to_string())
    }
}

fn from_repr<E: serde::de::Error>(r: Repr) -> Result<u64, E> {
    match r {
        Repr::Number(n) => Ok(n),
        Repr::Text(t) => t
            .parse()
            .map_err(|_| E::custom(format!("`{t}` is not a u64 in decimal"))),
    }
}

/// A value written with [`exact`].
pub trait ExactU64: Sized {
    /// Writes it.
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error>;
    /// Reads it.
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

impl ExactU64 for u64 {
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        to_repr(*self).serialize(s)
    }
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        from_repr(Repr::deserialize(d)?)
    }
}

impl<const N: usize> ExactU64 for [u64; N] {
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let reprs: Vec<Repr> = self.iter().map(|v| to_repr(*v)).collect();
        reprs.serialize(s)
    }
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let reprs = Vec::<Repr>::deserialize(d)?;
        if reprs.len() != N {
            return Err(D::Error::custom(format!(
                "expected {N} values, found {}",
                reprs.len()
            )));
        }
        let mut out = [0u64; N];
        for (o, r) in out.iter_mut().zip(reprs) {
            *o = from_repr(r)?;
        }
        Ok(out)
    }
}

/// `#[serde(with = "crate::json::exact")]`.
pub mod exact {
    use super::ExactU64;
    use serde::{Deserializer, Serializer};

    /// Writes a number up to 2⁵³, a decimal string above.
    pub fn serialize<S: Serializer, T: ExactU64>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        v.write(s)
    }

    /// Reads either form.
    pub fn deserialize<'de, D: Deserializer<'de>, T: ExactU64>(d: D) -> Result<T, D::Error> {
        T::read(d)
    }
}

/// The schema of an exact `u64` (`#[schemars(with = "crate::json::Exact")]`): an integer in
/// 0..=2⁵³ or a string of decimal digits.
pub struct Exact;

impl schemars::JsonSchema for Exact {
    fn schema_name() -> String {
        "ExactU64".into()
    }
    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let number = SchemaObject {
            instance_type: Some(SingleOrVec::Single(Box::new(InstanceType::Integer))),
            number: Some(Box::new(schemars::schema::NumberValidation {
                minimum: Some(0.0),
                maximum: Some(EXACT_LIMIT as f64),
                ..Default::default()
            })),
            ..Default::default()
        };
        let text = SchemaObject {
            instance_type: Some(SingleOrVec::Single(Box::new(InstanceType::String))),
            string: Some(Box::new(schemars::schema::StringValidation {
                pattern: Some("^[0-9]{16,20}$".into()),
                ..Default::default()
            })),
            ..Default::default()
        };
        number_or_text(number, text)
    }
}

/// The schema of a value JSON writes as a number or, where a number cannot say it, a string.
fn number_or_text(number: SchemaObject, text: SchemaObject) -> Schema {
    Schema::Object(SchemaObject {
        subschemas: Some(Box::new(schemars::schema::SubschemaValidation {
            any_of: Some(vec![number.into(), text.into()]),
            ..Default::default()
        })),
        ..Default::default()
    })
}

/// A value written with [`float`].
pub trait WireFloat: Sized {
    /// Writes it.
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error>;
    /// Reads it.
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum FloatRepr {
    Number(f64),
    Text(String),
}

fn float_repr(v: f64) -> FloatRepr {
    if v.is_finite() {
        FloatRepr::Number(v)
    } else if v.is_nan() {
        FloatRepr::Text("NaN".into())
    } else if v > 0.0 {
        FloatRepr::Text("Infinity".into())
    } else {
        FloatRepr::Text("-Infinity".into())
    }
}

fn float_from<E: serde::de::Error>(r: FloatRepr) -> Result<f64, E> {
    match r {
        FloatRepr::Number(n) => Ok(n),
        FloatRepr::Text(t) => match t.as_str() {
            "NaN" => Ok(f64::NAN),
            "Infinity" => Ok(f64::INFINITY),
            "-Infinity" => Ok(f64::NEG_INFINITY),
            _ => Err(E::custom(format!(
                "`{t}` is not a number (non-finite values are \"NaN\", \"Infinity\", \"-Infinity\")"
            ))),
        },
    }
}

impl WireFloat for f64 {
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        float_repr(*self).serialize(s)
    }
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        float_from(FloatRepr::deserialize(d)?)
    }
}

impl WireFloat for Vec<f64> {
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_slice().write(s)
    }
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Vec::<FloatRepr>::deserialize(d)?
            .into_iter()
            .map(float_from)
            .collect()
    }
}

impl WireFloat for &[f64] {
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.len()))?;
        for v in self.iter() {
            seq.serialize_element(&float_repr(*v))?;
        }
        seq.end()
    }
    fn read<'de, D: Deserializer<'de>>(_: D) -> Result<Self, D::Error> {
        Err(D::Error::custom("a borrowed slice is only written"))
    }
}

impl<const N: usize> WireFloat for [f64; N] {
    fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_slice().write(s)
    }
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::read(d)?;
        let n = v.len();
        v.try_into()
            .map_err(|_| D::Error::custom(format!("expected {N} values, found {n}")))
    }
}

/// `#[serde(with = "crate::json::float")]`.
pub mod float {
    use super::WireFloat;
    use serde::{Deserializer, Serializer};

    /// Writes a finite value as a number, a non-finite one as `"NaN"`, `"Infinity"`, `"-Infinity"`.
    pub fn serialize<S: Serializer, T: WireFloat>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        v.write(s)
    }

    /// Reads either form.
    pub fn deserialize<'de, D: Deserializer<'de>, T: WireFloat>(d: D) -> Result<T, D::Error> {
        T::read(d)
    }
}

/// The schema of an `f64` written with [`float`] (`#[schemars(with = "crate::json::Float")]`):
/// a number, or one of the strings `"NaN"`, `"Infinity"`, `"-Infinity"`.
pub struct Float;

impl schemars::JsonSchema for Float {
    fn schema_name() -> String {
        "Float".into()
    }
    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let number = SchemaObject {
            instance_type: Some(SingleOrVec::Single(Box::new(InstanceType::Number))),
            ..Default::default()
        };
        let text = SchemaObject {
            instance_type: Some(SingleOrVec::Single(Box::new(InstanceType::String))),
            enum_values: Some(vec!["NaN".into(), "Infinity".into(), "-Infinity".into()]),
            ..Default::default()
        };
        number_or_text(number, text)
    }
}

/// The schema of `[f64; 3]` written with [`float`].
pub type Float3 = [Float; 3];

/// The JSON schema of message `T` as recordings declare it: strict (`additionalProperties:
/// false` on every object) and with integer ranges (`u32` up to 2³² − 1, `u64` counters up to
/// 2⁵³, beyond which [`exact`] fields switch to strings).
pub fn strict_schema<T: schemars::JsonSchema>() -> serde_json::Value {
    let mut v =
        serde_json::to_value(schemars::schema_for!(T)).expect("a schemars schema is plain JSON");
    tighten(&mut v);
    v
}

fn tighten(v: &mut serde_json::Value) {
    use serde_json::{json, Value};
    match v {
        Value::Object(m) => {
            let max = match m.get("format").and_then(Value::as_str) {
                Some("uint8") => Some(json!(u8::MAX)),
                Some("uint32") => Some(json!(u32::MAX)),
                Some("uint64") => Some(json!(EXACT_LIMIT)),
                _ => None,
            };
            if let Some(max) = max {
                m.insert("maximum".into(), max);
            }
            if m.contains_key("properties") {
                m.insert("additionalProperties".into(), Value::Bool(false));
            }
            m.values_mut().for_each(tighten);
        }
        Value::Array(a) => a.iter_mut().for_each(tighten),
        _ => {}
    }
}

/// The schema of `[u64; 3]` written exactly.
pub type Exact3 = [Exact; 3];

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    struct T {
        #[serde(with = "exact")]
        a: u64,
        #[serde(with = "exact")]
        b: [u64; 3],
    }

    #[test]
    fn strict_schemas_close_objects_and_bound_integers() {
        #[derive(schemars::JsonSchema)]
        #[allow(dead_code)]
        struct S {
            n: u32,
            c: u64,
            #[schemars(with = "Exact")]
            t: u64,
        }
        let v = strict_schema::<S>();
        assert_eq!(v["additionalProperties"], false);
        assert_eq!(v["properties"]["n"]["maximum"], u32::MAX);
        assert_eq!(v["properties"]["c"]["maximum"], EXACT_LIMIT);
        assert!(v.to_string().contains("^[0-9]{16,20}$"), "{v}");
    }

    #[test]
    fn non_finite_floats_are_strings_and_read_back() {
        #[derive(Serialize, Deserialize, Debug)]
        struct F {
            #[serde(with = "float")]
            x: f64,
            #[serde(with = "float")]
            v: [f64; 4],
        }
        let f = F {
            x: f64::NAN,
            v: [1.5, f64::INFINITY, f64::NEG_INFINITY, -0.0],
        };
        let j = serde_json::to_string(&f).unwrap();
        assert_eq!(j, r#"{"x":"NaN","v":[1.5,"Infinity","-Infinity",-0.0]}"#);
        let back: F = serde_json::from_str(&j).unwrap();
        assert!(back.x.is_nan());
        assert_eq!(back.v[..3], f.v[..3]);
        assert!(back.v[3] == 0.0 && back.v[3].is_sign_negative());
        let err = serde_json::from_str::<F>(r#"{"x":"nan","v":[0,0,0,0]}"#).unwrap_err();
        assert!(err.to_string().contains("`nan` is not a number"), "{err}");
        assert!(serde_json::from_str::<F>(r#"{"x":null,"v":[0,0,0,0]}"#).is_err());
    }

    #[test]
    fn large_values_are_strings_and_read_back_exactly() {
        let t = T {
            a: u64::MAX,
            b: [0, EXACT_LIMIT, EXACT_LIMIT + 1],
        };
        let j = serde_json::to_string(&t).unwrap();
        assert_eq!(
            j,
            r#"{"a":"18446744073709551615","b":[0,9007199254740992,"9007199254740993"]}"#
        );
        assert_eq!(serde_json::from_str::<T>(&j).unwrap(), t);
        assert!(serde_json::from_str::<T>(r#"{"a":"x","b":[0,0,0]}"#).is_err());
        assert!(serde_json::from_str::<T>(r#"{"a":1,"b":[0,0]}"#).is_err());
    }
}
