//! The active controller's parameters as Foxglove parameters, and `switch` as a Foxglove
//! service.
//!
//! Foxglove calls the handlers on its own (tokio) threads; the control client is an iceoryx2
//! port, which may not leave the thread that made it. So the handlers only queue a [`Job`]
//! with the SDK's responder, and the live process's main loop ([`super::serve`]) answers it
//! through the control protocol — the same `set`/`switch` as `backdrive set`: validated by
//! the scheduler, bumpless, on `events` and in the recording.
//!
//! Nested parameter objects appear as dotted names (`nominal.j_m`); setting one sends its
//! whole top-level object with that leaf changed, so the request means the same whether the
//! scheduler merges shallowly or deeply.

use foxglove::Schema;
use foxglove::websocket::service::{Handler, Request, Responder, Service, ServiceSchema};
use foxglove::websocket::{
    AnyClient, GetParametersResponder, Parameter, ParameterHandler, ParameterValue,
    SetParametersResponder,
};
use serde_json::{Map, Value};
use std::sync::Mutex;
use std::sync::mpsc::Sender;

/// A request from Foxglove for the main loop.
pub enum Job {
    /// `getParameters` (empty names: all).
    Get(Vec<String>, GetParametersResponder),
    /// `setParameters`, from `client` (told of a refusal).
    Set(Vec<Parameter>, AnyClient, SetParametersResponder),
    /// A call of the `switch` service: its JSON payload.
    Switch(Vec<u8>, Responder),
}

/// Queues parameter requests and service calls for the main loop.
pub struct Queue(Mutex<Sender<Job>>);

impl Queue {
    /// A handler sending its jobs to `tx`.
    pub fn new(tx: Sender<Job>) -> Self {
        Self(Mutex::new(tx))
    }

    fn send(&self, job: Job) {
        // A closed queue means the process is shutting down; the dropped responder then
        // tells the client so.
        let _ = self.0.lock().unwrap_or_else(|e| e.into_inner()).send(job);
    }
}

impl ParameterHandler for Queue {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: GetParametersResponder,
    ) {
        self.send(Job::Get(names, responder));
    }

    fn set(
        &self,
        client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        self.send(Job::Set(parameters, client, responder));
    }
}

/// Name of the switch service.
pub const SWITCH_SERVICE: &str = "/backdrive/switch";

const SWITCH_REQUEST_SCHEMA: &str = r#"{"type":"object","properties":{"plugin":{"type":"string","description":"plug-in name or path"},"params":{"type":"object","description":"its parameters"}},"required":["plugin"]}"#;
const SWITCH_RESPONSE_SCHEMA: &str = r#"{"type":"object","description":"the scheduler's answer: {\"done\": {...}} or {\"refused\": {\"error\": ...}}"}"#;

/// The `switch` service: request `{"plugin": "...", "params": {...}}` (JSON), answer the
/// scheduler's (JSON), a refusal as the call's error.
pub fn switch_service(tx: Sender<Job>) -> Service {
    let schema = ServiceSchema::new("backdrive/Switch")
        .with_request(
            "json",
            Schema::new(
                "backdrive/SwitchRequest",
                "jsonschema",
                SWITCH_REQUEST_SCHEMA.as_bytes(),
            ),
        )
        .with_response(
            "json",
            Schema::new(
                "backdrive/SwitchAnswer",
                "jsonschema",
                SWITCH_RESPONSE_SCHEMA.as_bytes(),
            ),
        );
    Service::builder(SWITCH_SERVICE, schema).handler(Queue::new(tx))
}

impl Handler for Queue {
    fn call(&self, request: Request, responder: Responder) {
        self.send(Job::Switch(request.into_payload().to_vec(), responder));
    }
}

/// A switch request from the service's JSON payload.
pub fn switch_request(payload: &[u8]) -> Result<backdrive_core::control::Request, String> {
    let v: Value = serde_json::from_slice(payload).map_err(|e| format!("request JSON: {e}"))?;
    let plugin = v["plugin"]
        .as_str()
        .ok_or("request needs a string field `plugin`")?;
    let params = match &v["params"] {
        Value::Null => Value::Object(Map::new()),
        p @ Value::Object(_) => p.clone(),
        other => return Err(format!("`params` must be an object, not {other}")),
    };
    Ok(backdrive_core::control::Request::Switch {
        plugin: plugin.to_string(),
        params,
    })
}

