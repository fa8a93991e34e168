//! Logging for the command line with `tracing`: `RUST_LOG` when set, else `-q` (warnings
//! only), the default (what the command says it is doing), `-v` (plus the children's stderr,
//! each line under its process's name, with levels and times) or `-vv` (everything).

use tracing_subscriber::EnvFilter;

/// Installs the subscriber on stderr; a second call (tests) keeps the first.
pub fn init(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        _ => "trace",
    };
    // Our crates at `level`; dependencies only from -vv on (or as RUST_LOG says).
    let default = if verbose >= 2 {
        level.to_string()
    } else {
        format!("warn,backdrive={level},backdrive_core={level},backdrive_tools={level}")
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    // The default view reads like plain messages; -v adds level, time and source.
    let _ = if verbose == 0 {
        b.without_time()
            .with_level(false)
            .with_target(false)
            .try_init()
    } else {
        b.with_target(true).try_init()
    };
}
