//! Test plug-in `test_minor0`: a plug-in built for ABI 2.0, whose table ends before the
//! `ports` entry point of 2.1. The host must load it as a controller with no ports and never
//! read the missing entry.

use backdrive_sdk::abi::{
    ErrorBuf, LayoutFingerprint, PluginVTable, VTABLE_SIZE_2_0, VTableHeader, vtable_for,
};
use std::ffi::c_void;

const NAME: &str = "test_minor0";
const TORQUE: f64 = 4e-3;
include!("../../fixed_torque.rs");

/// The table a 2.0 build exports: 2.0's fields only, so the static ends where `ports` would
/// begin (a host that referenced it as a whole 2.1 table would reach past its end).
#[repr(C)]
pub struct Table20 {
    header: VTableHeader,
    layout: LayoutFingerprint,
    name: [u8; 64],
    plugin_version: [u8; 32],
    create: unsafe extern "C" fn(
        *const CreateInfo,
        *const u8,
        usize,
        *mut *mut c_void,
        *mut ErrorBuf,
    ) -> i32,
    start: unsafe extern "C" fn(
        *mut c_void,
        *const SensorSample,
        usize,
        *const ActuatorCommand,
        *mut ErrorBuf,
    ) -> i32,
    step: unsafe extern "C" fn(
        *mut c_void,
        *const StepContext,
        *const SensorSample,
        *mut ActuatorCommand,
    ) -> i32,
    parse_params: unsafe extern "C" fn(*const u8, usize, *mut *mut c_void, *mut ErrorBuf) -> i32,
    swap_params: unsafe extern "C" fn(*mut c_void, *mut c_void) -> i32,
    free_params: unsafe extern "C" fn(*mut c_void),
    last_error: unsafe extern "C" fn(*mut c_void, *mut ErrorBuf),
    stop: unsafe extern "C" fn(*mut c_void, *mut ErrorBuf) -> i32,
    destroy: unsafe extern "C" fn(*mut c_void),
}

const _: () = assert!(std::mem::size_of::<Table20>() == VTABLE_SIZE_2_0);

static TABLE: Table20 = {
    let t = vtable_for::<FixedTorque>(env!("CARGO_PKG_VERSION"), cfg!(panic = "abort"));
    let mut header = t.header;
    header.minor = 0;
    header.vtable_size = VTABLE_SIZE_2_0 as u32;
    Table20 {
        header,
        layout: t.layout,
        name: t.name,
        plugin_version: t.plugin_version,
        create: t.create,
        start: t.start,
        step: t.step,
        parse_params: t.parse_params,
        swap_params: t.swap_params,
        free_params: t.free_params,
        last_error: t.last_error,
        stop: t.stop,
        destroy: t.destroy,
    }
};

/// Entry point with the standard name; returns the address of a static, so cannot panic. The
/// pointer type is the ABI's; the host reads only the `vtable_size` bytes the header declares.
#[unsafe(no_mangle)]
pub extern "C" fn backdrive_plugin_entry() -> *const PluginVTable {
    std::ptr::addr_of!(TABLE).cast()
}
