//! Incidents: every fault, loss, resumption and refusal of a run, in order, with its cycle.
//!
//! Each process of a bench keeps its own list (off the real-time path: the loop hands raw
//! outcomes to the control thread, which writes them here); the launcher merges the lists by
//! cycle into the run's `incidents`, which `--json` prints and the text summary lists.

use serde::{Deserialize, Serialize};

/// What kind of incident.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IncidentKind {
    /// The scheduler stopped getting fresh samples from the driver.
    DriverLost,
    /// Samples from a driver arrive again.
    DriverBack,
    /// The driver stopped getting fresh commands from the scheduler.
    SchedulerLost,
    /// Commands from a scheduler arrive again.
    SchedulerBack,
    /// The driver applied zero torque (its watchdog fired).
    SafeTorque,
    /// A controller faulted (panic, error, non-finite or out-of-limit output, over budget).
    ControllerFault,
    /// The fallback controller took over.
    Fallback,
    /// The recorder stopped progressing or died.
    RecorderLost,
    /// A control request or scheduled change was refused.
    Refused,
    /// A process of the bench died (signal or exit status in the detail).
    ProcessDied,
    /// A process of the bench stopped responding.
    ProcessStalled,
    /// A process of the bench was restarted.
    ProcessRestarted,
    /// A process's fixed incident buffer was full; the detail says how many were not kept.
    IncidentsDropped,
}

/// One incident.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Incident {
    /// Cycle at which it happened (the last cycle the reporting process saw).
    pub cycle: u64,
    /// What happened.
    pub kind: IncidentKind,
    /// The process that reports it, e.g. `backdrive-scheduler`.
    pub process: String,
    /// Human-readable detail naming the plug-in, signal or reason.
    pub detail: String,
}

impl Incident {
    /// An incident reported by `process`.
    pub fn new(cycle: u64, kind: IncidentKind, process: &str, detail: impl Into<String>) -> Self {
        Self {
            cycle,
            kind,
            process: process.to_string(),
            detail: detail.into(),
        }
    }
}

/// Merges several processes' lists into one, ordered by cycle (stable: a process's own order
/// is kept for equal cycles).
pub fn merge(lists: impl IntoIterator<Item = Vec<Incident>>) -> Vec<Incident> {
    let mut all: Vec<Incident> = lists.into_iter().flatten().collect();
    all.sort_by_key(|i| i.cycle);
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_serialise_in_snake_case_and_merge_orders_by_cycle() {
        let a = vec![
            Incident::new(5, IncidentKind::ControllerFault, "s", "x"),
            Incident::new(9, IncidentKind::Fallback, "s", "y"),
        ];
        let b = vec![Incident::new(7, IncidentKind::DriverLost, "p", "z")];
        let m = merge([a, b]);
        let cycles: Vec<u64> = m.iter().map(|i| i.cycle).collect();
        assert_eq!(cycles, [5, 7, 9]);
        let v = serde_json::to_value(&m[1]).unwrap();
        assert_eq!(v["kind"], "driver_lost");
        let back: Incident = serde_json::from_value(v).unwrap();
        assert_eq!(back, m[1]);
    }
}
