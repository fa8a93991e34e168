//! The generic experiment schema: loop, controller, schedule and outputs.
//!
//! What the driver needs (a simulator's plant, a hardware bus) is not described here: it sits in
//! [`DriverSections`], opaque to core and handed to the driver unread.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// How the driver advances time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// Advance exactly one control period per received command; deterministic.
    Lockstep,
    /// Advance by the wall clock.
    Realtime,
}

/// How a process waits for the peer's next message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum WaitStrategy {
    /// Busy-poll: lowest latency, occupies a core.
    Spin,
    /// Block on an iceoryx2 event after every publish.
    Event,
    /// Busy-poll up to `spin_us`, then block on the event.
    SpinThenWait {
        /// Spin budget before blocking [µs].
        spin_us: u32,
    },
}

impl WaitStrategy {
    /// How long a waiter busy-polls before it blocks (`Duration::MAX`: never blocks).
    pub fn spin_budget(self) -> std::time::Duration {
        match self {
            Self::Spin => std::time::Duration::MAX,
            Self::Event => std::time::Duration::ZERO,
            Self::SpinThenWait { spin_us } => std::time::Duration::from_micros(spin_us.into()),
        }
    }
}

/// Which plug-in runs and with which parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Plug-in name (file `lib<name>.so` in the plug-in directories) or a path.
    pub plugin: String,
    /// The plug-in's own parameters; it validates them.
    #[serde(
        default = "empty_params",
        deserialize_with = "super::finite_value::deserialize"
    )]
    pub params: serde_json::Value,
}

/// `{}`: no parameters.
pub(crate) fn empty_params() -> serde_json::Value {
    serde_json::Value::Object(Default::default())
}

/// Where results go.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputsConfig {
    /// Per-cycle CSV trace.
    pub trace: Option<PathBuf>,
    /// MCAP recording of every service.
    pub record: Option<PathBuf>,
}

/// A change applied by the scheduler at the start of cycle `cycle`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledChange {
    /// Cycle at which it takes effect.
    pub cycle: u64,
    /// What changes.
    pub change: Change,
    /// The graph task it addresses (as `switch`/`set --task`); absent: the whole controller.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
}

/// A controller change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Change {
    /// Swap to another controller.
    Switch(ControllerConfig),
    /// Change parameters of the active controller (merged into its current ones).
    Set(#[serde(deserialize_with = "super::finite_value::deserialize")] serde_json::Value),
}

/// The driver's own top-level sections (e.g. the simulator's `plant:` and `disturbance:`), by
/// key, as JSON values. Core never reads them: the driver crate parses and validates its typed
/// sections itself and stores them back resolved, so the experiment handed to child processes
/// and recorded in MCAP carries them in full.
pub type DriverSections = BTreeMap<String, serde_json::Value>;

/// One experiment: loop, controller, schedule, outputs, and the driver's sections.
///
/// (De)serialised by hand (see `sections.rs`) because the driver's keys sit at the top level
/// beside core's, and RON does not support `#[serde(flatten)]` into a struct.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// Namespace of every service of this bench; unique per running bench.
    pub instance: Option<String>,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Lockstep or real time.
    pub mode: Mode,
    /// Length of the run [s].
    pub duration_s: f64,
    /// How the scheduler waits for samples.
    pub wait: WaitStrategy,
    /// How long each process waits for its peer at start [s].
    pub startup_timeout_s: f64,
    /// The driver's sections, unread by core.
    pub driver: DriverSections,
    /// Active controller. With a `graph` it is derived from it (the torque task's plug-in,
    /// for tools that name "the" controller) and not written back.
    pub controller: ControllerConfig,
    /// A controller graph instead of the single `controller` (see [`super::graph`]).
    pub graph: Option<super::GraphConfig>,
    /// Controller that takes over in the cycle the active one faults (default: zero torque);
    /// it stays armed for later faults until the retire rule retires it.
    pub fallback: Option<ControllerConfig>,
    /// Cycles over which the command blends from the old controller's output to the new one's
    /// after a swap (0: the new output applies at once).
    pub blend_cycles: u32,
    /// What counts as a controller fault besides an error or panic, and when faults retire it.
    pub faults: FaultConfig,
    /// Faults the driver injects on purpose (real time only; default off).
    pub inject: super::InjectConfig,
    /// Controller swaps and parameter changes at given cycles (deterministic, e.g. for replay).
    pub schedule: Vec<ScheduledChange>,
    /// Extra directories searched for plug-ins (before the executable's own directory).
    pub plugin_dirs: Vec<PathBuf>,
    /// Output files.
    pub outputs: OutputsConfig,
    /// Watchdog periods and restart policy.
    pub watchdog: super::WatchdogConfig,
    /// SCHED_FIFO, affinity, memory locking and timer slack of the scheduler and the driver.
    pub realtime: super::RealtimeConfig,
}

