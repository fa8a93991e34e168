//! `backdrive-scheduler`: the process that owns the control loop of one bench instance.
//!
//! Started by `backdrive run` (the launcher finds it next to its own executable) with the
//! resolved experiment; writes its [`SchedulerSummary`](backdrive_core::stats::SchedulerSummary)
//! as JSON at the end.

use anyhow::Context;
use backdrive_core::config::{Experiment, plugin_search_dirs};
use clap::Parser;
use std::path::PathBuf;

// Counts heap allocations on the real-time thread (reported as `rt_allocations`) and serves
// iceoryx2's per-loan one from a preallocated pool (`rt_pooled_allocations`).
#[global_allocator]
static ALLOC: backdrive_core::rtcheck::CountingAlloc = backdrive_core::rtcheck::CountingAlloc;

/// Arguments of the `backdrive-scheduler` process.
#[derive(Debug, Parser)]
#[command(
    name = "backdrive-scheduler",
    about = "The backdrive control loop process"
)]
struct SchedulerArgs {
    /// Resolved experiment (JSON from `backdrive run`, or RON).
    #[arg(long)]
    config: PathBuf,
    /// Instance name (service namespace).
    #[arg(long)]
    instance: String,
    /// Write the summary JSON here (else stdout).
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Plug-in directories (default: the config's, $BACKDRIVE_PLUGIN_PATH, this executable's).
    #[arg(long = "plugin-dir")]
    plugin_dirs: Vec<PathBuf>,
    /// Replace a scheduler that died: join the running driver, whose cycle 0 is this run
    /// cycle (the launcher passes it when it restarts a scheduler).
    #[arg(long = "resume-offset")]
    resume_offset: Option<u64>,
}

/// Runs the scheduler process.
fn scheduler_main(a: SchedulerArgs) -> anyhow::Result<()> {
    let exp = Experiment::load(&a.config)?;
    let dirs = if a.plugin_dirs.is_empty() {
        plugin_search_dirs(&exp, a.config.parent())
    } else {
        a.plugin_dirs.clone()
    };
    let resume = a
        .resume_offset
        .map(|offset| backdrive_core::scheduler::Resume { offset });
    let summary =
        backdrive_core::scheduler::run_scheduler_resumed(&exp, &a.instance, &dirs, resume)
            .context("scheduler")?;
    backdrive_core::clock::mark("scheduler done");
    backdrive_core::stats::write_summary(&summary, a.summary.as_deref())?;
    Ok(())
}

fn main() {
    backdrive_core::clock::mark("scheduler main");
    backdrive_core::rtcheck::installed();
    if let Err(e) = scheduler_main(SchedulerArgs::parse()) {
        // One line with the whole cause chain; the launcher shows it to the user.
        eprintln!("{e:#}");
        std::process::exit(1);
    }
}
