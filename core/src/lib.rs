//! backdrive core: the runtime of a bench — transport, driver protocol, control protocol,
//! scheduler, generic experiment config, real-time options, statistics and incidents.
//!
//! Every process of a bench (scheduler, plant simulator, hardware drivers, tools) links it.
//! It may depend on `backdrive-sdk` (sample types, plug-in ABI, blocks; re-exported here as
//! [`sample`], [`abi`] and [`blocks`] so all processes share one definition) and on iceoryx2;
//! it knows nothing of a particular driver's physics or config (the simulator's `plant:`
//! section is carried through unread). Controller plug-ins do not link it: they use the SDK.

#![warn(missing_docs)]

pub use backdrive_sdk::{abi, blocks, sample, signals};
pub mod clock;
pub mod config;
pub mod control;
pub mod driver;
pub mod incident;
pub mod loader;
pub mod passthrough;
pub mod plugin_file;
pub mod realtime;
pub mod rtcheck;
pub mod scheduler;
pub mod stats;
pub mod transport;