/// Controller fault detection and the retire rule (section `faults`). The defaults detect
/// only what is never a valid command (error, panic, non-finite torque), so configs without
/// the section behave as before.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// A commanded |torque| above this on any joint is a fault [N·m] (0: no limit).
    pub torque_limit: f64,
    /// A `step` that takes longer than this is a fault [µs] (0: no budget).
    pub step_budget_us: f64,
    /// Non-panic faults of one controller within `retire_window` cycles that retire it (a
    /// panic retires it at once).
    pub retire_after: u32,
    /// The window of `retire_after` [cycles].
    pub retire_window: u64,
}

/// Largest [`FaultConfig::retire_after`]: the real-time thread keeps that many fault cycles.
pub const MAX_RETIRE_AFTER: u32 = 16;

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            torque_limit: 0.0,
            step_budget_us: 0.0,
            retire_after: 3,
            retire_window: 1000,
        }
    }
}

/// Default of [`Experiment::wait`].
pub const DEFAULT_WAIT: WaitStrategy = WaitStrategy::SpinThenWait { spin_us: 20 };
/// Default of [`Experiment::startup_timeout_s`].
pub const DEFAULT_STARTUP_TIMEOUT_S: f64 = 20.0;
/// Default of [`Experiment::blend_cycles`].
pub const DEFAULT_BLEND_CYCLES: u32 = 20;

impl Experiment {
    /// Core's own top-level keys; every other key is a driver section.
    pub const FIELDS: &'static [&'static str] = &[
        "instance",
        "rate_hz",
        "mode",
        "duration_s",
        "wait",
        "startup_timeout_s",
        "controller",
        "graph",
        "fallback",
        "blend_cycles",
        "faults",
        "inject",
        "schedule",
        "plugin_dirs",
        "outputs",
        "watchdog",
        "realtime",
    ];

    /// Number of control cycles in the run.
    pub fn cycles(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }

    /// Control period [s].
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The instance name, or a per-process unique default.
    pub fn instance_or_default(&self) -> String {
        self.instance
            .clone()
            .unwrap_or_else(|| format!("bd{}", std::process::id()))
    }

    /// The controller graph: the configured one, or the single `controller` as a one-task
    /// graph (task [`super::graph::SINGLE_TASK`]).
    pub fn tasks(&self) -> super::GraphConfig {
        self.graph
            .clone()
            .unwrap_or_else(|| super::GraphConfig::single(&self.controller))
    }

    /// The controller's parameters as the JSON text plug-ins receive.
    pub fn controller_params_json(&self) -> String {
        self.controller.params.to_string()
    }

    /// RON's `()` reads as JSON null: treat it as "no parameters".
    pub(crate) fn normalize(&mut self) {
        let fix = |p: &mut serde_json::Value| {
            if p.is_null() {
                *p = empty_params();
            }
        };
        fix(&mut self.controller.params);
        if let Some(g) = &mut self.graph {
            for t in &mut g.tasks {
                fix(&mut t.params);
            }
        }
        if let Some(f) = &mut self.fallback {
            fix(&mut f.params);
        }
        for c in &mut self.schedule {
            match &mut c.change {
                Change::Switch(cc) => fix(&mut cc.params),
                Change::Set(v) => fix(v),
            }
        }
    }
}
