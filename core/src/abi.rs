//! The versioned C ABI between the scheduler and controller plug-ins, and the safe side of it.
//!
//! A plug-in is a `cdylib` that exports one symbol, [`ENTRY_SYMBOL`], returning a pointer to a
//! static [`PluginVTable`]. The table opens with its ABI version and size, then a fingerprint of
//! the sample layouts; the host checks all three before it calls anything else
//! ([`crate::loader`]). Plug-in authors never touch this layer: they implement [`Controller`]
//! and call [`export_controller!`](crate::export_controller):
//!
//! ```
//! use backdrive_core::abi::{Controller, CreateInfo};
//! use backdrive_core::sample::{ActuatorCommand, SensorSample};
//!
//! struct Hold;
//! impl Controller for Hold {
//!     const NAME: &'static str = "hold";
//!     type Params = ();
//!     fn parse_params(_json: &str) -> Result<(), String> { Ok(()) }
//!     fn new(_params: (), _info: &CreateInfo) -> Result<Self, String> { Ok(Hold) }
//!     fn swap_params(&mut self, _params: &mut ()) {}
//!     fn process(&mut self, _input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String> {
//!         out.torque_ref[0] = 0.0;
//!         Ok(())
//!     }
//! }
//! // In the plug-in crate: backdrive_core::export_controller!(Hold);
//! ```
//!
//! Every `extern "C"` shim here catches panics: a panic never unwinds into the host, it comes
//! back as [`STATUS_PANIC`] with its message available through `last_error`.

use crate::sample::{ActuatorCommand, SensorSample};
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};

/// Version of the layout of [`PluginVTable`] and the call contract. Bump on any change.
pub const ABI_VERSION: u32 = 1;
/// Name of the symbol every plug-in exports (`extern "C" fn() -> *const PluginVTable`).
pub const ENTRY_SYMBOL: &str = "backdrive_plugin_entry";

/// Call succeeded.
pub const STATUS_OK: i32 = 0;
/// Call failed; the error buffer (or `last_error`) holds the reason.
pub const STATUS_ERROR: i32 = 1;
/// The plug-in panicked; the panic was caught inside it.
pub const STATUS_PANIC: i32 = 2;

/// Number of recent samples a controller gets at a bumpless start.
pub const HISTORY: usize = 4;

/// Signature of the exported entry symbol.
pub type EntryFn = unsafe extern "C" fn() -> *const PluginVTable;

/// Name, size and alignment of one type as the plug-in was compiled against it.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct TypeLayout {
    /// `core::any::type_name`, NUL-padded (truncated at 127 bytes).
    pub name: [u8; 128],
    /// `size_of` in bytes.
    pub size: u64,
    /// `align_of` in bytes.
    pub align: u64,
}

impl TypeLayout {
    /// The layout of `T` in this build.
    pub fn of<T>() -> Self {
        let mut name = [0u8; 128];
        let n = std::any::type_name::<T>().as_bytes();
        let len = n.len().min(127);
        name[..len].copy_from_slice(&n[..len]);
        Self {
            name,
            size: std::mem::size_of::<T>() as u64,
            align: std::mem::align_of::<T>() as u64,
        }
    }

    /// The type name as text.
    pub fn name_str(&self) -> String {
        cstr_field(&self.name)
    }
}

impl std::fmt::Debug for TypeLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} (size {}, align {})",
            self.name_str(),
            self.size,
            self.align
        )
    }
}

/// Layouts of every type that crosses the ABI.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub struct LayoutFingerprint {
    /// [`SensorSample`].
    pub sensor: TypeLayout,
    /// [`ActuatorCommand`].
    pub command: TypeLayout,
    /// [`CreateInfo`].
    pub create_info: TypeLayout,
}

impl LayoutFingerprint {
    /// The fingerprint of this build.
    pub fn current() -> Self {
        Self {
            sensor: TypeLayout::of::<SensorSample>(),
            command: TypeLayout::of::<ActuatorCommand>(),
            create_info: TypeLayout::of::<CreateInfo>(),
        }
    }
}

