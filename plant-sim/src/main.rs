//! `backdrive-plant-sim`: the simulated bench process.
use clap::Parser;

fn main() {
    backdrive_core::clock::mark("driver main");
    if let Err(e) = backdrive_plant_sim::run(backdrive_plant_sim::Args::parse()) {
        // One line with the whole cause chain; the launcher shows it to the user.
        eprintln!("{e:#}");
        std::process::exit(1);
    }
}
