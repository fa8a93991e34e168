//! The scheduler: owns the control loop, runs the active controller plug-in every cycle.
//!
//! Each cycle it takes the newest sensor sample, lets the controller write the command straight
//! into a loaned shared-memory slot, and publishes it. The loop is triggered by the driver's
//! samples (the driver's clock is the bench's clock, as with a fieldbus master); in real-time
//! mode the scheduler keeps an ideal time grid anchored at the first sample and measures its
//! lateness and deadlines against it.
//!
//! ```no_run
//! use backdrive_core::{config::Experiment, scheduler};
//! let exp = Experiment::load("configs/paper/proposed.ron".as_ref())?;
//! let dirs = backdrive_core::config::plugin_search_dirs(&exp, None);
//! let summary = scheduler::run_scheduler(&exp, "demo", &dirs)?;
//! println!("{} cycles, {} missed", summary.cycles, summary.missed_deadlines);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::abi::CreateInfo;
use crate::clock;
use crate::config::{Experiment, Mode};
use crate::loader::{Plugin, PluginError, StepFault, resolve};
use crate::sample::{ActuatorCommand, COMMAND_FAULT, COMMAND_LAST, SENSOR_LAST, SensorSample};
use crate::stats::{Histogram, SchedulerSummary};
use crate::transport::{Names, Received, SchedulerPorts, TransportError, node};
use std::path::PathBuf;
use std::time::Duration;

/// Errors of a scheduler run.
#[derive(Debug, thiserror::Error)]
pub enum SchedulerError {
    /// Finding, loading or creating the controller failed.
    #[error(transparent)]
    Plugin(#[from] PluginError),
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
}

/// Loads the configured plug-in and creates the controller (off the real-time path).
pub fn load_controller(
    exp: &Experiment,
    plugin_dirs: &[PathBuf],
) -> Result<crate::loader::ControllerInstance, PluginError> {
    let path = resolve(&exp.controller.plugin, plugin_dirs)?;
    let plugin = Plugin::load(&path)?;
    let info = CreateInfo {
        period_s: exp.period_s(),
        joint_count: 1,
        reserved: 0,
    };
    let mut ctrl = plugin.create(&info, &exp.controller_params_json())?;
    ctrl.start(None, None)?;
    Ok(ctrl)
}

/// Runs the loop of instance `instance` for the configured number of cycles.
pub fn run_scheduler(
    exp: &Experiment,
    instance: &str,
    plugin_dirs: &[PathBuf],
) -> Result<SchedulerSummary, SchedulerError> {
    let mut ctrl = load_controller(exp, plugin_dirs)?;
    let names = Names::new(instance);
    let node = node(&format!("backdrive-scheduler-{instance}"))?;
    let ports = SchedulerPorts::open(&node, &names, exp.wait)?;
    let n = exp.cycles();
    let period_ns = (exp.period_s() * 1e9).round() as u64;
    let timeout = Duration::from_secs_f64(exp.startup_timeout_s);

    let mut summary = SchedulerSummary {
        rate_hz: exp.rate_hz,
        mode: format!("{:?}", exp.mode),
        controller: ctrl.plugin().name().to_string(),
        controller_path: ctrl.plugin().path().display().to_string(),
        ..Default::default()
    };
    let mut compute = Histogram::new();
    let mut lateness = Histogram::new();
    let mut cycle_time = Histogram::new();
    let mut faulted = false;
    let mut first_fault: Option<(u64, StepFault)> = None;
    let mut last_cycle: Option<u64> = None;
    let mut t_anchor = 0u64;
    let mut t_first = 0u64;
    let mut t_prev = 0u64;
    clock::tighten_timer_slack();

    // ---- real-time path: no allocation, no locks, no logging until the loop ends ----
    loop {
        let sample = match ports
            .sensor
            .wait_for(timeout, |s| last_cycle.is_none_or(|l| s.cycle > l))
        {
            Received::Message(s) => s,
            Received::Interrupted => {
                summary.interrupted = true;
                break;
            }
            Received::Timeout => {
                return Err(match last_cycle {
                    None => SchedulerError::NoDriver {
                        service: ports.sensor.service().to_string(),
                        instance: instance.to_string(),
                        timeout_s: exp.startup_timeout_s,
                    },
                    Some(l) => SchedulerError::DriverLost {
                        service: ports.sensor.service().to_string(),
                        last_cycle: l,
                        timeout_s: exp.startup_timeout_s,
                    },
                });
            }
        };
        // In real time take the newest sample; older ones are counted as skipped cycles.
        let sample = match exp.mode {
            Mode::Realtime => ports.sensor.newest().unwrap_or(sample),
            Mode::Lockstep => sample,
        };
        let t_start = clock::now_ns();
        let s: &SensorSample = &sample;
        // The ideal grid is anchored at the earliest arrival seen (cycle 0 is the handshake and
        // arrives before the driver's clock starts, so it does not count).
        let ideal_zero = t_start.saturating_sub(s.cycle * period_ns);
        if s.cycle == 1 || (s.cycle > 1 && ideal_zero < t_anchor) || last_cycle.is_none() {
            t_anchor = ideal_zero;
        }
        if last_cycle.is_some() {
            cycle_time.record(t_start - t_prev);
        } else {
            t_first = t_start;
        }
        if let (Mode::Realtime, Some(l)) = (exp.mode, last_cycle) {
            let skipped = s.cycle - l - 1;
            summary.stale_samples += skipped;
            summary.missed_deadlines += skipped;
        }
        t_prev = t_start;
        let last = s.status & SENSOR_LAST != 0 || s.cycle + 1 >= n;
        let cycle = s.cycle;
        ports
            .command
            .publish_with(ActuatorCommand::answering(s), |cmd| {
                if !faulted && let Err(f) = ctrl.step(s, cmd) {
                    faulted = true;
                    first_fault = Some((cycle, f));
                }
                if faulted {
                    // Safe fallback after a fault: zero torque, flagged, for the rest of the run.
                    cmd.torque_ref = [0.0; crate::sample::MAX_JOINTS];
                    cmd.status |= COMMAND_FAULT;
                    summary.faults += 1;
                }
                if last {
                    cmd.status |= COMMAND_LAST;
                }
            })?;
        let t_end = clock::now_ns();
        compute.record(t_end - t_start);
        match exp.mode {
            Mode::Lockstep => {
                if t_end - t_start > period_ns {
                    summary.missed_deadlines += 1;
                }
            }
            Mode::Realtime => {
                let ideal = t_anchor + cycle * period_ns;
                lateness.record(t_start.saturating_sub(ideal));
                if t_end > ideal + period_ns {
                    summary.missed_deadlines += 1;
                }
            }
        }
        summary.cycles += 1;
        last_cycle = Some(cycle);
        drop(sample);
        if last {
            break;
        }
    }
    // ---- end of real-time path ----
    summary.wall_s = (clock::now_ns() - t_first) as f64 * 1e-9;
    summary.compute = compute.summary();
    summary.lateness = lateness.summary();
    summary.cycle_time = cycle_time.summary();
    summary.first_fault = first_fault.map(|(k, f)| {
        let kind = match f {
            StepFault::Panic => "panic",
            StepFault::Error => "error",
        };
        (
            k,
            format!(
                "{kind} in controller '{}': {}",
                summary.controller,
                ctrl.last_error()
            ),
        )
    });
    Ok(summary)
}
