//! The `extern "C"` side of the ABI: generic shims that turn [`PluginVTable`] calls into
//! [`Controller`] calls, [`vtable_for`] and the [`export_controller!`](crate::export_controller)
//! macro.
//!
//! Every shim catches panics: a panic never unwinds into the host, it comes back as
//! [`STATUS_PANIC`] with its message available through `last_error` or the error buffer.

use super::controller::Controller;
use super::layout::LayoutFingerprint;
use super::types::{
    ABI_MINOR, ABI_VERSION, BUILD_PANIC_ABORT, CreateInfo, ErrorBuf, PluginVTable, StepContext,
    VTableHeader, fixed,
};
use super::{STATUS_ERROR, STATUS_OK, STATUS_PANIC};
use crate::sample::{ActuatorCommand, SensorSample};
use crate::signals::{PortTable, Signal, SignalIo};
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};

struct Instance<C> {
    ctrl: C,
    last_error: String,
}

/// The message of a caught panic; the payload is dropped inside a catch too, since a payload
/// whose `Drop` panics would otherwise unwind into the host.
fn take_panic(payload: Box<dyn std::any::Any + Send>) -> String {
    let msg = panic_message(&*payload);
    if let Err(again) = catch_unwind(AssertUnwindSafe(move || drop(payload))) {
        std::mem::forget(again);
    }
    msg
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        format!("panicked: {s}")
    } else if let Some(s) = payload.downcast_ref::<String>() {
        format!("panicked: {s}")
    } else {
        "panicked with a non-text payload".to_string()
    }
}

fn quiet_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // The default hook prints (and with RUST_BACKTRACE=1 resolves a backtrace, ~60 ms) inside
    // the control cycle; the message reaches the host through `last_error` instead.
    ONCE.call_once(|| std::panic::set_hook(Box::new(|_| {})));
}

/// # Safety
/// `err` is null or a valid [`ErrorBuf`].
unsafe fn write_err(err: *mut ErrorBuf, msg: &str) {
    if !err.is_null() {
        // SAFETY: caller guarantees `err` is valid when non-null.
        unsafe { (*err).write(msg) };
    }
}

/// # Safety
/// `ptr` is valid for `len` bytes.
unsafe fn text<'a>(ptr: *const u8, len: usize) -> Result<&'a str, String> {
    if len == 0 {
        return Ok("");
    }
    // SAFETY: caller guarantees `ptr` is valid for `len` bytes.
    let bytes = unsafe { std::slice::from_raw_parts(ptr, len) };
    std::str::from_utf8(bytes).map_err(|e| format!("parameters are not UTF-8: {e}"))
}

unsafe extern "C" fn create_shim<C: Controller>(
    info: *const CreateInfo,
    params: *const u8,
    params_len: usize,
    out: *mut *mut c_void,
    err: *mut ErrorBuf,
) -> i32 {
    quiet_panics();
    let r = catch_unwind(|| {
        // SAFETY: the host passes a valid CreateInfo and a params buffer of params_len bytes.
        let info = unsafe { &*info };
        // SAFETY: as above.
        let p = unsafe { text(params, params_len) }?;
        C::new(C::parse_params(p)?, info)
    });
    let r = r.map(|made| {
        made.map(|ctrl| Instance {
            ctrl,
            last_error: String::new(),
        })
    });
    // SAFETY: the host passes a valid out pointer and error buffer.
    unsafe { finish_boxed(r, out, err) }
}

unsafe extern "C" fn start_shim<C: Controller>(
    obj: *mut c_void,
    history: *const SensorSample,
    history_len: usize,
    last_command: *const ActuatorCommand,
    err: *mut ErrorBuf,
) -> i32 {
    // SAFETY: obj came from create_shim::<C> and the host holds it exclusively.
    let inst = unsafe { &mut *obj.cast::<Instance<C>>() };
    let ctrl = &mut inst.ctrl;
    let h: &[SensorSample] = if history.is_null() || history_len == 0 {
        &[]
    } else {
        // SAFETY: the host passes history_len valid samples.
        unsafe { std::slice::from_raw_parts(history, history_len) }
    };
    // SAFETY: null or valid for the duration of the call.
    let c = unsafe { last_command.as_ref() };
    finish(catch_unwind(AssertUnwindSafe(|| ctrl.start(h, c))), err)
}

