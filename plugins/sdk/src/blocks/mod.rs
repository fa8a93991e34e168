//! Discrete-time building blocks shared by every controller plug-in.
//!
//! One implementation each, unit-tested against the analytic response, so that two plug-ins
//! that both "low-pass at 1 kHz" really do the same thing. Every `step` takes the
//! [`StepContext`](crate::abi::StepContext) of the sample and advances by its actual interval;
//! at the nominal interval it uses coefficients precomputed at construction.
//!
//! ```
//! use backdrive_sdk::abi::StepContext;
//! use backdrive_sdk::blocks::LowPass;
//! let mut f = LowPass::new(1000.0, 1e-4);
//! let y = f.step(1.0, &StepContext::nominal(1e-4));
//! assert!(y > 0.0 && y < 1.0);
//! ```

mod filters;
mod impedance;
mod observer;

pub use filters::{BackwardDiff, LowPass, ModelImpedance};
pub use impedance::{ImpedanceLaw, ImpedanceParams};
pub use observer::{DisturbanceObserver, NominalPlant, ObserverModel, table1_d_l, table1_j_l};
