//! `backdrive-scheduler`: the process that owns the control loop.
use clap::Parser;

fn main() -> anyhow::Result<()> {
    backdrive_tools::scheduler_main(backdrive_tools::SchedulerArgs::parse())
}