unsafe extern "C" fn step_shim<C: Controller>(
    obj: *mut c_void,
    ctx: *const StepContext,
    input: *const SensorSample,
    out: *mut ActuatorCommand,
) -> i32 {
    // SAFETY: obj came from create_shim::<C> and the host holds it exclusively.
    let inst = unsafe { &mut *obj.cast::<Instance<C>>() };
    let ctrl = &mut inst.ctrl;
    // SAFETY: the host passes a valid context, input and output, not aliased, for the call.
    let (x, i, o) = unsafe { (&*ctx, &*input, &mut *out) };
    // No check of `x.size` here, per step: the host refuses a plug-in whose StepContext
    // layout (size included) differs from its own at load, before any call.
    // SAFETY: the host points the signal slots at arrays of as many values as it says (or
    // passes null and 0), valid and not aliased for the call.
    let io = unsafe { signal_io(x) };
    match catch_unwind(AssertUnwindSafe(|| ctrl.process_io(x, io, i, o))) {
        Ok(Ok(())) => STATUS_OK,
        Ok(Err(e)) => {
            inst.last_error = e;
            STATUS_ERROR
        }
        Err(p) => {
            inst.last_error = take_panic(p);
            STATUS_PANIC
        }
    }
}

/// The safe view of the context's signal slots.
///
/// # Safety
/// `inputs`/`outputs` are null or valid for `input_count`/`output_count` [`Signal`]s, not
/// aliased, for the lifetime of the view.
unsafe fn signal_io<'a>(x: &StepContext) -> SignalIo<'a> {
    let inputs: &[Signal] = if x.inputs.is_null() || x.input_count == 0 {
        &[]
    } else {
        // SAFETY: per the contract above.
        unsafe { std::slice::from_raw_parts(x.inputs.cast(), x.input_count) }
    };
    let outputs: &mut [Signal] = if x.outputs.is_null() || x.output_count == 0 {
        &mut []
    } else {
        // SAFETY: per the contract above.
        unsafe { std::slice::from_raw_parts_mut(x.outputs.cast(), x.output_count) }
    };
    SignalIo::new(inputs, outputs)
}

unsafe extern "C" fn ports_shim<C: Controller>(out: *mut PortTable) {
    // Only reads two consts: cannot panic, but the contract says every entry point catches.
    let _ = catch_unwind(|| {
        if out.is_null() {
            return;
        }
        // The host's table may be older (smaller) than ours: write no more than its `size`.
        let mine = PortTable::of(C::INPUTS, C::OUTPUTS);
        // SAFETY: the host passes a valid PortTable with its `size` set.
        let room = unsafe { (*out).size } as usize;
        let n = room.min(std::mem::size_of::<PortTable>());
        // SAFETY: `n` bytes fit both tables; a byte copy of plain data.
        unsafe {
            std::ptr::copy_nonoverlapping((&raw const mine).cast::<u8>(), out.cast::<u8>(), n)
        };
    });
}

unsafe extern "C" fn parse_params_shim<C: Controller>(
    params: *const u8,
    params_len: usize,
    out: *mut *mut c_void,
    err: *mut ErrorBuf,
) -> i32 {
    quiet_panics();
    let r = catch_unwind(|| {
        // SAFETY: the host passes a params buffer of params_len bytes.
        let p = unsafe { text(params, params_len) }?;
        C::parse_params(p)
    });
    // SAFETY: the host passes a valid out pointer and error buffer.
    unsafe { finish_boxed(r, out, err) }
}

unsafe extern "C" fn swap_params_shim<C: Controller>(obj: *mut c_void, params: *mut c_void) -> i32 {
    // SAFETY: obj came from create_shim::<C>, params from parse_params_shim::<C>; the host
    // holds both exclusively.
    let (inst, p) = unsafe {
        (
            &mut *obj.cast::<Instance<C>>(),
            &mut *params.cast::<C::Params>(),
        )
    };
    let ctrl = &mut inst.ctrl;
    match catch_unwind(AssertUnwindSafe(|| ctrl.swap_params(p))) {
        Ok(()) => STATUS_OK,
        Err(p) => {
            inst.last_error = take_panic(p);
            STATUS_PANIC
        }
    }
}

unsafe extern "C" fn free_params_shim<C: Controller>(params: *mut c_void) {
    let _ = catch_unwind(|| {
        // SAFETY: params came from Box::into_raw in parse_params_shim::<C>, freed once.
        drop(unsafe { Box::from_raw(params.cast::<C::Params>()) });
    });
}

