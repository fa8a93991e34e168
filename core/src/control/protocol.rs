//! The typed control protocol: requests, answers, status and plug-in listings.
//!
//! One set of serde types shared by the scheduler's control thread (server), the `backdrive`
//! command line and the tests, so a misspelt key is a compile error, not a silent `null`.
//! The wire form is JSON. Every answer carries `"ok"` (as the untyped protocol did) and an
//! `"answer"` tag naming its kind; the remaining keys are those of the untyped protocol, so a
//! client reading `answer["active"]["plugin"]` keeps working.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A request to a running scheduler.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    /// Active controller, loop statistics, faults.
    Status,
    /// Loaded and available plug-ins.
    List,
    /// Swap to another controller.
    Switch {
        /// Plug-in name or path.
        plugin: String,
        /// Its parameters (a JSON object).
        #[serde(default = "empty")]
        params: serde_json::Value,
    },
    /// Change parameters of the active controller (merged into its current ones).
    Set {
        /// Changed parameters (a JSON object).
        params: serde_json::Value,
    },
    /// Swap one task of the controller graph (the others keep their state).
    SwitchTask {
        /// Task name.
        task: String,
        /// Plug-in name or path.
        plugin: String,
        /// Its parameters (a JSON object).
        #[serde(default = "empty")]
        params: serde_json::Value,
    },
    /// Change parameters of one task of the controller graph.
    SetTask {
        /// Task name.
        task: String,
        /// Changed parameters (a JSON object).
        params: serde_json::Value,
    },
}

impl Request {
    /// The same switch or set addressed to task `task` (`None`: unchanged, the single task).
    pub fn for_task(self, task: Option<String>) -> Self {
        match (self, task) {
            (Self::Switch { plugin, params }, Some(task)) => Self::SwitchTask {
                task,
                plugin,
                params,
            },
            (Self::Set { params }, Some(task)) => Self::SetTask { task, params },
            (other, _) => other,
        }
    }
}

fn empty() -> serde_json::Value {
    serde_json::Value::Object(Default::default())
}

/// Which kind of change a [`ChangeDone`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeOp {
    /// A controller swap.
    Switch,
    /// A parameter change.
    Set,
}

/// A switch or set that took effect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeDone {
    /// Switch or set.
    pub op: ChangeOp,
    /// The controller active after the change.
    pub plugin: String,
    /// Its full parameters after the change.
    pub params: serde_json::Value,
    /// First cycle the change affected.
    pub active_cycle: u64,
    /// Cycle the loop was at when the request arrived (absent for scheduled changes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub requested_cycle: Option<u64>,
}

/// A request that was not carried out; the loop went on unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    /// Why, naming what was wrong.
    pub error: String,
    /// Cycle of the attempt, when the real-time thread refused it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle: Option<u64>,
}

/// State of a controller in [`Status`] and [`Listing`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControllerState {
    /// Running the loop.
    #[serde(rename = "active")]
    Active,
    /// The active controller faulted without a fallback: the loop commands zero torque.
    #[serde(rename = "faulted (zero torque)")]
    Faulted,
    /// The configured fallback, waiting (in [`Status`]).
    #[serde(rename = "configured")]
    Configured,
    /// The configured fallback, waiting (in [`Listing`]).
    #[serde(rename = "configured (fallback)")]
    Fallback,
}

/// The active controller in [`Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActiveStatus {
    /// Controller name.
    pub plugin: String,
    /// Its plug-in file.
    pub file: PathBuf,
    /// Its parameters.
    pub params: serde_json::Value,
    /// Cycle it became active.
    pub since_cycle: u64,
    /// Active or faulted.
    pub state: ControllerState,
}

/// The configured fallback in [`Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FallbackStatus {
    /// Controller name.
    pub plugin: String,
    /// Its parameters.
    pub params: serde_json::Value,
    /// Always [`ControllerState::Configured`].
    pub state: ControllerState,
}

/// One task of the controller graph in [`Status`] (a plain `controller:` is the one task
/// `controller`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskStatus {
    /// Task name (what `switch`/`set --task` address).
    pub name: String,
    /// Controller name of its plug-in.
    pub plugin: String,
    /// Its plug-in file.
    pub file: PathBuf,
    /// Its current parameters.
    pub params: serde_json::Value,
    /// Runs on the base cycles `k` with `k mod every == phase`.
    pub every: u32,
    /// See `every`.
    pub phase: u32,
    /// Input port → signal name.
    #[serde(default)]
    pub inputs: std::collections::BTreeMap<String, String>,
    /// Output port → signal name.
    #[serde(default)]
    pub outputs: std::collections::BTreeMap<String, String>,
    /// Whether its command carries the graph's torque.
    #[serde(default)]
    pub torque: bool,
    /// Active, or faulted (zero torque: the fault retired the whole graph).
    pub state: ControllerState,
}

