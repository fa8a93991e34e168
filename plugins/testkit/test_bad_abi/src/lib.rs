//! Test plug-in `test_bad_abi`: a plug-in built against ABI version 1. Its table is a v1
//! header (version 1, v1 table size) followed by garbage, not a v2 `PluginVTable`, so a host
//! that called anything in it would crash: the host must refuse it from the version prefix
//! alone, naming the file and both versions.

/// The version-1 header: the two fields every version's table starts with.
#[repr(C)]
pub struct V1Header {
    abi_version: u32,
    vtable_size: u32,
}

/// What a v1 table looks like from the outside: the header, then a body (here zeros).
#[repr(C)]
pub struct V1Table {
    header: V1Header,
    body: [u64; 120],
}

static TABLE: V1Table = V1Table {
    header: V1Header {
        abi_version: 1,
        vtable_size: std::mem::size_of::<V1Table>() as u32,
    },
    body: [0; 120],
};

/// Entry point with the standard name but a v1 table; cannot panic.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const V1Table {
    &TABLE
}
