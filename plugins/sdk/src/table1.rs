//! Table I of Yamada & Fujimoto: the bench's plant constants, the one place they are written.
//!
//! The blocks' nominal plant ([`crate::blocks::NominalPlant::default`]) and the model
//! impedance defaults use them; a simulator of the bench should too.

/// Motor-side inertia J_M [kg m²].
pub const J_M: f64 = 1.03e-3;
/// Motor-side viscosity D_M [Nms/rad].
pub const D_M: f64 = 8.00e-3;
/// Shaft stiffness K [Nm/rad].
pub const K: f64 = 99.0;
/// Load-side inertia J_L [kg m²].
pub const J_L: f64 = 0.870e-3;
/// Load-side viscosity D_L [Nms/rad].
pub const D_L: f64 = 1.71e-3;
/// Backlash half-width ε of the paper's simulation (Section IV) [rad].
pub const BACKLASH_EPS: f64 = 6.0e-3;
