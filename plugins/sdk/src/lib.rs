//! backdrive SDK: everything a controller plug-in is written against, and nothing more.
//!
//! - [`sample`]: the `#[repr(C)]` payloads every process of a bench exchanges (sensor sample,
//!   actuator command, ground truth, loop statistics).
//! - [`abi`]: the versioned C ABI between the host and a plug-in (C types, layout check data,
//!   the safe [`abi::Controller`] trait, the `extern "C"` shims and [`export_controller!`]).
//! - [`blocks`]: the discrete-time building blocks controllers share (filters, differentiator,
//!   model impedance, disturbance observer, impedance law).
//! - [`signals`]: named signals between chained controllers (declared ports, the step's view).
//! - [`table1`]: the plant constants of Table I of the paper, written once.
//! - [`per_joint`]: a parameter given once for all joints or once per joint.
//!
//! Dependencies: `serde`, `serde_json` and `bytemuck` (plain-old-data samples) only, plus
//! `iceoryx2` behind the `iceoryx2` feature
//! (the runtime turns it on so the samples derive `ZeroCopySend`). A plug-in depends on this
//! crate alone and never compiles the middleware.

#![warn(missing_docs)]

pub mod abi;
pub mod blocks;
pub mod per_joint;
pub mod sample;
pub mod signals;
pub mod table1;
