//! `backdrive-plant-sim`: the simulated bench process.
use clap::Parser;

fn main() -> anyhow::Result<()> {
    backdrive_plant_sim::run(backdrive_plant_sim::Args::parse())
}
