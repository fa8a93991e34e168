//! The plant simulator: a two-inertia motor bench with backlash as a backdrive driver, and the
//! simulator's (and the paper's) content kept out of the middleware.
//!
//! * [`config`]: its own experiment sections, `plant:` and `disturbance:` (or `axes:` for
//!   several independent axes, [`axes`]), which core carries unread; [`load_experiment`] and [`with_overrides`] read and check them beside core's part.
//! * [`table1`]: the paper's Table I, once.
//! * [`model`]: the physics, integrated exactly between dead-zone crossings (with the RK4
//!   reference beside it); [`stability`]: the rule that rejects parameters whose motion the
//!   substep cannot resolve (substep count, stiffest mode).
//! * [`Sim`] ([`sim`]) wraps the model, one per axis, as a driver backend for the shared driver protocol, adds
//!   the sensors (encoder quantisation, force sensor), computes the summary as it goes and
//!   streams trace rows to a writer thread ([`trace`]), so memory does not grow with the run
//!   (the summary reports the process's peak RSS to show it).
//! * [`metrics`]: the one metrics implementation `run` ([`PlantSummary`]) and `compare` use.
//!
//! May depend on `backdrive-core` (driver protocol, generic config) and on no other workspace
//! crate.

#![warn(missing_docs)]

pub mod axes;
mod axis;
pub mod config;
pub mod metrics;
pub mod model;
pub mod sim;
pub mod stability;
pub mod summary;
pub mod trace;
pub use backdrive_sdk::table1;

pub use axes::AxisConfig;
pub use config::{
    DisturbanceConfig, ForceSensorConfig, PlantConfig, SimConfig, SineProfile, StepProfile,
};
pub use sim::Sim;
pub use summary::{AxisSummary, PlantSummary, summarize};
pub use trace::{
    TRACE_COLUMNS, TraceRow, TraceWriter, trace_header, write_trace, write_trace_axes,
};

use anyhow::Context;
use backdrive_core::config::{ConfigError, Experiment, Mode, Override, is_json, read_text};
use backdrive_core::driver::run_driver;
use std::path::{Path, PathBuf};

/// Command-line arguments of the simulator process.
#[derive(Debug, clap::Parser)]
#[command(
    name = "backdrive-plant-sim",
    about = "Simulated two-inertia motor bench (a backdrive driver)"
)]
pub struct Args {
    /// Resolved experiment (JSON, as written by `backdrive run`; RON also accepted).
    #[arg(long)]
    pub config: PathBuf,
    /// Instance name (service namespace).
    #[arg(long)]
    pub instance: String,
    /// Write the per-cycle trace CSV here.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Also write `d_hat,omega_l_ref` columns.
    #[arg(long)]
    pub extended_trace: bool,
    /// Write the summary JSON here (else stdout).
    #[arg(long)]
    pub summary: Option<PathBuf>,
}

/// Loads an experiment file (JSON from the launcher or RON by hand) with the simulator's
/// sections checked (from the RON text itself, so errors have positions) and stored back
/// resolved, defaults included, ready for `--set` and for the child processes.
pub fn load_experiment(path: &Path) -> Result<Experiment, ConfigError> {
    load_experiment_str(&read_text(path)?, &path.display().to_string())
}

/// [`load_experiment`] of the text of a file; errors name `file`.
pub fn load_experiment_str(text: &str, file: &str) -> Result<Experiment, ConfigError> {
    let mut exp = Experiment::from_str_any(text, file)?;
    let sim = if is_json(text) {
        SimConfig::from_experiment(&exp, file)?
    } else {
        let sim = SimConfig::from_ron(text, file)?;
        sim.check_resolution(&exp, file)?;
        sim
    };
    sim.store(&mut exp)?;
    Ok(exp)
}

/// Applies `--set` overrides (core's and the simulator's fields) and checks the result.
pub fn with_overrides(exp: &Experiment, overrides: &[Override]) -> Result<Experiment, ConfigError> {
    let exp = exp.with_overrides(overrides)?;
    SimConfig::from_experiment(&exp, "--set")?;
    Ok(exp)
}

/// The backlash half-width ε of a loaded experiment's plant (Table I's if it has none).
pub fn backlash_eps(exp: &Experiment) -> f64 {
    SimConfig::from_experiment(exp, "experiment")
        .map_or(table1::BACKLASH_EPS, |s| s.plant.backlash_eps)
}

/// Runs the simulator process: the driver loop (trace rows streamed as they are finished),
/// then the summary. Whatever happened, the rows simulated so far are in the trace.
pub fn run(args: Args) -> anyhow::Result<()> {
    let exp = load_experiment(&args.config)?;
    let sections = SimConfig::from_experiment(&exp, &args.config.display().to_string())?;
    let mut sim = Sim::new(&exp, &sections);
    if let Some(t) = &args.trace {
        // Lockstep has no deadline and its trace must be complete: there the loop waits for a
        // writer that falls behind.
        let wait = exp.mode == Mode::Lockstep;
        let joints = sim.axis_count();
        sim.stream_trace(TraceWriter::create_axes(
            t,
            args.extended_trace,
            joints,
            wait,
        )?);
    }
    let node = format!(
        "{}{}",
        backdrive_core::transport::PLANT_SIM_NODE_PREFIX,
        args.instance
    );
    let result = run_driver(&mut sim, &exp, &args.instance, &node);
    let (mut summary, trace) = sim.finish();
    trace?;
    let report = result.context("plant simulator")?;
    if let Some(k) = sim.non_finite_at() {
        anyhow::bail!(
            "the simulated state became NaN or infinite at cycle {k} (t = {} s); the plant's \
             parameters passed validation, so the commands or the disturbance drove it there",
            k as f64 * exp.period_s()
        );
    }
    summary.commands_missed = report.commands_missed;
    summary.interrupted = report.interrupted;
    summary.incidents = report.incidents;
    summary.realtime = report.realtime;
    summary.tick_lateness = report.tick_lateness;
    summary.periodic_timer = report.periodic_timer;
    summary.peak_rss_kib = summary::peak_rss_kib();
    backdrive_core::stats::write_summary(&summary, args.summary.as_deref())?;
    Ok(())
}
