//! Test plug-in `test_newer_minor`: a plug-in of a later minor ABI version, which appended an
//! entry point to the table. The host knows neither the minor nor the entry point; it must
//! still load the plug-in, run it through the part of the table it knows, and never read past
//! that part.

use backdrive_sdk::abi::{ABI_MINOR, PluginVTable, vtable_for};

const NAME: &str = "test_newer_minor";
const TORQUE: f64 = 3e-3;
include!("../../fixed_torque.rs");

/// The version-2 table with one entry point appended, as a newer minor would have it.
#[repr(C)]
pub struct NewerTable {
    base: PluginVTable,
    /// The appended entry point: reports how often it was called (never, by this host).
    calls_of_appended_entry: extern "C" fn() -> u64,
}

extern "C" fn appended_entry() -> u64 {
    0
}

static TABLE: NewerTable = NewerTable {
    base: {
        let mut t = vtable_for::<FixedTorque>(env!("CARGO_PKG_VERSION"), cfg!(panic = "abort"));
        t.header.minor = ABI_MINOR + 1;
        t.header.vtable_size = std::mem::size_of::<NewerTable>() as u32;
        t
    },
    calls_of_appended_entry: appended_entry,
};

/// Entry point with the standard name; returns the address of a static, so cannot panic.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const PluginVTable {
    &TABLE.base
}
