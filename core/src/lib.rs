//! backdrive core: sample types, the controller plug-in ABI and loader, the scheduler loop,
//! the driver protocol, configs and statistics.
//!
//! The crate is shared by every process of a bench (scheduler, plant simulator, hardware
//! drivers, tools) and linked into every controller plug-in, so sample layouts agree by
//! construction; the plug-in loader still checks them ([`loader::Plugin::load`]).

#![warn(missing_docs)]

pub use backdrive_sdk::{abi, blocks, sample};
pub mod clock;
pub mod config;
pub mod control;
pub mod driver;
pub mod loader;
pub mod plugin_file;
pub mod rtcheck;
pub mod scheduler;
pub mod stats;
pub mod transport;
