//! The controller graph of an experiment (`graph:`): tasks, each a plug-in instance, connected
//! by named signals, and its resolution to fixed signal slots.
//!
//! ```ron
//! graph: (
//!     tasks: [
//!         (name: "dob", plugin: "dob_two_inertia", params: (q_cutoff_hz: 30.0),
//!          inputs: {"torque": "last_torque"}, outputs: {"d_hat": "d_hat_l"}),
//!         (name: "law", plugin: "impedance_law", params: (k_p: 3.0),
//!          inputs: {"d_hat": "d_hat_l"}, every: 1, phase: 0),
//!     ],
//!     torque: "law",
//! )
//! ```
//!
//! `inputs`/`outputs` map the plug-in's port names to signal names. A signal is driven by
//! exactly one task output or by the host (`last_torque`: the torque the graph commanded in
//! the previous cycle, so a feedback through it is no cycle). `torque` names the task whose
//! command's torque is the graph's, or a signal copied into it. `every: n` runs a task on the
//! base cycles `k` with `k mod n == phase`; between its runs its outputs (and its command) are
//! held. Tasks run in dependency order, ties in the order they are listed
//! ([`GraphPlan::order`]).
//!
//! Resolution ([`GraphConfig::plan`], at config load) gives every signal a slot and checks
//! the structure: unknown and doubly-driven signals, cycles, the torque writer. Binding
//! ([`GraphPlan::bind`], when the plug-ins are loaded) checks each connection against the
//! ports the plug-ins declare: names, units and kinds.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Signals the host drives: name and unit.
pub const HOST_SIGNALS: &[(&str, &str)] = &[("last_torque", "N*m")];
/// Most signals a graph may have (host signals included).
pub const MAX_SIGNALS: usize = 32;
/// Signal slots a graph keeps: every signal, plus the sink of unconnected outputs.
pub const MAX_SIGNALS_SLOTS: usize = MAX_SIGNALS + 1;
/// Most tasks a graph may have.
pub const MAX_TASKS: usize = 16;
/// Name of the task a single `controller:` becomes.
pub const SINGLE_TASK: &str = "controller";

/// The `graph:` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    /// The tasks, each a plug-in instance.
    pub tasks: Vec<TaskConfig>,
    /// The task whose command torque is the graph's, or a signal copied into the torque.
    pub torque: String,
}

/// One task of a graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Unique name; `switch`/`set --task` address it.
    pub name: String,
    /// Plug-in name or path.
    pub plugin: String,
    /// The plug-in's parameters.
    #[serde(
        default = "super::schema::empty_params",
        deserialize_with = "super::finite_value::deserialize"
    )]
    pub params: serde_json::Value,
    /// Input port name → signal name.
    #[serde(default)]
    pub inputs: BTreeMap<String, String>,
    /// Output port name → signal name.
    #[serde(default)]
    pub outputs: BTreeMap<String, String>,
    /// Runs every `every`-th base cycle.
    #[serde(default = "one")]
    pub every: u32,
    /// On the base cycles `k` with `k mod every == phase`.
    #[serde(default)]
    pub phase: u32,
}

fn one() -> u32 {
    1
}

impl TaskConfig {
    /// The task `name` running `cc` every cycle, with no signals.
    pub fn single(name: &str, cc: &super::ControllerConfig) -> Self {
        Self {
            name: name.to_string(),
            plugin: cc.plugin.clone(),
            params: cc.params.clone(),
            inputs: BTreeMap::new(),
            outputs: BTreeMap::new(),
            every: 1,
            phase: 0,
        }
    }

    /// The plug-in and parameters as a controller config.
    pub fn controller(&self) -> super::ControllerConfig {
        super::ControllerConfig {
            plugin: self.plugin.clone(),
            params: self.params.clone(),
        }
    }
}

