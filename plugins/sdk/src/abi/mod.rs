//! The versioned C ABI between the host and controller plug-ins, and the safe side of it.
//!
//! A plug-in is a `cdylib` that exports one symbol, [`ENTRY_SYMBOL`], returning a pointer to a
//! static [`PluginVTable`]. The table opens with its version, size and build flags, then the
//! layouts of every type that crosses the boundary; the host checks all of them before it
//! calls anything else. Plug-in authors never touch this layer: they implement [`Controller`]
//! and call [`export_controller!`](crate::export_controller):
//!
//! ```
//! use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate};
//! use backdrive_sdk::blocks::BackwardDiff;
//! use backdrive_sdk::sample::{ActuatorCommand, SensorSample};
//!
//! #[derive(serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Params { b: f64 }
//! impl Validate for Params {
//!     fn validate(&self) -> Result<(), String> {
//!         backdrive_sdk::abi::require_non_negative("b", self.b)
//!     }
//! }
//!
//! struct Damp { p: Params, vel: BackwardDiff }
//! impl Controller for Damp {
//!     const NAME: &'static str = "damp";
//!     type Params = Params;
//!     fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
//!         Ok(Damp { p, vel: BackwardDiff::new(info.period_s) })
//!     }
//!     fn process(
//!         &mut self,
//!         ctx: &StepContext,
//!         input: &SensorSample,
//!         out: &mut ActuatorCommand,
//!     ) -> Result<(), String> {
//!         out.torque_ref[0] = -self.p.b * self.vel.step(input.joints[0].motor_angle, ctx);
//!         Ok(())
//!     }
//!     fn params_mut(&mut self) -> &mut Params { &mut self.p }
//! }
//! // In the plug-in crate: backdrive_sdk::export_controller!(Damp);
//! ```
//!
//! Modules by concern: [`types`] (the C structs and the table), [`layout`] (the layout check
//! data), [`controller`] (the safe trait and parameter helpers), [`shims`] (the `extern "C"`
//! functions and the export macro).

pub mod controller;
pub mod layout;
pub mod shims;
pub mod types;

pub use controller::{
    Controller, HISTORY, Validate, controller_id, parse_params, require_non_negative,
    require_positive,
};
pub use layout::{LayoutFingerprint, TypeLayout};
pub use shims::vtable_for;
pub use types::{
    ABI_MINOR, ABI_VERSION, BUILD_PANIC_ABORT, CreateInfo, ErrorBuf, PluginVTable, StepContext,
    VTABLE_SIZE_2_0, VTableHeader, VersionPrefix, cstr_field,
};

/// Name of the symbol every plug-in exports (`extern "C" fn() -> *const PluginVTable`).
pub const ENTRY_SYMBOL: &str = "backdrive_plugin_entry";

/// Signature of the exported entry symbol.
pub type EntryFn = unsafe extern "C" fn() -> *const PluginVTable;

/// Call succeeded.
pub const STATUS_OK: i32 = 0;
/// Call failed; the error buffer (or `last_error`) holds the reason.
pub const STATUS_ERROR: i32 = 1;
/// The plug-in panicked; the panic was caught inside it.
pub const STATUS_PANIC: i32 = 2;
