//! `--set path=value` overrides: a walk over the experiment's JSON tree, and the parameter
//! merge that config, replay and the scheduler share.

use super::error::ConfigError;
use super::ron_json::override_value;
use super::schema::Experiment;
use serde_json::Value;

/// One `path=value` override from the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted field path, e.g. `disturbance.step.amplitude`.
    pub path: String,
    /// Value as RON text (plain words are taken as strings / enum variants).
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |message: &str| ConfigError::Override {
            spec: s.to_string(),
            message: message.into(),
        };
        let (p, v) = s
            .split_once('=')
            .ok_or_else(|| err("expected <field.path>=<value>"))?;
        if p.trim().is_empty() {
            return Err(err("empty field path"));
        }
        Ok(Override {
            path: p.trim().to_string(),
            value: v.trim().to_string(),
        })
    }
}

impl std::fmt::Display for Override {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.path, self.value)
    }
}

/// Merges `changes` (an object) into `base` (an object): keys of `changes` replace or add.
/// A non-object on either side leaves `base` as it is.
pub fn merge_params(base: &Value, changes: &Value) -> Value {
    let mut p = base.clone();
    if let (Some(m), Some(c)) = (p.as_object_mut(), changes.as_object()) {
        for (k, v) in c {
            m.insert(k.clone(), v.clone());
        }
    }
    p
}

/// Sets the node at `o.path` of `tree` to `o`'s value. Fields must exist (so a typo is an
/// error naming the known ones), except new keys directly under `controller.params`.
fn apply(tree: &mut Value, o: &Override) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError::Override {
        spec: o.to_string(),
        message,
    };
    let mut node = tree;
    let parts: Vec<&str> = o.path.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let here = parts[..i].join(".");
        let last = i + 1 == parts.len();
        node = match node {
            Value::Object(map) => {
                // Plug-in parameters are free-form: new keys are allowed there and the plug-in
                // rejects the unknown ones itself.
                let free = here == "controller.params";
                if !(map.contains_key(*part) || free && last) {
                    let known: Vec<&String> = map.keys().collect();
                    return Err(err(format!(
                        "no field `{part}` in `{}` (fields: {known:?})",
                        if here.is_empty() { "<top>" } else { &here }
                    )));
                }
                map.entry(part.to_string()).or_insert(Value::Null)
            }
            Value::Null => {
                return Err(err(format!(
                    "`{here}` is None; set it as a whole, e.g. --set '{here}=(...)'"
                )));
            }
            _ => {
                return Err(err(format!(
                    "`{here}` is a value, it has no field `{part}`"
                )));
            }
        };
    }
    *node = override_value(&o.value).map_err(|e| err(e.to_string()))?;
    Ok(())
}

impl Experiment {
    /// Applies `--set` overrides; the result is validated like a file. Driver sections are
    /// overridden like core's fields but checked by the driver (their fields only exist here
    /// once the driver has stored its resolved sections).
    pub fn with_overrides(&self, overrides: &[Override]) -> Result<Self, ConfigError> {
        let mut tree =
            serde_json::to_value(self).map_err(|e| ConfigError::Serialize(e.to_string()))?;
        for o in overrides {
            apply(&mut tree, o)?;
        }
        let mut exp: Experiment =
            serde_json::from_value(tree).map_err(|e| ConfigError::Override {
                spec: overrides
                    .iter()
                    .map(|o| o.to_string())
                    .collect::<Vec<_>>()
                    .join(" "),
                message: e.to_string(),
            })?;
        exp.normalize();
        exp.validate("--set")?;
        Ok(exp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn merge_params_replaces_and_adds_keys_and_keeps_the_rest() {
        let base = json!({"k_p": 1.0, "k_d": 2.0});
        let merged = merge_params(&base, &json!({"k_d": 3.0, "extra": true}));
        assert_eq!(merged, json!({"k_p": 1.0, "k_d": 3.0, "extra": true}));
        assert_eq!(base, json!({"k_p": 1.0, "k_d": 2.0}), "base untouched");
        assert_eq!(merge_params(&base, &json!({})), base);
        assert_eq!(merge_params(&base, &json!(5)), base);
    }

    #[test]
    fn override_spec_needs_a_path_and_an_equals_sign() {
        let o: Override = " plant.k = 3 ".parse().unwrap();
        assert_eq!((o.path.as_str(), o.value.as_str()), ("plant.k", "3"));
        assert!("plant.k".parse::<Override>().is_err());
        assert!("=3".parse::<Override>().is_err());
    }
}
