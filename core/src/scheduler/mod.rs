//! The scheduler: owns the control loop, runs the active controller plug-in every cycle, and
//! swaps controllers or parameters at cycle boundaries without missing one.
//!
//! Each cycle the real-time thread takes the newest sensor sample, lets the controller compute
//! the command, and publishes it. A control thread serves requests, loads and creates
//! controllers, and hands ready objects to the real-time thread through lock-free queues. A swap
//! is bumpless: the new controller is started from the last samples and command (each plug-in
//! primes its filters from them), and for `blend_cycles` cycles the command moves linearly from
//! the old controller's output to the new one's.
//!
//! The parts, one concern each:
//! - [`cache`]: plug-in files loaded from private copies, controllers created from config;
//! - `control_thread` (with `outcomes`, `plan`): requests, schedule, status and listing;
//! - [`handoff`]: the lock-free queues between the two threads and the [`Step`] trait;
//! - `rt_loop`: the real-time loop, moving samples in and out, keeping clock and statistics;
//! - `liveness`: the watchdog on the driver (lost, held, back, re-synchronised);
//! - [`cycle`]: the per-cycle logic ([`CycleLogic::cycle`]): changes, swap, step, fault,
//!   fallback, blend ([`blend`]); testable without processes or plug-in files;
//! - [`fault`]: what makes a step a fault and the rule that retires a controller.
//!
//! ```no_run
//! use backdrive_core::{config::Experiment, scheduler};
//! let exp = Experiment::load("configs/paper/proposed.ron".as_ref())?;
//! let dirs = backdrive_core::config::plugin_search_dirs(&exp, None);
//! let summary = scheduler::run_scheduler(&exp, "demo", &dirs)?;
//! println!("{} cycles, {} missed", summary.cycles, summary.missed_deadlines);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod blend;
pub mod cache;
mod control_start;
mod control_thread;
pub mod cycle;
pub mod fault;
pub mod graph;
pub mod handoff;
mod liveness;
mod outcomes;
mod pace;
mod plan;
mod rt_loop;
mod set_check;
pub mod signals_out;
mod task_schedule;
mod task_status;
mod tasks;
mod timing;

#[cfg(test)]
mod cycle_tests;
#[cfg(test)]
mod graph_tests;

pub use cache::{PluginCache, load_controller};
pub use cycle::{CycleLogic, CycleOutcome};
pub use fault::{FaultPolicy, FaultReason};
pub use graph::{Graph, GraphChange, Task};
pub use handoff::{
    FaultOutcome, Handoff, LiveStatus, Retired, RtChange, RtController, RtDone, RtRefusal, Step,
};

use crate::config::Experiment;
use crate::loader::PluginError;
use crate::stats::SchedulerSummary;
use crate::transport::TransportError;
use cache::{create, create_graph};
use control_start::ControlStart;
use control_thread::{ControlParts, ControlReport};
use plan::{ActiveMeta, Plan};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Errors of a scheduler run.
#[derive(Debug, thiserror::Error)]
pub enum SchedulerError {
    /// Finding, loading or creating the controller failed.
    #[error(transparent)]
    Plugin(#[from] PluginError),
    /// The controller graph does not fit its plug-ins' ports (names tasks and signals).
    #[error("graph: {0}")]
    Graph(crate::config::GraphError),
    /// Transport problem (names the service).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// No driver published a first sample.
    #[error(
        "no driver appeared on `{service}` within {timeout_s:.1} s (is the plant simulator or a hardware driver running with instance `{instance}`?)"
    )]
    NoDriver {
        /// Sensor service.
        service: String,
        /// Instance.
        instance: String,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// The driver stopped publishing mid-run.
    #[error(
        "driver stopped publishing on `{service}` after cycle {last_cycle} (waited {timeout_s:.1} s)"
    )]
    DriverLost {
        /// Sensor service.
        service: String,
        /// Last cycle received.
        last_cycle: u64,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// A scheduled change could not be prepared.
    #[error("schedule[{index}] (cycle {cycle}): {source}")]
    Schedule {
        /// Index in the schedule.
        index: usize,
        /// Its cycle.
        cycle: u64,
        /// Why.
        source: PluginError,
    },
}

