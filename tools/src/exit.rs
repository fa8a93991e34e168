//! The exit codes of `backdrive`: one meaning each, so scripts can tell a usage error from a
//! failed run from a refused request (listed in the README).

/// Done.
pub const OK: i32 = 0;
/// An error: bad config, file or value (the message names it), or a failed run.
pub const FAILED: i32 = 1;
/// A usage error: unknown option, missing argument (clap's own code).
pub const USAGE: i32 = 2;
/// The run finished but its recording is incomplete, or `info`/`export` read a truncated file.
pub const RECORDING_INCOMPLETE: i32 = 3;
/// The run finished with no controller active (it faulted and nothing took over).
pub const FAULTED: i32 = 4;
/// A control request (`switch`, `set`, …) was refused by the bench.
pub const REFUSED: i32 = 5;
/// Interrupted by SIGINT or SIGTERM.
pub const INTERRUPTED: i32 = 130;
