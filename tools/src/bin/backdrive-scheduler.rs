//! `backdrive-scheduler`: the process that owns the control loop.
use clap::Parser;

fn main() {
    if let Err(e) = backdrive_tools::scheduler_main(backdrive_tools::SchedulerArgs::parse()) {
        // One line with the whole cause chain; the launcher shows it to the user.
        eprintln!("{e:#}");
        std::process::exit(1);
    }
}
