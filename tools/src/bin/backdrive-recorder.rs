//! `backdrive-recorder`: records a bench's services to MCAP.
use clap::Parser;

fn main() -> anyhow::Result<()> {
    backdrive_tools::recording::recorder_main(backdrive_tools::recording::RecorderArgs::parse())
}
