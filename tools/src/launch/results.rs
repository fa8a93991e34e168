//! What a run produced, and reading it from the children's summary files: the scheduler's,
//! the plant simulator's or another driver's report, and every process's incidents.

use super::Driver;
use super::LaunchOptions;
use super::schedulers::{SchedulerPart, merge_schedulers};
use super::supervise;
use anyhow::Context;
use backdrive_core::driver::DriverReport;
use backdrive_core::incident::{Incident, merge};
use backdrive_core::stats::SchedulerSummary;
use backdrive_plant_sim::PlantSummary;
use std::path::{Path, PathBuf};

/// What one run produced.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunResult {
    /// Instance name used.
    pub instance: String,
    /// Which driver ran ([`Driver::name`]).
    pub driver: &'static str,
    /// Scheduler's summary, over every scheduler process of the run (see `schedulers`).
    pub scheduler: SchedulerSummary,
    /// Each scheduler process, in order (one unless the launcher replaced a dead one).
    pub scheduler_processes: Vec<SchedulerPart>,
    /// Plant simulator's summary; only when the simulator drove the bench (no other driver
    /// has plant metrics, and none are made up). After plant restarts it is the last plant
    /// process's, over run cycles `plant_from_cycle..` (a killed plant writes no summary);
    /// the trace covers every plant process.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantSummary>,
    /// The driver's own report, for a driver without a plant summary (pass-through).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub driver_report: Option<DriverReport>,
    /// Wall time of the whole run including process start [s].
    pub wall_s: f64,
    /// The recording, if one was made, and how the recorder ended.
    pub recording: Option<RecordingResult>,
    /// Every incident of the run (the launcher's, the scheduler's and each driver's), by cycle.
    pub incidents: Vec<Incident>,
    /// Times the driver was restarted.
    pub driver_restarts: u32,
    /// Times the scheduler was restarted.
    pub scheduler_restarts: u32,
    /// Run cycle of the last plant process's cycle 0: what `plant` covers from (0 without a
    /// restart).
    pub plant_from_cycle: u64,
    /// Trace rows a killed plant never wrote (`NaN` rows in the joined trace).
    pub trace_rows_lost: u64,
}

impl RunResult {
    /// Periods in which the driver got no fresh command (real time), if the driver reported it.
    pub fn commands_missed(&self) -> Option<u64> {
        let plant = self.plant.as_ref().map(|p| p.commands_missed);
        plant.or(self.driver_report.as_ref().map(|r| r.commands_missed))
    }

    /// How late the driver's real-time ticks woke (the simulator's or another driver's), if
    /// it timed any.
    pub fn driver_tick_lateness(&self) -> Option<&backdrive_core::stats::LatencySummary> {
        let plant = self.plant.as_ref().map(|p| &p.tick_lateness);
        let t = plant.or(self.driver_report.as_ref().map(|d| &d.tick_lateness))?;
        (t.count > 0).then_some(t)
    }

    /// The driver's real-time report (the simulator's or another driver's), if it wrote one.
    pub fn driver_realtime(&self) -> Option<&backdrive_core::realtime::RtReport> {
        let plant = self.plant.as_ref().map(|p| &p.realtime);
        plant.or(self.driver_report.as_ref().map(|d| &d.realtime))
    }

    /// The driver was stopped by a signal before the end.
    pub fn driver_interrupted(&self) -> bool {
        self.plant.as_ref().is_some_and(|p| p.interrupted)
            || self.driver_report.as_ref().is_some_and(|r| r.interrupted)
    }
}

/// How a recording went.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordingResult {
    /// The file.
    pub file: PathBuf,
    /// The recorder exited cleanly and finalised the file.
    pub finalized: bool,
    /// What went wrong, if anything.
    pub problem: Option<String>,
}

/// The children's summaries of a run that ended normally (the schedulers' merged, with the
/// list of scheduler processes; the plant's or the driver's report), and every process's
/// incidents merged by cycle.
pub(super) type Results = (
    (SchedulerSummary, Vec<SchedulerPart>),
    Option<PlantSummary>,
    Option<DriverReport>,
    Vec<Incident>,
);

pub(super) fn read_results(
    opts: &LaunchOptions,
    sup: &supervise::Supervised,
) -> anyhow::Result<Results> {
    let (scheduler, parts) = merge_schedulers(&sup.schedulers)?;
    let files = &sup.driver_summaries;
    let (plant, report) = match opts.driver {
        Driver::PlantSim => (Some(read_last_driver(files)?), None),
        Driver::PassThrough => (None, Some(read_last_driver(files)?)),
        Driver::Replay { .. } => (None, None),
    };
    let driver_incidents = match opts.driver {
        Driver::Replay { .. } => Vec::new(),
        _ => read_driver_incidents(files),
    };
    let incidents = merge([
        sup.incidents.clone(),
        scheduler.incidents.clone(),
        driver_incidents,
    ]);
    Ok(((scheduler, parts), plant, report, incidents))
}

/// The summary of the last driver that ran (a plant summary or a driver report).
pub(super) fn read_last_driver<T: serde::de::DeserializeOwned>(
    files: &[(PathBuf, u64)],
) -> anyhow::Result<T> {
    let (f, _) = files.last().context("no driver ran")?;
    read_json(f)
}

/// The incidents of every driver that wrote a summary, their cycles moved onto the scheduler's
/// numbering (a restarted driver counts from 0). Every driver's summary has `incidents`.
pub(super) fn read_driver_incidents(files: &[(PathBuf, u64)]) -> Vec<Incident> {
    #[derive(serde::Deserialize)]
    struct Incidents {
        #[serde(default)]
        incidents: Vec<Incident>,
    }
    let mut out = Vec::new();
    for (f, offset) in files {
        // A killed driver wrote nothing.
        if let Ok(s) = read_json::<Incidents>(f) {
            out.extend(s.incidents.into_iter().map(|mut inc| {
                inc.cycle += offset;
                inc
            }));
        }
    }
    out
}

pub(super) fn read_json<T: serde::de::DeserializeOwned>(p: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("child wrote no summary {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("bad summary {}", p.display()))
}