/// The Foxglove parameters of a controller's parameters (`params` a JSON object), nested
/// objects flattened to dotted names.
pub fn to_parameters(params: &Value) -> Vec<Parameter> {
    let mut out = Vec::new();
    flatten("", params, &mut out);
    out
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<Parameter>) {
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, v, out);
            }
        }
        Value::Number(n) => out.push(Parameter::float64(prefix, n.as_f64().unwrap_or(f64::NAN))),
        Value::Bool(b) => out.push(Parameter::bool(prefix, *b)),
        Value::String(s) => out.push(Parameter::string(prefix, s.clone())),
        Value::Null => out.push(Parameter::empty(prefix)),
        Value::Array(_) => out.push(Parameter::string(prefix, v.to_string())),
    }
}

fn to_json(name: &str, v: Option<&ParameterValue>) -> Result<Value, String> {
    Ok(match v {
        Some(ParameterValue::Float64(x)) if x.is_finite() => Value::from(*x),
        Some(ParameterValue::Float64(x)) => return Err(format!("`{name}`: {x} is not finite")),
        Some(ParameterValue::Integer(i)) => Value::from(*i as f64),
        Some(ParameterValue::Bool(b)) => Value::Bool(*b),
        Some(ParameterValue::String(s)) => Value::String(s.clone()),
        Some(other) => return Err(format!("`{name}`: unsupported value {other:?}")),
        None => return Err(format!("`{name}`: no value")),
    })
}

/// The `set` request's parameters for Foxglove's `changes` to the controller's current
/// `params`: each changed top-level entry whole, with its changed leaves. Unknown names are
/// refused here, naming them (the scheduler would refuse them too, less specifically).
pub fn set_params(params: &Value, changes: &[Parameter]) -> Result<Value, String> {
    let mut changed = Map::new();
    for p in changes {
        let mut path = p.name.split('.');
        let top = path.next().unwrap_or_default();
        let rest: Vec<&str> = path.collect();
        let entry = match changed.get(top) {
            Some(v) => v.clone(),
            None => params.get(top).cloned().ok_or_else(|| {
                format!("`{}`: the active controller has no such parameter", p.name)
            })?,
        };
        let mut entry = entry;
        let mut leaf = &mut entry;
        for k in &rest {
            leaf = leaf.get_mut(*k).ok_or_else(|| {
                format!("`{}`: the active controller has no such parameter", p.name)
            })?;
        }
        *leaf = to_json(&p.name, p.value.as_ref())?;
        changed.insert(top.to_string(), entry);
    }
    Ok(Value::Object(changed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn params() -> Value {
        json!({"k_p": 3.0, "observer": "two_inertia", "nominal": {"j_m": 1e-3, "d_m": 8e-3}})
    }

    #[test]
    fn nested_parameters_appear_under_dotted_names() {
        let names: Vec<String> = to_parameters(&params())
            .into_iter()
            .map(|p| p.name)
            .collect();
        assert_eq!(names, ["k_p", "nominal.d_m", "nominal.j_m", "observer"]);
    }

    #[test]
    fn a_nested_change_sends_its_whole_top_level_object() {
        let v = set_params(&params(), &[Parameter::float64("nominal.j_m", 2e-3)]).unwrap();
        assert_eq!(v, json!({"nominal": {"j_m": 2e-3, "d_m": 8e-3}}));
        let v = set_params(&params(), &[Parameter::integer("k_p", 4)]).unwrap();
        assert_eq!(v, json!({"k_p": 4.0}));
    }

    #[test]
    fn unknown_names_and_non_finite_values_are_refused_naming_them() {
        let e = set_params(&params(), &[Parameter::float64("k_q", 1.0)]).unwrap_err();
        assert!(e.contains("`k_q`"), "{e}");
        let e = set_params(&params(), &[Parameter::float64("k_p", f64::INFINITY)]).unwrap_err();
        assert!(e.contains("`k_p`") && e.contains("inf"), "{e}");
    }

    #[test]
    fn a_switch_request_needs_a_plugin_and_object_params() {
        assert!(switch_request(br#"{"plugin": "damper", "params": {"b": 0.01}}"#).is_ok());
        assert!(
            switch_request(br#"{"params": {}}"#)
                .unwrap_err()
                .contains("plugin")
        );
        assert!(switch_request(br#"{"plugin": "x", "params": 3}"#).is_err());
    }
}