/// What the host tells a controller when it creates it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CreateInfo {
    /// Control period T [s].
    pub period_s: f64,
    /// Number of joints the bench drives.
    pub joint_count: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// A host-owned buffer the plug-in writes an error message into (UTF-8, not NUL-terminated).
#[repr(C)]
pub struct ErrorBuf {
    /// Start of the buffer.
    pub ptr: *mut u8,
    /// Capacity in bytes.
    pub cap: usize,
    /// Bytes written.
    pub len: usize,
}

impl ErrorBuf {
    /// Copies `msg` into the buffer, truncated to its capacity at a char boundary.
    pub fn write(&mut self, msg: &str) {
        let mut n = msg.len().min(self.cap);
        while n > 0 && !msg.is_char_boundary(n) {
            n -= 1;
        }
        if n > 0 && !self.ptr.is_null() {
            // SAFETY: the host guarantees `ptr` is valid for `cap` bytes, and n <= cap.
            unsafe { std::ptr::copy_nonoverlapping(msg.as_ptr(), self.ptr, n) };
        }
        self.len = n;
    }
}

/// The first two fields of every version of [`PluginVTable`]; the host reads only these
/// before it knows the version matches.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VTableHeader {
    /// The plug-in's [`ABI_VERSION`].
    pub abi_version: u32,
    /// `size_of::<PluginVTable>()` in the plug-in's build.
    pub vtable_size: u32,
}

/// The function table a plug-in exports. Field order is part of the ABI.
#[repr(C)]
pub struct PluginVTable {
    /// Version and size; must come first.
    pub header: VTableHeader,
    /// Layouts the plug-in was built against.
    pub layout: LayoutFingerprint,
    /// Controller name, NUL-padded.
    pub name: [u8; 64],
    /// The plug-in crate's version, NUL-padded.
    pub plugin_version: [u8; 32],
    /// Creates an instance from JSON parameters; writes the object into `out`.
    pub create: unsafe extern "C" fn(
        info: *const CreateInfo,
        params: *const u8,
        params_len: usize,
        out: *mut *mut c_void,
        err: *mut ErrorBuf,
    ) -> i32,
    /// Bumpless start: initialise internal states from the recent samples (oldest first,
    /// `history_len` may be 0) and the last command (may be null).
    pub start: unsafe extern "C" fn(
        obj: *mut c_void,
        history: *const SensorSample,
        history_len: usize,
        last_command: *const ActuatorCommand,
        err: *mut ErrorBuf,
    ) -> i32,
    /// One control step; real-time path, must not allocate on success.
    pub step: unsafe extern "C" fn(
        obj: *mut c_void,
        input: *const SensorSample,
        out: *mut ActuatorCommand,
    ) -> i32,
    /// Parses and validates parameters (JSON) into a plug-in-owned object, without touching
    /// any instance; runs off the real-time thread.
    pub parse_params: unsafe extern "C" fn(
        params: *const u8,
        params_len: usize,
        out: *mut *mut c_void,
        err: *mut ErrorBuf,
    ) -> i32,
    /// Swaps parsed parameters into the instance at a cycle boundary; `params` then holds the
    /// old ones. Real-time path: no allocation.
    pub swap_params: unsafe extern "C" fn(obj: *mut c_void, params: *mut c_void) -> i32,
    /// Frees a parameters object from `parse_params` (off the real-time thread).
    pub free_params: unsafe extern "C" fn(params: *mut c_void),
    /// Clears internal states.
    pub reset: unsafe extern "C" fn(obj: *mut c_void, err: *mut ErrorBuf) -> i32,
    /// Copies the message of the last failed `step` into `err`.
    pub last_error: unsafe extern "C" fn(obj: *mut c_void, err: *mut ErrorBuf),
    /// Frees the instance.
    pub destroy: unsafe extern "C" fn(obj: *mut c_void),
}