/// Answer to [`Request::Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Instance served.
    pub instance: String,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// "Lockstep" or "Realtime".
    pub mode: String,
    /// Joints of the bench (the driver's `joint_count`, every controller's `CreateInfo`).
    #[serde(default)]
    pub joints: u32,
    /// Cycle index of the last sample.
    pub cycle: u64,
    /// Cycles completed.
    pub cycles: u64,
    /// Missed deadlines so far.
    pub missed_deadlines: u64,
    /// Controller faults so far, each counted once (not the zero-torque cycles after one).
    pub faults: u64,
    /// First fault: cycle and message.
    pub first_fault: Option<(u64, String)>,
    /// Worst compute time of an ordinary cycle [µs].
    pub max_compute_us: f64,
    /// Worst compute time of a cycle that applied a change [µs].
    pub max_change_compute_us: f64,
    /// Swaps applied.
    pub swaps: u64,
    /// Parameter changes applied.
    pub param_changes: u64,
    /// Changes refused.
    pub refused: u64,
    /// The active controller.
    pub active: ActiveStatus,
    /// The configured fallback, if any is left.
    pub fallback: Option<FallbackStatus>,
    /// Every task of the running controller graph, in config order (one for a plain
    /// `controller:`; absent from a scheduler that predates graphs).
    #[serde(default)]
    pub tasks: Vec<TaskStatus>,
    /// The driver's sections of the bench's resolved config (`plant`, `disturbance`…), unread
    /// by core: what a tool shows about the plant (`monitor` draws ±`plant.backlash_eps`).
    #[serde(default)]
    pub driver: crate::config::DriverSections,
}

/// A controller the scheduler holds, in [`Listing`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoadedPlugin {
    /// Controller name.
    pub plugin: String,
    /// Its plug-in file.
    pub file: PathBuf,
    /// Active, faulted or fallback.
    pub state: ControllerState,
    /// The graph task it runs (none for the fallback).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
}

/// A plug-in file found in a search directory, in [`Listing`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AvailablePlugin {
    /// Name to switch to (the file name without prefix and suffix).
    pub name: String,
    /// The file.
    pub file: PathBuf,
    /// Controller name inside, if it loaded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
    /// Its version, if it loaded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    /// "ok", or why the loader refused it.
    pub abi: String,
    /// A test fixture (`plugins/testkit/`, named `test_*`), not a controller to run a bench
    /// with; cargo builds them into the same folder as the real plug-ins.
    #[serde(default)]
    pub fixture: bool,
}

/// Name prefix of the test-fixture plug-ins (`plugins/testkit/`).
pub const FIXTURE_PREFIX: &str = "test_";

/// Answer to [`Request::List`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Listing {
    /// Controllers held: active and fallback.
    pub loaded: Vec<LoadedPlugin>,
    /// Plug-in files in the search directories.
    pub available: Vec<AvailablePlugin>,
    /// The search directories.
    pub dirs: Vec<PathBuf>,
}

/// Any answer of the scheduler.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// A switch or set took effect.
    Done(ChangeDone),
    /// The request was refused.
    Refused(Refusal),
    /// Status.
    Status(Box<Status>),
    /// Plug-in listing.
    List(Listing),
}

// The wire form: the tagged answer with `ok` beside it.
#[derive(Serialize, Deserialize)]
struct Wire {
    ok: bool,
    #[serde(flatten)]
    body: Tagged,
}

#[derive(Serialize, Deserialize)]
#[serde(tag = "answer", rename_all = "snake_case")]
enum Tagged {
    Done(ChangeDone),
    Refused(Refusal),
    Status(Box<Status>),
    List(Listing),
}

impl Answer {
    /// A refusal without a cycle.
    pub fn refused(error: impl Into<String>) -> Self {
        Answer::Refused(Refusal {
            error: error.into(),
            cycle: None,
        })
    }

    /// Whether the request was carried out.
    pub fn is_ok(&self) -> bool {
        !matches!(self, Answer::Refused(_))
    }

    /// The JSON text sent on the wire.
    pub fn to_json(&self) -> String {
        let body = match self.clone() {
            Answer::Done(d) => Tagged::Done(d),
            Answer::Refused(r) => Tagged::Refused(r),
            Answer::Status(s) => Tagged::Status(s),
            Answer::List(l) => Tagged::List(l),
        };
        let wire = Wire {
            ok: self.is_ok(),
            body,
        };
        // Serialising plain data with string keys cannot fail.
        serde_json::to_string(&wire).unwrap_or_default()
    }

    /// Parses the JSON text of an answer.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        let wire: Wire = serde_json::from_str(text)?;
        Ok(match wire.body {
            Tagged::Done(d) => Answer::Done(d),
            Tagged::Refused(r) => Answer::Refused(r),
            Tagged::Status(s) => Answer::Status(s),
            Tagged::List(l) => Answer::List(l),
        })
    }
}

#[cfg(test)]
#[path = "protocol_tests.rs"]
mod tests;
