//! `backdrive-recorder`: records a bench's services to MCAP.
use clap::Parser;

fn main() {
    let args = backdrive_tools::cli::RecorderArgs::parse();
    if let Err(e) = backdrive_tools::recording::recorder_main(args) {
        // One line with the whole cause chain; the launcher shows it to the user.
        eprintln!("{e:#}");
        std::process::exit(1);
    }
}