/// How a scheduler started to replace one that died joins the running bench.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Resume {
    /// Scheduler cycle of the running driver's cycle 0 (0 unless that driver is itself a
    /// restarted one), so the run's cycle numbering continues.
    pub offset: u64,
}

/// Runs the loop of instance `instance` for the configured number of cycles.
pub fn run_scheduler(
    exp: &Experiment,
    instance: &str,
    plugin_dirs: &[PathBuf],
) -> Result<SchedulerSummary, SchedulerError> {
    run_scheduler_resumed(exp, instance, plugin_dirs, None)
}

/// [`run_scheduler`], or with `resume` a scheduler that replaces a dead one: it serves the
/// running driver from its next sample to the end of the run, its controller started from
/// that sample (history and `start`, as after a driver restart) rather than from rest.
pub fn run_scheduler_resumed(
    exp: &Experiment,
    instance: &str,
    plugin_dirs: &[PathBuf],
    resume: Option<Resume>,
) -> Result<SchedulerSummary, SchedulerError> {
    // Before any other port (the control thread's too): a second scheduler on this instance
    // is refused here and never touches the running bench.
    let _claim = crate::transport::Claim::take(instance, crate::transport::Role::Scheduler)?;
    crate::clock::mark("scheduler claimed");
    // First, so it opens its ports while this thread waits for the driver, and floats rather
    // than inheriting a lockstep loop's CPU.
    let control_start = ControlStart::spawn(instance, &exp.controller.plugin)?;
    // The plug-in (file check, private copy, dlopen) loads on a helper thread while this
    // thread, the loop's, opens its node and ports and waits on them for the driver's first
    // sample, whose joint count the controllers are then created for: each takes milliseconds
    // at start-up, and the run waits for both.
    let (joints_tx, joints) = std::sync::mpsc::channel();
    // A receiver is not `Sync`; the loading (on either thread) is its only user.
    let joints = std::sync::Mutex::new(joints);
    let load_failed = AtomicBool::new(false);
    let (loaded, ports) = std::thread::scope(|s| {
        let load_here = || {
            let r = load(exp, plugin_dirs, &joints);
            load_failed.store(r.is_err(), Ordering::Relaxed);
            r
        };
        let loading = std::thread::Builder::new()
            .name("backdrive-load".into())
            .spawn_scoped(s, load_here);
        let ports = rt_loop::LoopPorts::open(exp, instance).and_then(|mut p| {
            let j = p.await_driver(exp, instance, &load_failed)?;
            let _ = joints_tx.send(j);
            Ok(p)
        });
        // A loop that failed leaves the loading without a joint count: it stops there.
        drop(joints_tx);
        let loaded = match loading {
            Ok(h) => h.join().unwrap_or_else(|_| Err(load_panicked(exp))),
            // No thread to be had: load here instead.
            Err(_) => load_here(),
        };
        (loaded, ports)
    });
    // The loop's error first: a loading without a joint count only reports that it had none.
    let ports = ports?;
    let loaded = loaded?;
    crate::clock::mark("controller created, loop ports open");
    let handoff = Arc::new(Handoff::default());
    let live = Arc::new(LiveStatus::default());
    let control = ControlParts {
        exp: exp.clone(),
        instance: instance.to_string(),
        cache: loaded.cache,
        handoff: Arc::clone(&handoff),
        live: Arc::clone(&live),
        plan: Plan::new(loaded.active, loaded.fallback_meta),
        tasks: loaded.tasks,
    };
    let control = control_start.finish(control)?;
    crate::clock::mark("control thread ready");
    let controllers = (loaded.ctrl, loaded.fallback);
    let summary = rt_loop::rt_loop(
        exp,
        instance,
        ports,
        controllers,
        &handoff,
        &live,
        &loaded.file,
        resume,
    );
    live.finish();
    let report = control
        .join()
        .unwrap_or_else(|_| Ok(ControlReport::default()));
    crate::clock::mark("control thread joined");
    let mut summary = summary?;
    merge_report(&mut summary, report?);
    Ok(summary)
}

/// The controllers of a run, created at start-up, and the cache that loaded them.
struct Loaded {
    cache: PluginCache,
    ctrl: RtController,
    file: PathBuf,
    active: ActiveMeta,
    fallback: Option<RtController>,
    fallback_meta: Option<ActiveMeta>,
    tasks: Option<tasks::TaskBook>,
}