/// What is wrong with a graph; every message names the tasks and signals involved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// No tasks, or too many.
    #[error("a graph needs 1 to {MAX_TASKS} tasks, got {0}")]
    TaskCount(usize),
    /// A task's own fields are wrong.
    #[error("task `{task}`: {message}")]
    Task {
        /// Task.
        task: String,
        /// What is wrong.
        message: String,
    },
    /// Two tasks share a name.
    #[error("two tasks are named `{0}`")]
    DuplicateTask(String),
    /// An input reads a signal nothing drives.
    #[error(
        "task `{task}` input `{port}` reads signal `{signal}`, which no task outputs and the host does not provide"
    )]
    UnknownSignal {
        /// Task.
        task: String,
        /// Its port.
        port: String,
        /// The signal.
        signal: String,
    },
    /// Two outputs drive one signal.
    #[error("signal `{signal}` is driven twice: by {first} and by {second}")]
    DoublyDriven {
        /// The signal.
        signal: String,
        /// First driver (``task `x` `` or `the host`).
        first: String,
        /// Second driver.
        second: String,
    },
    /// The tasks depend on each other in a circle.
    #[error("the graph has a cycle through tasks {}", .0.iter().map(|t| format!("`{t}`")).collect::<Vec<_>>().join(" → "))]
    Cycle(Vec<String>),
    /// `torque` names neither a task nor a signal.
    #[error("no torque writer: `torque: \"{0}\"` names neither a task nor a signal")]
    NoTorque(String),
    /// `torque` names a task and a signal at once.
    #[error("two torque writers: `torque: \"{0}\"` names both a task and a signal")]
    TwoTorque(String),
    /// Too many signals.
    #[error("a graph may have at most {MAX_SIGNALS} signals, got {0}")]
    SignalCount(usize),
    /// A connection names a port the plug-in does not declare.
    #[error("task `{task}` ({plugin}) has no {dir} port `{port}`; it declares {declared}")]
    UnknownPort {
        /// Task.
        task: String,
        /// Its plug-in.
        plugin: String,
        /// `input` or `output`.
        dir: &'static str,
        /// The port named in the config.
        port: String,
        /// The ports it has.
        declared: String,
    },
    /// A declared input is not connected.
    #[error("task `{task}` ({plugin}) input `{port}` is not connected to a signal")]
    Unconnected {
        /// Task.
        task: String,
        /// Its plug-in.
        plugin: String,
        /// The port.
        port: String,
    },
    /// An input reads a signal of another unit or kind than the one driving it.
    #[error("signal `{signal}`: {detail}")]
    Mismatch {
        /// The signal.
        signal: String,
        /// Who writes what, and which task's port reads what.
        detail: String,
    },
}

/// Who drives a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Driver {
    /// The host ([`HOST_SIGNALS`]).
    Host(usize),
    /// Output port `port` (by name in the config) of task `task`.
    Task(usize),
}

/// Where the graph's torque comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorqueSource {
    /// That task's command torque.
    Task(usize),
    /// That signal slot, copied into the torque.
    Signal(usize),
}

/// A graph resolved to slots: signal `i` lives in slot `i`.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphPlan {
    /// Signal names by slot (host signals first).
    pub signals: Vec<String>,
    /// Who drives each signal.
    pub drivers: Vec<Driver>,
    /// Task indices (into the config's list) in the order they run within a cycle.
    pub order: Vec<usize>,
    /// The torque.
    pub torque: TorqueSource,
}

impl GraphConfig {
    /// A graph of the single task [`SINGLE_TASK`] running `cc`.
    pub fn single(cc: &super::ControllerConfig) -> Self {
        Self {
            tasks: vec![TaskConfig::single(SINGLE_TASK, cc)],
            torque: SINGLE_TASK.to_string(),
        }
    }

    /// Index of task `name`.
    pub fn task_index(&self, name: &str) -> Option<usize> {
        self.tasks.iter().position(|t| t.name == name)
    }

    /// Resolves signals to slots and checks the structure (see the module doc).
    pub fn plan(&self) -> Result<GraphPlan, GraphError> {
        self.check_tasks()?;
        let mut signals: Vec<String> = HOST_SIGNALS.iter().map(|(n, _)| n.to_string()).collect();
        let mut drivers: Vec<Driver> = (0..HOST_SIGNALS.len()).map(Driver::Host).collect();
        for (i, t) in self.tasks.iter().enumerate() {
            for sig in t.outputs.values() {
                if let Some(s) = signals.iter().position(|n| n == sig) {
                    return Err(GraphError::DoublyDriven {
                        signal: sig.clone(),
                        first: self.driver_name(drivers[s]),
                        second: format!("task `{}`", t.name),
                    });
                }
                signals.push(sig.clone());
                drivers.push(Driver::Task(i));
            }
        }
        if signals.len() > MAX_SIGNALS {
            return Err(GraphError::SignalCount(signals.len()));
        }
        let mut deps: Vec<Vec<usize>> = vec![Vec::new(); self.tasks.len()];
        for (i, t) in self.tasks.iter().enumerate() {
            for (port, sig) in &t.inputs {
                let Some(s) = signals.iter().position(|n| n == sig) else {
                    return Err(GraphError::UnknownSignal {
                        task: t.name.clone(),
                        port: port.clone(),
                        signal: sig.clone(),
                    });
                };
                if let Driver::Task(d) = drivers[s] {
                    deps[i].push(d);
                }
            }
        }
        let order = self.topological(&deps)?;
        let torque = self.torque_source(&signals)?;
        Ok(GraphPlan {
            signals,
            drivers,
            order,
            torque,
        })
    }

