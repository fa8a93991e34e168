//! `backdrive-scheduler`: the process that owns the control loop.
use clap::Parser;

// Counts heap allocations on the real-time thread (reported as `rt_allocations`).
#[global_allocator]
static ALLOC: backdrive_core::rtcheck::CountingAlloc = backdrive_core::rtcheck::CountingAlloc;

fn main() {
    backdrive_core::rtcheck::installed();
    if let Err(e) = backdrive_tools::scheduler_main(backdrive_tools::SchedulerArgs::parse()) {
        // One line with the whole cause chain; the launcher shows it to the user.
        eprintln!("{e:#}");
        std::process::exit(1);
    }
}
