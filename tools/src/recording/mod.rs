//! Recording to MCAP and reading it back: the recorder process ([`writer`]), the file layout
//! ([`schema`]), the robust reader ([`reader`]) and the data behind `replay` ([`replay`]).
//!
//! MCAP profile `ros2`, so rosbag2 tools, `rosbags` and Foxglove open a recording as it is:
//! one channel per service under `/backdrive/…` plus `/joint_states`
//! (`sensor_msgs/msg/JointState`), every one `cdr` with a `ros2msg` schema and the
//! `offered_qos_profiles` rosbag2 writes. Sensor, command, ground-truth and loop-statistics
//! payloads are `#[repr(C)]` with naturally aligned fields, so their CDR body is exactly their
//! in-memory bytes after the 4-byte CDR header; events and joint states, which have strings
//! and sequences, go through a CDR serialiser ([`ros2`]). The resolved experiment (RON) and
//! the software version go into a `backdrive` metadata record at the start of the file;
//! counts, cycle ranges and gaps into `backdrive.recording` at a clean end, which is what
//! `info` reads ([`summary`]).
//!
//! Messages are in log-time order across the file ([`order`]); log times are the recording's
//! start wall time plus plant time, publish times the wall clock at receipt. The reader also
//! reads recordings from before this layout (bare topic names, `json` events).

pub mod order;
pub mod reader;
pub mod replay;
pub mod ros2;
pub mod schema;
pub mod signals;
mod sink;
pub mod stepped;
pub mod summary;
pub mod writer;
#[cfg(test)]
mod writer_tests;

pub use crate::cli::RecorderArgs;
pub use reader::{Recording, gaps, trace_rows};
pub use replay::{
    ReplayBackend, compare_commands, read_commands, replay_driver, schedule_from_events,
};
pub use schema::{CHANNELS, Kind, Pod, bytes_of, from_bytes};
pub use stepped::{Stepped, stepped};
pub use writer::recorder_main;
