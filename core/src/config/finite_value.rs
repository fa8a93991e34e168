//! Free-form config values (controller parameters, `Set` changes, driver sections) read from
//! RON into JSON values, refusing NaN and infinities by name.
//!
//! `serde_json::Value`'s own `Deserialize` turns a RON `NaN` or `inf` into `null` without a
//! word, so `k_p: NaN` used to surface later as the plug-in's "invalid type: null". This reads
//! the same JSON value as `serde_json::Value` does for every finite input and fails at the
//! number's position otherwise, so the error names the file, `line:column` and the field.

use super::error::ConfigError;
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

/// `deserialize_with` for a [`Value`] field: like `Value::deserialize`, but a non-finite
/// number anywhere inside is an error.
pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Value, D::Error> {
    d.deserialize_any(FiniteVisitor)
}

/// A [`Value`] read by [`deserialize`], for use as an element or a map value.
pub(crate) struct FiniteValue(pub Value);

impl<'de> de::Deserialize<'de> for FiniteValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        deserialize(d).map(FiniteValue)
    }
}

struct FiniteVisitor;

impl<'de> Visitor<'de> for FiniteVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a value with finite numbers")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }
    // 128-bit integers: whatever `serde_json::Value` makes of them (those that fit).
    fn visit_i128<E: de::Error>(self, v: i128) -> Result<Value, E> {
        de::Deserialize::deserialize(de::value::I128Deserializer::<E>::new(v))
    }
    fn visit_u128<E: de::Error>(self, v: u128) -> Result<Value, E> {
        de::Deserialize::deserialize(de::value::U128Deserializer::<E>::new(v))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Number::from_f64(v)
            .map(Value::Number)
            .ok_or_else(|| E::custom(ConfigError::NonFinite(v.to_string())))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        deserialize(d)
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        while let Some(FiniteValue(v)) = seq.next_element()? {
            out.push(v);
        }
        Ok(Value::Array(out))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some((k, FiniteValue(v))) = map.next_entry::<String, FiniteValue>()? {
            out.insert(k, v);
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Value, String> {
        let mut d = ron::Deserializer::from_str(text).map_err(|e| e.to_string())?;
        deserialize(&mut d).map_err(|e| e.to_string())
    }

    #[test]
    fn finite_values_read_as_serde_json_reads_them() {
        for text in [
            "(k_p: 31.2, k_d: -0.243, n: 3, on: true, name: \"x\")",
            "[1, 2.5, (a: None, b: Some(4.0)), ()]",
            "1e300",
            "-7",
        ] {
            let theirs: Value = ron::from_str(text).unwrap();
            assert_eq!(read(text).unwrap(), theirs, "`{text}`");
        }
    }

    #[test]
    fn nan_and_infinities_are_named_not_nulled() {
        for (text, token) in [
            ("(k_p: NaN)", "NaN"),
            ("(k_p: inf)", "inf"),
            ("[1.0, -inf]", "-inf"),
            ("(a: (b: Some(NaN)))", "NaN"),
        ] {
            let err = read(text).unwrap_err();
            assert!(
                err.contains(&format!("`{token}` is not a finite number")),
                "`{text}`: {err}"
            );
        }
    }
}
