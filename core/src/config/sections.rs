//! Hand-written serde for [`Experiment`]: core's keys typed, every other top-level key kept as
//! an opaque driver section.
//!
//! Core's fields are deserialised typed at their position, so RON errors keep `line:column`.
//! Driver sections are written back as RON structs (not maps), so the resolved RON reads back
//! into the driver's typed structs.

use super::schema::{DEFAULT_BLEND_CYCLES, DEFAULT_STARTUP_TIMEOUT_S, DEFAULT_WAIT, Experiment};
use serde::de::{self, MapAccess, Visitor};
use serde::ser::{SerializeSeq, SerializeStruct};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::sync::Mutex;

impl Serialize for Experiment {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("Experiment", Self::FIELDS.len() + self.driver.len())?;
        st.serialize_field("instance", &self.instance)?;
        st.serialize_field("rate_hz", &self.rate_hz)?;
        st.serialize_field("mode", &self.mode)?;
        st.serialize_field("duration_s", &self.duration_s)?;
        st.serialize_field("wait", &self.wait)?;
        st.serialize_field("startup_timeout_s", &self.startup_timeout_s)?;
        for (k, v) in &self.driver {
            st.serialize_field(intern(k), &AsStruct(v))?;
        }
        match &self.graph {
            Some(g) => st.serialize_field("graph", g)?,
            None => st.serialize_field("controller", &self.controller)?,
        }
        st.serialize_field("fallback", &self.fallback)?;
        st.serialize_field("blend_cycles", &self.blend_cycles)?;
        st.serialize_field("faults", &self.faults)?;
        st.serialize_field("inject", &self.inject)?;
        st.serialize_field("schedule", &self.schedule)?;
        st.serialize_field("plugin_dirs", &self.plugin_dirs)?;
        st.serialize_field("outputs", &self.outputs)?;
        st.serialize_field("watchdog", &self.watchdog)?;
        st.serialize_field("realtime", &self.realtime)?;
        st.end()
    }
}

/// serde's struct fields are `&'static str`; driver keys come from files. Each distinct key is
/// leaked once (a handful per process), never per call.
fn intern(key: &str) -> &'static str {
    static KEYS: Mutex<Vec<&'static str>> = Mutex::new(Vec::new());
    let mut keys = KEYS.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(k) = keys.iter().find(|k| **k == key) {
        return k;
    }
    let k: &'static str = Box::leak(key.to_string().into_boxed_str());
    keys.push(k);
    k
}

/// A JSON value written with objects as structs, so RON prints `(a: 1)` rather than `{"a": 1}`.
struct AsStruct<'a>(&'a serde_json::Value);

impl Serialize for AsStruct<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            serde_json::Value::Object(m) => {
                let mut st = s.serialize_struct("Section", m.len())?;
                for (k, v) in m {
                    st.serialize_field(intern(k), &AsStruct(v))?;
                }
                st.end()
            }
            serde_json::Value::Array(a) => {
                let mut sq = s.serialize_seq(Some(a.len()))?;
                for v in a {
                    sq.serialize_element(&AsStruct(v))?;
                }
                sq.end()
            }
            serde_json::Value::Null => s.serialize_none(),
            other => other.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Experiment {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_struct("Experiment", Self::FIELDS, ExperimentVisitor)
    }
}

struct ExperimentVisitor;

impl<'de> Visitor<'de> for ExperimentVisitor {
    type Value = Experiment;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("an experiment struct")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Experiment, A::Error> {
        let mut e = Experiment {
            instance: None,
            rate_hz: f64::NAN,
            mode: super::Mode::Lockstep,
            duration_s: f64::NAN,
            wait: DEFAULT_WAIT,
            startup_timeout_s: DEFAULT_STARTUP_TIMEOUT_S,
            driver: Default::default(),
            controller: super::ControllerConfig {
                plugin: String::new(),
                params: super::schema::empty_params(),
            },
            graph: None,
            fallback: None,
            blend_cycles: DEFAULT_BLEND_CYCLES,
            faults: Default::default(),
            inject: Default::default(),
            schedule: Vec::new(),
            plugin_dirs: Vec::new(),
            outputs: Default::default(),
            watchdog: Default::default(),
            realtime: Default::default(),
        };
        let mut seen: Vec<String> = Vec::new();
        while let Some(key) = m.next_key::<String>()? {
            if seen.contains(&key) {
                return Err(de::Error::custom(format!("duplicate field `{key}`")));
            }
            match key.as_str() {
                "instance" => e.instance = m.next_value()?,
                "rate_hz" => e.rate_hz = m.next_value()?,
                "mode" => e.mode = m.next_value()?,
                "duration_s" => e.duration_s = m.next_value()?,
                "wait" => e.wait = m.next_value()?,
                "startup_timeout_s" => e.startup_timeout_s = m.next_value()?,
                "controller" => e.controller = m.next_value()?,
                "graph" => e.graph = Some(m.next_value()?),
                "fallback" => e.fallback = m.next_value()?,
                "blend_cycles" => e.blend_cycles = m.next_value()?,
                "faults" => e.faults = m.next_value()?,
                "inject" => e.inject = m.next_value()?,
                "schedule" => e.schedule = m.next_value()?,
                "plugin_dirs" => e.plugin_dirs = m.next_value()?,
                "outputs" => e.outputs = m.next_value()?,
                "watchdog" => e.watchdog = m.next_value()?,
                "realtime" => e.realtime = m.next_value()?,
                _ => {
                    let v: super::finite_value::FiniteValue = m.next_value()?;
                    e.driver.insert(key.clone(), v.0);
                }
            }
            seen.push(key);
        }
        for required in ["rate_hz", "mode", "duration_s"] {
            if !seen.iter().any(|k| k == required) {
                return Err(de::Error::missing_field(required));
            }
        }
        let has = |k: &str| seen.iter().any(|s| s == k);
        match (has("controller"), &e.graph) {
            (false, None) => return Err(de::Error::missing_field("controller")),
            (true, Some(_)) => {
                return Err(de::Error::custom(
                    "give either `controller` or `graph`, not both",
                ));
            }
            (false, Some(g)) => {
                let t = g.task_index(&g.torque).unwrap_or(0);
                if let Some(t) = g.tasks.get(t) {
                    e.controller = t.controller();
                }
            }
            (true, None) => {}
        }
        Ok(e)
    }
}
