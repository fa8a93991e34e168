//! `backdrive`: the command line.
use clap::Parser;

fn main() {
    let code = backdrive_tools::main(backdrive_tools::Cli::parse());
    std::process::exit(code);
}
