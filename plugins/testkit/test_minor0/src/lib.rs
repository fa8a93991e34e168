//! Test plug-in `test_minor0`: a plug-in built for ABI 2.0, whose table ends before the
//! `ports` entry point of 2.1. The host must load it as a controller with no ports and never
//! read the missing entry.

use backdrive_sdk::abi::{PluginVTable, VTABLE_SIZE_2_0, vtable_for};

const NAME: &str = "test_minor0";
const TORQUE: f64 = 4e-3;
include!("../../fixed_torque.rs");

/// The table as a 2.0 build has it: minor 0, and its size ends before `ports` (the field is
/// still in this static, but a 2.0 host or plug-in would not have it).
static TABLE: PluginVTable = {
    let mut t = vtable_for::<FixedTorque>(env!("CARGO_PKG_VERSION"), cfg!(panic = "abort"));
    t.header.minor = 0;
    t.header.vtable_size = VTABLE_SIZE_2_0 as u32;
    t
};

/// Entry point with the standard name; returns the address of a static, so cannot panic.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const PluginVTable {
    &TABLE
}