/// A controller as a plug-in author writes it. Nothing in [`Controller::process`] may allocate
/// on success: it runs on the real-time thread.
pub trait Controller: Sized + Send + 'static {
    /// Name the plug-in is known by (also its file name `lib<NAME>.so`).
    const NAME: &'static str;
    /// The controller's parameters.
    type Params: Send + 'static;
    /// Parses and validates `params_json` (unknown or missing fields are errors).
    fn parse_params(params_json: &str) -> Result<Self::Params, String>;
    /// Creates the controller from validated parameters.
    fn new(params: Self::Params, info: &CreateInfo) -> Result<Self, String>;
    /// Initialises states from the running bench — the most recent samples, oldest first (up
    /// to [`HISTORY`], empty at the start of a run) and the last command — so that the first
    /// output continues the motion. Runs on the real-time thread at the swap: must not allocate
    /// on success.
    fn start(
        &mut self,
        _history: &[SensorSample],
        _last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        Ok(())
    }
    /// Computes `out` from `input`. `out` arrives as a zero-torque command answering `input`.
    fn process(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String>;
    /// Takes the parameters in `params` and leaves the old ones there, keeping internal
    /// states (a gain change must not reset the filters). Runs at a cycle boundary on the
    /// real-time thread: must not allocate.
    fn swap_params(&mut self, params: &mut Self::Params);
    /// Clears filters and observers.
    fn reset(&mut self) {}
}

/// Parses controller parameters from JSON, refusing unknown and missing fields when `T`
/// says `#[serde(deny_unknown_fields)]`.
pub fn parse_params<T: serde::de::DeserializeOwned>(json: &str) -> Result<T, String> {
    serde_json::from_str(json).map_err(|e| {
        // The JSON is generated by the host, so its line/column mean nothing to the user.
        let msg = e.to_string();
        let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
        format!("invalid parameters: {msg}")
    })
}

/// Checks a parameter is a finite number > 0; the error names it.
pub fn require_positive(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("`{name}` must be a finite number > 0, got {v}"))
    }
}

/// Checks a parameter is a finite number >= 0; the error names it.
pub fn require_non_negative(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(format!("`{name}` must be a finite number >= 0, got {v}"))
    }
}

/// FNV-1a hash of a controller name, used as [`ActuatorCommand::controller_id`].
pub const fn controller_id(name: &str) -> u64 {
    let b = name.as_bytes();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < b.len() {
        h ^= b[i] as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    h
}

/// Reads a NUL-padded byte field as text.
pub fn cstr_field(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

fn fixed<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let len = s.len().min(N - 1);
    out[..len].copy_from_slice(&s.as_bytes()[..len]);
    out
}

struct Instance<C> {
    ctrl: C,
    last_error: String,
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
    match r {
        Ok(Ok(ctrl)) => {
            let b = Box::new(Instance {
                ctrl,
                last_error: String::new(),
            });
            // SAFETY: the host passes a valid out pointer.
            unsafe { *out = Box::into_raw(b).cast() };
            STATUS_OK
        }
        Ok(Err(e)) => {
            // SAFETY: err is the host's buffer.
            unsafe { write_err(err, &e) };
            STATUS_ERROR
        }
        Err(p) => {
            // SAFETY: err is the host's buffer.
            unsafe { write_err(err, &panic_message(&*p)) };
            STATUS_PANIC
        }
    }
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
    input: *const SensorSample,
    out: *mut ActuatorCommand,
) -> i32 {
    // SAFETY: obj came from create_shim::<C> and the host holds it exclusively.
    let inst = unsafe { &mut *obj.cast::<Instance<C>>() };
    let ctrl = &mut inst.ctrl;
    // SAFETY: the host passes valid, non-aliased input and output for the call.
    let (i, o) = unsafe { (&*input, &mut *out) };
    match catch_unwind(AssertUnwindSafe(|| ctrl.process(i, o))) {
        Ok(Ok(())) => STATUS_OK,
        Ok(Err(e)) => {
            inst.last_error = e;
            STATUS_ERROR
        }
        Err(p) => {
            inst.last_error = panic_message(&*p);
            STATUS_PANIC
        }
    }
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
    match r {
        Ok(Ok(p)) => {
            // SAFETY: the host passes a valid out pointer.
            unsafe { *out = Box::into_raw(Box::new(p)).cast() };
            STATUS_OK
        }
        Ok(Err(e)) => {
            // SAFETY: err is the host's buffer.
            unsafe { write_err(err, &e) };
            STATUS_ERROR
        }
        Err(p) => {
            // SAFETY: err is the host's buffer.
            unsafe { write_err(err, &panic_message(&*p)) };
            STATUS_PANIC
        }
    }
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
        Err(_) => STATUS_PANIC,
    }
}