unsafe extern "C" fn stop_shim<C: Controller>(obj: *mut c_void, err: *mut ErrorBuf) -> i32 {
    // SAFETY: obj came from create_shim::<C> and the host holds it exclusively.
    let inst = unsafe { &mut *obj.cast::<Instance<C>>() };
    let ctrl = &mut inst.ctrl;
    finish(catch_unwind(AssertUnwindSafe(|| ctrl.stop())), err)
}

unsafe extern "C" fn last_error_shim<C: Controller>(obj: *mut c_void, err: *mut ErrorBuf) {
    // Copies bytes only: cannot panic, but the contract says every entry point catches.
    let _ = catch_unwind(|| {
        // SAFETY: obj came from create_shim::<C>; err is the host's buffer.
        let inst = unsafe { &*obj.cast::<Instance<C>>() };
        // SAFETY: err is the host's buffer.
        unsafe { write_err(err, &inst.last_error) };
    });
}

unsafe extern "C" fn destroy_shim<C: Controller>(obj: *mut c_void) {
    let _ = catch_unwind(|| {
        // SAFETY: obj came from Box::into_raw in create_shim::<C> and is destroyed once.
        drop(unsafe { Box::from_raw(obj.cast::<Instance<C>>()) });
    });
}

/// Like [`finish`], and on success moves the value to the heap and hands it to the host
/// through `out` (the host gives it back to the matching free/destroy shim).
///
/// # Safety
/// `out` is valid for a write; `err` is null or a valid [`ErrorBuf`].
unsafe fn finish_boxed<T>(
    r: std::thread::Result<Result<T, String>>,
    out: *mut *mut c_void,
    err: *mut ErrorBuf,
) -> i32 {
    let r = r.map(|made| {
        made.map(|v| {
            // SAFETY: the caller guarantees `out` is valid for a write.
            unsafe { *out = Box::into_raw(Box::new(v)).cast() };
        })
    });
    finish(r, err)
}

fn finish(r: std::thread::Result<Result<(), String>>, err: *mut ErrorBuf) -> i32 {
    match r {
        Ok(Ok(())) => STATUS_OK,
        Ok(Err(e)) => {
            // SAFETY: err is the host's buffer or null.
            unsafe { write_err(err, &e) };
            STATUS_ERROR
        }
        Err(p) => {
            // SAFETY: err is the host's buffer or null.
            unsafe { write_err(err, &take_panic(p)) };
            STATUS_PANIC
        }
    }
}

/// Builds the table of controller `C`; [`export_controller!`](crate::export_controller) calls
/// it in a `static` with the plug-in crate's version and `cfg!(panic = "abort")`, both of
/// which must be evaluated in the plug-in crate, not here.
pub const fn vtable_for<C: Controller>(plugin_version: &str, panic_abort: bool) -> PluginVTable {
    PluginVTable {
        header: VTableHeader {
            abi_version: ABI_VERSION,
            vtable_size: std::mem::size_of::<PluginVTable>() as u32,
            minor: ABI_MINOR,
            build_flags: if panic_abort { BUILD_PANIC_ABORT } else { 0 },
        },
        layout: LayoutFingerprint::CURRENT,
        name: fixed(C::NAME),
        plugin_version: fixed(plugin_version),
        create: create_shim::<C>,
        start: start_shim::<C>,
        step: step_shim::<C>,
        parse_params: parse_params_shim::<C>,
        swap_params: swap_params_shim::<C>,
        free_params: free_params_shim::<C>,
        last_error: last_error_shim::<C>,
        stop: stop_shim::<C>,
        destroy: destroy_shim::<C>,
        ports: ports_shim::<C>,
    }
}

/// Exports a [`Controller`] type as a backdrive plug-in (use once per `cdylib`).
#[macro_export]
macro_rules! export_controller {
    ($ty:ty) => {
        // Built at compile time: `cfg!` and `env!` here are the plug-in crate's.
        static __BACKDRIVE_VTABLE: $crate::abi::PluginVTable =
            $crate::abi::vtable_for::<$ty>(env!("CARGO_PKG_VERSION"), cfg!(panic = "abort"));

        /// Entry point the backdrive host looks up. It only takes the address of a static, so
        /// it cannot panic.
        #[unsafe(no_mangle)]
        pub extern "C" fn backdrive_plugin_entry() -> *const $crate::abi::PluginVTable {
            &__BACKDRIVE_VTABLE
        }
    };
}