    fn driver_name(&self, d: Driver) -> String {
        match d {
            Driver::Host(_) => "the host".into(),
            Driver::Task(t) => format!("task `{}`", self.tasks[t].name),
        }
    }

    fn check_tasks(&self) -> Result<(), GraphError> {
        if self.tasks.is_empty() || self.tasks.len() > MAX_TASKS {
            return Err(GraphError::TaskCount(self.tasks.len()));
        }
        for (i, t) in self.tasks.iter().enumerate() {
            let bad = |message: String| GraphError::Task {
                task: t.name.clone(),
                message,
            };
            if t.name.is_empty()
                || !t
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                return Err(bad("the name must be 1 or more of [A-Za-z0-9_]".into()));
            }
            if self.tasks[..i].iter().any(|o| o.name == t.name) {
                return Err(GraphError::DuplicateTask(t.name.clone()));
            }
            if t.plugin.is_empty() {
                return Err(bad("empty plug-in name".into()));
            }
            if !t.params.is_object() {
                return Err(bad("params must be a struct like (k_p: 1.0) or ()".into()));
            }
            if t.every == 0 || t.phase >= t.every {
                return Err(bad(format!(
                    "every must be >= 1 and phase below it, got every: {}, phase: {}",
                    t.every, t.phase
                )));
            }
        }
        Ok(())
    }

    /// Kahn's algorithm, always taking the first ready task in config order, so the order is
    /// the listed one wherever the dependencies allow.
    fn topological(&self, deps: &[Vec<usize>]) -> Result<Vec<usize>, GraphError> {
        let n = self.tasks.len();
        let mut done = vec![false; n];
        let mut order = Vec::with_capacity(n);
        while order.len() < n {
            let ready = (0..n).find(|&i| !done[i] && deps[i].iter().all(|&d| done[d] || d == i));
            // A task reading its own output is a cycle too.
            let ready = ready.filter(|&i| !deps[i].contains(&i));
            match ready {
                Some(i) => {
                    done[i] = true;
                    order.push(i);
                }
                None => return Err(GraphError::Cycle(self.cycle_among(deps, &done))),
            }
        }
        Ok(order)
    }

    /// One cycle among the tasks not yet ordered, by name: follow dependencies until a task
    /// repeats.
    fn cycle_among(&self, deps: &[Vec<usize>], done: &[bool]) -> Vec<String> {
        let Some(mut at) = (0..deps.len()).find(|&i| !done[i]) else {
            return Vec::new();
        };
        let mut path = vec![at];
        while let Some(&next) = deps[at].iter().find(|&&d| !done[d]) {
            if let Some(p) = path.iter().position(|&t| t == next) {
                path.drain(..p);
                path.push(next);
                break;
            }
            path.push(next);
            at = next;
        }
        // Dependencies point backwards along the data flow: print it forwards.
        path.reverse();
        path.into_iter()
            .map(|t| self.tasks[t].name.clone())
            .collect()
    }

    fn torque_source(&self, signals: &[String]) -> Result<TorqueSource, GraphError> {
        let task = self.task_index(&self.torque);
        let sig = signals.iter().position(|s| *s == self.torque);
        match (task, sig) {
            (Some(_), Some(_)) => Err(GraphError::TwoTorque(self.torque.clone())),
            (Some(t), None) => Ok(TorqueSource::Task(t)),
            (None, Some(s)) => Ok(TorqueSource::Signal(s)),
            (None, None) => Err(GraphError::NoTorque(self.torque.clone())),
        }
    }
}
