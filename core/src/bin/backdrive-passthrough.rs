//! `backdrive-passthrough`: the pass-through driver process (no physics; see
//! [`backdrive_core::passthrough`]), for measuring the middleware without a plant.
//!
//! Takes the same arguments as `backdrive-plant-sim` (`--config --instance --summary`) and
//! writes its [`DriverReport`](backdrive_core::driver::DriverReport) as JSON at the end. The
//! experiment's driver sections (`plant:`, …) are carried unread.

use anyhow::Context;
use backdrive_core::config::Experiment;
use backdrive_core::driver::run_driver;
use backdrive_core::passthrough::{PASSTHROUGH_NODE_PREFIX, PassThrough};
use clap::Parser;
use std::path::PathBuf;

/// Arguments of the `backdrive-passthrough` process.
#[derive(Debug, Parser)]
#[command(
    name = "backdrive-passthrough",
    about = "A backdrive driver that echoes each command into the next sample (no physics)"
)]
struct Args {
    /// Resolved experiment (JSON from `backdrive run`, or RON).
    #[arg(long)]
    config: PathBuf,
    /// Instance name (service namespace).
    #[arg(long)]
    instance: String,
    /// Write the summary JSON here (else stdout).
    #[arg(long)]
    summary: Option<PathBuf>,
}

fn passthrough_main(a: Args) -> anyhow::Result<()> {
    let exp = Experiment::load(&a.config)?;
    let node = format!("{PASSTHROUGH_NODE_PREFIX}{}", a.instance);
    let report = run_driver(&mut PassThrough::new(), &exp, &a.instance, &node)
        .context("pass-through driver")?;
    backdrive_core::stats::write_summary(&report, a.summary.as_deref())?;
    Ok(())
}

fn main() {
    if let Err(e) = passthrough_main(Args::parse()) {
        // One line with the whole cause chain; the launcher shows it to the user.
        eprintln!("{e:#}");
        std::process::exit(1);
    }
}
