//! Recording to MCAP and reading it back: the recorder process ([`writer`]), the file layout
//! ([`schema`]), the robust reader ([`reader`]) and the data behind `replay` ([`replay`]).
//!
//! One MCAP channel per service. Sensor, command, ground-truth and loop-statistics messages are
//! `cdr` with `ros2msg` schemas (Foxglove and the ROS 2 tooling decode them without plug-ins):
//! the payload types are `#[repr(C)]` with naturally aligned fields, so their CDR body is
//! exactly their in-memory bytes after the 4-byte CDR header. Control events are `json`. The
//! resolved experiment (RON) and the software version go into a `backdrive` metadata record
//! at the start of the file; counts and gaps into `backdrive.recording` at a clean end.
//!
//! Log times are plant time (deterministic); publish times are the wall clock.

pub mod reader;
pub mod replay;
pub mod schema;
pub mod stepped;
pub mod writer;

pub use crate::cli::RecorderArgs;
pub use reader::{Recording, gaps, trace_rows};
pub use replay::{
    ReplayBackend, compare_commands, read_commands, replay_driver, schedule_from_events,
};
pub use schema::{Pod, TOPICS, bytes_of, from_bytes};
pub use stepped::{Stepped, stepped};
pub use writer::recorder_main;
