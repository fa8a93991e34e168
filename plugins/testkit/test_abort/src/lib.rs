//! Test plug-in `test_abort`: its table says it was built with `panic = "abort"`.
//!
//! The flag is faked: one workspace cannot build one crate with another panic strategy
//! (profiles set `panic` for every crate of a build, and a separate workspace just for this
//! test would compile the SDK a second time). The host's check reads only the flag, so the
//! refusal it tests is the real one.

use backdrive_sdk::abi::{PluginVTable, vtable_for};

const NAME: &str = "test_abort";
const TORQUE: f64 = 1e-3;
include!("../../fixed_torque.rs");

static TABLE: PluginVTable = vtable_for::<FixedTorque>(env!("CARGO_PKG_VERSION"), true);

/// Entry point with the standard name; returns the address of a static, so cannot panic.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const PluginVTable {
    &TABLE
}