unsafe extern "C" fn free_params_shim<C: Controller>(params: *mut c_void) {
    let _ = catch_unwind(|| {
        // SAFETY: params came from Box::into_raw in parse_params_shim::<C>, freed once.
        drop(unsafe { Box::from_raw(params.cast::<C::Params>()) });
    });
}

unsafe extern "C" fn reset_shim<C: Controller>(obj: *mut c_void, err: *mut ErrorBuf) -> i32 {
    // SAFETY: obj came from create_shim::<C> and the host holds it exclusively.
    let inst = unsafe { &mut *obj.cast::<Instance<C>>() };
    let ctrl = &mut inst.ctrl;
    finish(
        catch_unwind(AssertUnwindSafe(|| {
            ctrl.reset();
            Ok(())
        })),
        err,
    )
}

unsafe extern "C" fn last_error_shim<C: Controller>(obj: *mut c_void, err: *mut ErrorBuf) {
    // SAFETY: obj came from create_shim::<C>; err is the host's buffer.
    let inst = unsafe { &*obj.cast::<Instance<C>>() };
    // SAFETY: err is the host's buffer.
    unsafe { write_err(err, &inst.last_error) };
}

unsafe extern "C" fn destroy_shim<C: Controller>(obj: *mut c_void) {
    let _ = catch_unwind(|| {
        // SAFETY: obj came from Box::into_raw in create_shim::<C> and is destroyed once.
        drop(unsafe { Box::from_raw(obj.cast::<Instance<C>>()) });
    });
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
            unsafe { write_err(err, &panic_message(&*p)) };
            STATUS_PANIC
        }
    }
}

/// Builds the vtable of controller `C`; used by [`export_controller!`](crate::export_controller).
pub fn vtable_for<C: Controller>(plugin_version: &str) -> PluginVTable {
    PluginVTable {
        header: VTableHeader {
            abi_version: ABI_VERSION,
            vtable_size: std::mem::size_of::<PluginVTable>() as u32,
        },
        layout: LayoutFingerprint::current(),
        name: fixed(C::NAME),
        plugin_version: fixed(plugin_version),
        create: create_shim::<C>,
        start: start_shim::<C>,
        step: step_shim::<C>,
        parse_params: parse_params_shim::<C>,
        swap_params: swap_params_shim::<C>,
        free_params: free_params_shim::<C>,
        reset: reset_shim::<C>,
        last_error: last_error_shim::<C>,
        destroy: destroy_shim::<C>,
    }
}

/// Exports a [`Controller`] type as a backdrive plug-in (use once per `cdylib`).
#[macro_export]
macro_rules! export_controller {
    ($ty:ty) => {
        static __BACKDRIVE_VTABLE: ::std::sync::OnceLock<$crate::abi::PluginVTable> =
            ::std::sync::OnceLock::new();

        /// Entry point the backdrive host looks up.
        #[unsafe(no_mangle)]
        pub extern "C" fn backdrive_plugin_entry() -> *const $crate::abi::PluginVTable {
            ::std::panic::catch_unwind(|| {
                __BACKDRIVE_VTABLE
                    .get_or_init(|| $crate::abi::vtable_for::<$ty>(env!("CARGO_PKG_VERSION")))
                    as *const $crate::abi::PluginVTable
            })
            .unwrap_or(::std::ptr::null())
        }
    };
}
