//! Experiment configs: the generic schema, loading (JSON or RON), validation, `--set`
//! overrides and the RON-to-JSON value parser they use.
//!
//! ```
//! use backdrive_core::config::Experiment;
//! let text = r#"(
//!     rate_hz: 10000.0, mode: Lockstep, duration_s: 0.5,
//!     plant: (backlash_eps: 0.006),
//!     controller: (plugin: "none", params: ()),
//! )"#;
//! let mut exp = Experiment::from_ron_str(text, "inline.ron").unwrap();
//! exp = exp.with_overrides(&["plant.backlash_eps=0.004".parse().unwrap()]).unwrap();
//! assert_eq!(exp.driver["plant"]["backlash_eps"], 0.004);
//! ```
//!
//! Core's structs deny unknown fields. Top-level keys that are not core's are the driver's
//! sections ([`DriverSections`]), kept as JSON values and never read here: the driver crate
//! (e.g. the plant simulator) parses, validates and resolves them. Parse errors name the file
//! and `line:column`; validation and override errors name the file and the dotted field path.
//! A NaN or infinite number, in a file or a `--set` value, is an error that names it (free-form
//! values are read through `finite_value`, which `serde_json::Value` would turn into `null`).
//! A run has at most [`MAX_CYCLES`] cycles, and schedule entries must lie inside it.

mod error;
mod finite_value;
pub mod graph;
mod graph_bind;
mod inject;
mod load;
mod overrides;
mod realtime;
mod ron_json;
mod schema;
mod sections;
mod validate;
mod watchdog;

pub use error::ConfigError;
pub use graph::{GraphConfig, GraphError, GraphPlan, MAX_SIGNALS_SLOTS, TaskConfig, TorqueSource};
pub use graph_bind::{SINK_SLOT, TaskPorts, TaskSlots};
pub use inject::InjectConfig;
pub use load::{is_json, plugin_search_dirs, read_text, ron_error};
pub use overrides::{Override, merge_params};
pub use realtime::{
    AUTO_DRIVER_PRIORITY, AUTO_SCHEDULER_PRIORITY, AUTO_TIMER_SLACK_NS, MAX_CPU, MAX_PRIORITY,
    ProcessRt, RealtimeConfig, RtRole,
};
pub use ron_json::{override_value, parse_override_value, ron_to_json};
pub use schema::{
    Change, ControllerConfig, DEFAULT_BLEND_CYCLES, DEFAULT_STARTUP_TIMEOUT_S, DEFAULT_WAIT,
    DriverSections, Experiment, FaultConfig, MAX_RETIRE_AFTER, Mode, OutputsConfig,
    ScheduledChange, WaitStrategy,
};
pub use validate::{
    MAX_CYCLES, MAX_RATE_HZ, MAX_STARTUP_TIMEOUT_S, MIN_RATE_HZ, finite, non_negative, positive,
    show,
};
pub use watchdog::{DEFAULT_COMMAND_PERIODS, WatchdogConfig};

#[cfg(test)]
mod graph_tests;
#[cfg(test)]
mod tests;
