//! The C types of the plug-in ABI: the function table, its header and the structs passed
//! through it. Field order is part of the ABI; any change is a new [`ABI_VERSION`] (or, for
//! appended entry points only, a new [`ABI_MINOR`]).

use super::layout::LayoutFingerprint;
use crate::sample::{ActuatorCommand, SensorSample};
use crate::signals::PortTable;
#[cfg(doc)]
use crate::signals::Signal;
use std::ffi::c_void;

/// Major version of [`PluginVTable`] and the call contract; the host refuses any other.
///
/// Version 1 had no step context, no layout hash, no build flags and a `reset` entry point.
pub const ABI_VERSION: u32 = 2;
/// Minor version: raised when entry points are appended to the end of [`PluginVTable`]. The
/// host accepts any minor whose table is at least as large as the one it knows and reads only
/// the part it knows.
///
/// Minor 1 appended [`PluginVTable::ports`] (the plug-in's declared signal ports); a 2.0
/// table ends just before it ([`VTABLE_SIZE_2_0`]) and loads with no ports.
pub const ABI_MINOR: u32 = 1;

/// Size of a version 2.0 table: everything before [`PluginVTable::ports`].
pub const VTABLE_SIZE_2_0: usize = std::mem::offset_of!(PluginVTable, ports);

/// [`VTableHeader::build_flags`] bit: the plug-in was compiled with `panic = "abort"`, so
/// its panics cannot be caught and would take the host down; the host refuses it.
pub const BUILD_PANIC_ABORT: u32 = 1 << 0;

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

impl CreateInfo {
    /// The info for a bench of `joint_count` joints stepped every `period_s` (hosts, tests).
    pub const fn new(period_s: f64, joint_count: u32) -> Self {
        Self {
            period_s,
            joint_count,
            reserved: 0,
        }
    }
}

/// What the host tells a controller with every sample, next to the sample itself.
///
/// The host computes it per controller instance: `interval_s` is the time since the previous
/// sample *this* controller saw, `(skipped + 1) × period_s`. With `skipped == 0` blocks use
/// their precomputed nominal coefficients, so lockstep results do not depend on this context.
///
/// Room to grow compatibly: `size` comes first so fields appended by a later minor version
/// can be detected. The signal slots carry a task's named inputs and outputs in a controller
/// graph (ABI 2.1): arrays of [`Signal`] in the order of the plug-in's declared ports, owned
/// by the host; null and 0 for a controller without ports. Read them through
/// [`crate::signals::SignalIo`] (the SDK's shim builds it).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepContext {
    /// `size_of::<StepContext>()` in the host's build.
    pub size: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Samples the host skipped between the previous sample this controller saw and this one.
    pub skipped: u64,
    /// Nominal control period T [s].
    pub period_s: f64,
    /// Time since the previous sample this controller saw [s]: `(skipped + 1) × period_s`.
    pub interval_s: f64,
    /// Input signal values (`*const Signal`), one per declared input port; null when none.
    pub inputs: *const c_void,
    /// Number of entries behind `inputs`.
    pub input_count: usize,
    /// Output signal values (`*mut Signal`), one per declared output port; null when none.
    pub outputs: *mut c_void,
    /// Number of entries behind `outputs`.
    pub output_count: usize,
}

impl StepContext {
    /// The context of a sample one nominal period after the previous one.
    pub const fn nominal(period_s: f64) -> Self {
        Self::after_skipping(period_s, 0)
    }

    /// The context of a sample that follows `skipped` missed ones.
    pub const fn after_skipping(period_s: f64, skipped: u64) -> Self {
        Self {
            size: std::mem::size_of::<Self>() as u32,
            reserved: 0,
            skipped,
            period_s,
            // (0 + 1) × T is exactly T, so the nominal case carries the period bit for bit.
            interval_s: (skipped + 1) as f64 * period_s,
            inputs: std::ptr::null(),
            input_count: 0,
            outputs: std::ptr::null_mut(),
            output_count: 0,
        }
    }

    /// The context of sample `cycle` for a controller whose previous sample was `prev_cycle`
    /// (`None`: it has seen none). A first, repeated or out-of-order sample counts as nominal.
    pub const fn between(prev_cycle: Option<u64>, cycle: u64, period_s: f64) -> Self {
        let skipped = match prev_cycle {
            Some(p) if cycle > p => cycle - p - 1,
            _ => 0,
        };
        Self::after_skipping(period_s, skipped)
    }

    /// True when this sample is one nominal period after the previous one.
    #[inline]
    pub const fn is_nominal(&self) -> bool {
        self.skipped == 0
    }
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

/// The first two fields of the table in every ABI version (1 included). The host reads only
/// these until it knows the major version matches and the table is large enough.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VersionPrefix {
    /// The plug-in's [`ABI_VERSION`].
    pub abi_version: u32,
    /// `size_of` of the plug-in's whole table.
    pub vtable_size: u32,
}

/// Header of a version-2 table: the [`VersionPrefix`] fields, then the minor version and how
/// the plug-in was built.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VTableHeader {
    /// The plug-in's [`ABI_VERSION`].
    pub abi_version: u32,
    /// `size_of` of the plug-in's whole table (at least `size_of::<PluginVTable>()`).
    pub vtable_size: u32,
    /// The plug-in's [`ABI_MINOR`].
    pub minor: u32,
    /// `BUILD_*` flags, evaluated in the plug-in crate by [`crate::export_controller!`].
    pub build_flags: u32,
}

/// The function table a plug-in exports. Field order is part of the ABI.
///
/// Version 2 has no `reset`: nothing called it, and nothing needs it until a controller is
/// re-activated after its driver came back (the fault handling adds it then, as a minor
/// version appending an entry point).
#[repr(C)]
pub struct PluginVTable {
    /// Version, size and build flags; must come first.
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
        ctx: *const StepContext,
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
    /// Copies the message of the last failed `step` into `err`.
    pub last_error: unsafe extern "C" fn(obj: *mut c_void, err: *mut ErrorBuf),
    /// The instance is retired: release what it holds outside itself. Called once, off the
    /// real-time thread, just before `destroy`.
    pub stop: unsafe extern "C" fn(obj: *mut c_void, err: *mut ErrorBuf) -> i32,
    /// Frees the instance.
    pub destroy: unsafe extern "C" fn(obj: *mut c_void),
    /// ABI 2.1: writes the plug-in's declared signal ports (static arrays) into `out`. The
    /// host reads it only when the table is large enough to hold it.
    pub ports: unsafe extern "C" fn(out: *mut PortTable),
}

/// Reads a NUL-padded byte field as text.
pub fn cstr_field(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

/// `s` as a NUL-padded field of `N` bytes, truncated to `N − 1` bytes.
pub const fn fixed<const N: usize>(s: &str) -> [u8; N] {
    let b = s.as_bytes();
    let mut out = [0u8; N];
    let mut i = 0;
    while i < b.len() && i + 1 < N {
        out[i] = b[i];
        i += 1;
    }
    out
}
