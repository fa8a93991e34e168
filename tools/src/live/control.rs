//! The live process's side of the control protocol: answers Foxglove's parameter requests and
//! `switch` calls ([`super::params::Job`]) with `set`/`switch`/`status` requests to the
//! scheduler, and keeps Foxglove's view of the active controller's parameters current.
//!
//! Runs on the live process's main thread (the control client is an iceoryx2 port), never on
//! the bench's real-time loop: the scheduler serves these requests on its control thread.

use super::params::{Job, set_params, switch_request, to_parameters};
use backdrive_core::config::DriverSections;
use backdrive_core::control::{Answer, ControlClient, Request};
use backdrive_core::sample::MAX_JOINTS;
use foxglove::WebSocketServerHandle;
use foxglove::websocket::Parameter;
use serde_json::Value;
use std::time::{Duration, Instant};

/// How long a request may wait for the scheduler's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the parameters are read again while they are unknown (no scheduler yet).
const RETRY: Duration = Duration::from_millis(250);

/// The bench's control client (connected on first use, again after a failure) and the
/// active controller's last known parameters.
pub struct Control {
    instance: String,
    client: Option<ControlClient>,
    /// The active controller's full parameters, once read.
    params: Option<Value>,
    /// Read them again at the next [`Control::refresh`] (after a change event).
    stale: bool,
    last_try: Option<Instant>,
    /// Each axis' ε [rad] from the last status's `driver` sections (NaN: unknown).
    pub eps: [f64; MAX_JOINTS],
}

impl Control {
    /// The control side of bench `instance` (not yet connected).
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.to_string(),
            client: None,
            params: None,
            stale: true,
            last_try: None,
            eps: [f64::NAN; MAX_JOINTS],
        }
    }

    /// Marks the parameters for reading again (a switch or set happened).
    pub fn invalidate(&mut self) {
        self.stale = true;
    }

    /// One request; a transport failure drops the client so the next call reconnects.
    fn call(&mut self, req: &Request) -> Result<Answer, String> {
        if self.client.is_none() {
            self.client = Some(ControlClient::connect(&self.instance).map_err(|e| e.to_string())?);
        }
        let client = self.client.as_ref().expect("connected above");
        client.call(req, ANSWER_TIMEOUT).map_err(|e| {
            self.client = None;
            e.to_string()
        })
    }

    /// Reads the parameters again if they are stale (at most every [`RETRY`] while the
    /// scheduler does not answer) and publishes them to Foxglove's parameter subscribers.
    pub fn refresh(&mut self, server: &WebSocketServerHandle) {
        if !self.stale || self.last_try.is_some_and(|t| t.elapsed() < RETRY) {
            return;
        }
        self.last_try = Some(Instant::now());
        if let Ok(Answer::Status(s)) = self.call(&Request::Status) {
            self.stale = false;
            self.eps = eps_array(&s.driver);
            self.publish(s.active.params, server);
        }
    }

    fn publish(&mut self, params: Value, server: &WebSocketServerHandle) {
        server.publish_parameter_values(to_parameters(&params));
        self.params = Some(params);
    }

    fn current(&mut self, names: &[String]) -> Vec<Parameter> {
        let all = self.params.as_ref().map(to_parameters).unwrap_or_default();
        all.into_iter()
            .filter(|p| names.is_empty() || names.contains(&p.name))
            .collect()
    }

    /// Answers one request from Foxglove.
    pub fn handle(&mut self, job: Job, server: &WebSocketServerHandle) {
        match job {
            Job::Get(names, responder) => {
                // A client may ask before the bench's scheduler answers (`run --live` starts
                // the live view first): wait for it a while rather than answer "no
                // parameters".
                let until = Instant::now() + ANSWER_TIMEOUT;
                while self.params.is_none() && Instant::now() < until {
                    self.last_try = None;
                    self.refresh(server);
                    if self.params.is_none() {
                        std::thread::sleep(Duration::from_millis(50));
                    }
                }
                if self.params.is_none() {
                    tracing::warn!(
                        "getParameters: no status from bench `{}` within {ANSWER_TIMEOUT:?}; \
                         answered with no parameters",
                        self.instance
                    );
                }
                responder.respond(self.current(&names));
            }
            Job::Set(changes, client, responder) => {
                let names: Vec<String> = changes.iter().map(|p| p.name.clone()).collect();
                match self.set(&changes) {
                    Ok(params) => {
                        self.publish(params, server);
                        client.send_info(format!("set {}: done", names.join(", ")));
                    }
                    // The panel shows the values that are in effect, and the reason.
                    Err(why) => {
                        client.send_error(format!("set {} refused: {why}", names.join(", ")))
                    }
                }
                responder.respond(self.current(&names));
            }
            Job::Switch(payload, responder) => {
                let answer = switch_request(&payload).and_then(|req| self.call(&req));
                match answer {
                    Ok(Answer::Done(d)) => {
                        let text = Answer::Done(d.clone()).to_json();
                        self.publish(d.params, server);
                        responder.respond_ok(text);
                    }
                    Ok(Answer::Refused(r)) => {
                        responder.respond_err(format!("refused: {}", r.error))
                    }
                    Ok(other) => {
                        responder.respond_err(format!("unexpected answer {}", other.to_json()))
                    }
                    Err(e) => responder.respond_err(e),
                }
            }
        }
    }

    /// Sends a `set` for Foxglove's `changes`; the controller's full parameters after it.
    fn set(&mut self, changes: &[Parameter]) -> Result<Value, String> {
        if self.params.is_none() {
            self.refresh_params()?;
        }
        let current = self.params.clone().unwrap_or_default();
        let params = set_params(&current, changes)?;
        match self.call(&Request::Set { params })? {
            Answer::Done(d) => Ok(d.params),
            Answer::Refused(r) => Err(r.error),
            other => Err(format!("unexpected answer {}", other.to_json())),
        }
    }

    fn refresh_params(&mut self) -> Result<(), String> {
        match self.call(&Request::Status)? {
            Answer::Status(s) => {
                self.params = Some(s.active.params);
                Ok(())
            }
            other => Err(format!("unexpected answer {}", other.to_json())),
        }
    }
}

/// Each axis' ε [rad] of a bench's driver sections, NaN for axes it does not state.
pub fn eps_array(driver: &DriverSections) -> [f64; MAX_JOINTS] {
    let mut out = [f64::NAN; MAX_JOINTS];
    for (o, e) in out.iter_mut().zip(crate::paper::axes::eps_per_axis(driver)) {
        *o = e;
    }
    out
}
