//! Test plug-in `test_bad_abi`: a plug-in built for another ABI version (999). Its table is
//! not a `PluginVTable` at all, only the common header, so a host that called anything in it
//! would crash: the host must refuse it from the header alone.

use backdrive_core::abi::VTableHeader;

/// A table of a made-up future ABI: same header, different body.
#[repr(C)]
pub struct FutureTable {
    header: VTableHeader,
    something_else: [u64; 4],
}

static TABLE: FutureTable = FutureTable {
    header: VTableHeader {
        abi_version: 999,
        vtable_size: std::mem::size_of::<FutureTable>() as u32,
    },
    something_else: [0; 4],
};

/// Entry point with the standard name but a future table.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const FutureTable {
    &TABLE
}