/// Loads and creates the configured graph (started) and the fallback, if any, for the
/// driver's joints, which the loop thread sends on `joints` once the driver's first sample
/// is there.
fn load(
    exp: &Experiment,
    plugin_dirs: &[PathBuf],
    joints: &std::sync::Mutex<std::sync::mpsc::Receiver<u32>>,
) -> Result<Loaded, SchedulerError> {
    let mut cache = PluginCache::new(plugin_dirs);
    let graph = exp.tasks();
    // Every controller is created for the driver's joints (its samples' `joint_count`); a
    // missing plug-in or bad parameters are still reported before waiting for the driver.
    // The images are held until the controllers exist: the cache keeps only weak references,
    // and a dropped image would be read, copied and mapped a second time by `create`.
    let mut images = Vec::with_capacity(graph.tasks.len() + 1);
    for t in &graph.tasks {
        let (image, _) = cache.load(&t.plugin)?;
        image.parse_params(&t.params.to_string())?;
        images.push(image);
    }
    if let Some(f) = &exp.fallback {
        images.push(cache.load(&f.plugin)?.0);
    }
    // No joint count: the loop thread failed, and its error is the one reported.
    let joint_count = (joints.lock().unwrap_or_else(|e| e.into_inner()).recv())
        .map_err(|_| TransportError::Interrupted)?;
    cache.set_joint_count(joint_count);
    let (mut ctrl, files) = create_graph(&mut cache, &graph, exp)?;
    start_graph(&mut ctrl, &graph)?;
    let file = files[graph.task_index(&graph.torque).unwrap_or(0)].clone();
    let active = ActiveMeta::of(&ctrl, file.clone(), exp.controller.params.clone());
    let (fallback, fallback_meta) = match &exp.fallback {
        Some(f) => {
            let (inst, file) = create(&mut cache, f, exp)?;
            let g = Graph::single(inst);
            let meta = ActiveMeta::of(&g, file, f.params.clone());
            (Some(g), Some(meta))
        }
        None => (None, None),
    };
    let tasks = tasks::TaskBook::of(&graph, &ctrl);
    drop(images);
    Ok(Loaded {
        cache,
        ctrl,
        file,
        active,
        fallback,
        fallback_meta,
        tasks,
    })
}

/// The error of a loading thread that panicked instead of returning.
fn load_panicked(exp: &Experiment) -> SchedulerError {
    SchedulerError::Plugin(PluginError::Call {
        plugin: exp.controller.plugin.clone(),
        op: "load",
        message: "the thread loading the controller panicked".into(),
    })
}

/// The first start of every task of the configured graph, from rest (errors name the task).
fn start_graph(
    ctrl: &mut RtController,
    graph: &crate::config::GraphConfig,
) -> Result<(), PluginError> {
    for (t, cfg) in ctrl.tasks_mut().iter_mut().zip(&graph.tasks) {
        t.ctrl.start(&[], None).map_err(|e| match e {
            PluginError::Call {
                plugin,
                op,
                message,
            } => PluginError::Call {
                plugin: format!("{plugin} (task `{}`)", cfg.name),
                op,
                message,
            },
            other => other,
        })?;
    }
    Ok(())
}

/// Adds the control thread's counters and incidents to the loop's summary.
fn merge_report(summary: &mut SchedulerSummary, report: ControlReport) {
    let own = std::mem::take(&mut summary.incidents);
    summary.incidents = crate::incident::merge([own, report.incidents]);
    // The control thread has taken every outcome of the loop by now, so its plan is final.
    if !report.final_controller.is_empty() {
        summary.final_controller = report.final_controller;
    }
    summary.final_faulted = report.final_faulted;
    summary.first_fault = report.first_fault;
    summary.swaps = report.swaps;
    summary.param_changes = report.param_changes;
    summary.refused_changes = report.refused;
    if !report.latency_cycles.is_empty() {
        let l = &report.latency_cycles;
        summary.change_latency_cycles_max = l.iter().copied().max().unwrap_or(0);
        summary.change_latency_cycles_mean = l.iter().sum::<u64>() as f64 / l.len() as f64;
    }
}
