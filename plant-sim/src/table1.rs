//! Table I of Yamada & Fujimoto: the bench the simulator models by default.
//!
//! The one place these numbers live in plant-sim; when the SDK's `table1` lands this module
//! becomes a re-export of it.

/// Motor-side inertia J_M [kg m²].
pub const J_M: f64 = 1.03e-3;
/// Motor-side viscous friction D_M [Nms/rad].
pub const D_M: f64 = 8.00e-3;
/// Torsional stiffness K [Nm/rad].
pub const K: f64 = 99.0;
/// Load-side inertia J_L [kg m²].
pub const J_L: f64 = 0.870e-3;
/// Load-side viscous friction D_L [Nms/rad].
pub const D_L: f64 = 1.71e-3;
/// Backlash half-width ε [rad].
pub const BACKLASH_EPS: f64 = 6.0e-3;
