//! Host side of the plug-in ABI ([`backdrive_sdk::abi`]): finds, loads and checks controller
//! plug-ins, and calls them.
//!
//! ```no_run
//! use backdrive_core::abi::CreateInfo;
//! use backdrive_core::loader::Plugin;
//! use backdrive_core::sample::{ActuatorCommand, SensorSample};
//!
//! let plugin = Plugin::load("target/release/libpd_torsional.so".as_ref())?;
//! let info = CreateInfo { period_s: 1e-4, joint_count: 1, reserved: 0 };
//! let params = r#"{"k_p": 31.2, "k_d": 0.243, "derivative_cutoff_hz": 1000.0}"#;
//! let mut ctrl = plugin.create(&info, params)?;
//! let s = SensorSample::default();
//! let mut c = ActuatorCommand::answering(&s);
//! ctrl.start(&[], None)?;
//! ctrl.step(&s, &mut c).ok();
//! # Ok::<(), backdrive_core::loader::PluginError>(())
//! ```
//!
//! [`Plugin::load`] first reads the file once and checks it is a complete ELF shared object of
//! this machine that is not being written ([`crate::plugin_file`]); it then maps a sealed,
//! anonymous memfd holding exactly the checked bytes (`image`), so a truncated or foreign file
//! is an error instead of a SIGBUS, every load is a fresh library, and nothing is written to
//! disk. It checks, before any call into the plug-in other than its entry symbol (and the
//! library's ELF initialisers, which `dlopen` runs: plug-ins are trusted code): the
//! ABI major version, that the table is at least as large as the host's (a newer minor may
//! append entry points), that it was not built with `panic = "abort"`, and the layout (name,
//! size, alignment, per-field offset hash) of every type that crosses the boundary.
//!
//! The library stays mapped while any [`Plugin`] handle or [`ControllerInstance`] made from it
//! lives: each instance holds an `Arc` to its plug-in.

mod error;
mod image;
mod instance;
mod msg;
#[cfg(test)]
mod table_tests;

pub use error::PluginError;
pub use instance::{ControllerInstance, StepFault};

use crate::abi::{
    ABI_VERSION, BUILD_PANIC_ABORT, CreateInfo, ENTRY_SYMBOL, EntryFn, LayoutFingerprint,
    PluginVTable, STATUS_OK, VTABLE_SIZE_2_0, VTableHeader, VersionPrefix, controller_id,
    cstr_field,
};
use backdrive_sdk::signals::{Port, PortTable};
use image::Image;
use msg::MsgBuf;
use std::ffi::c_void;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// File name of plug-in `name` on this platform (`libname.so` on Linux).
pub fn plugin_file_name(name: &str) -> String {
    format!(
        "{}{}{}",
        std::env::consts::DLL_PREFIX,
        name,
        std::env::consts::DLL_SUFFIX
    )
}

/// Resolves a plug-in given by name (searched in `dirs`) or by path (contains a `/`).
pub fn resolve(name: &str, dirs: &[PathBuf]) -> Result<PathBuf, PluginError> {
    if name.contains('/') {
        return Ok(PathBuf::from(name));
    }
    let file = plugin_file_name(name);
    for d in dirs {
        let p = d.join(&file);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(PluginError::NotFound {
        name: name.to_string(),
        file,
        searched: dirs.to_vec(),
    })
}

/// A loaded, checked plug-in library.
pub struct Plugin {
    // A copy, not a reference into the library: a 2.0 table ends before `ports`, and a
    // reference to it as a whole `PluginVTable` would reach past its end.
    vtable: PluginVTable,
    name: String,
    version: String,
    minor: u32,
    ports: PluginPorts,
    path: PathBuf,
    // Dropped after the fields above: the vtable's entry points are its code.
    _lib: libloading::Library,
    // Dropped after the library: it is what the library was mapped from.
    _image: Image,
}

// SAFETY: the vtable is a copy of the library's immutable table (plain data and
// thread-agnostic entry points); the Library handle itself is Send + Sync.
unsafe impl Send for Plugin {}
// SAFETY: as above, nothing in Plugin is mutated after load.
unsafe impl Sync for Plugin {}

impl std::fmt::Debug for Plugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Plugin({} {} from {})",
            self.name,
            self.version,
            self.path.display()
        )
    }
}

impl Plugin {
    /// Loads `path` and checks it (see the module doc) before any call but the entry symbol.
    ///
    /// The file is read once and checked ([`crate::plugin_file::read_checked`]: a complete
    /// ELF shared object of this machine, not being written); what is mapped is a private,
    /// sealed copy of exactly those bytes, so every load is a fresh library and a truncated
    /// or foreign file is refused instead of killing the process with SIGBUS.
    pub fn load(path: &Path) -> Result<Arc<Plugin>, PluginError> {
        let data = crate::plugin_file::read_checked(path)?;
        let label = path
            .file_name()
            .map_or("plugin.so".into(), |f| f.to_string_lossy().into_owned());
        let mut image = Image::new(&data, &label).map_err(|reason| PluginError::Copy {
            path: path.to_path_buf(),
            reason,
        })?;
        drop(data);
        // SAFETY: loading a library runs its initialisers; plug-ins are trusted code chosen by
        // the user's config, and the image is a complete ELF file (checked above), so no
        // segment is mapped past its end. Nothing else from it is used before the checks below.
        let lib = unsafe { libloading::Library::new(image.path()) }.map_err(|reason| {
            PluginError::Open {
                path: path.to_path_buf(),
                reason,
            }
        })?;
        image.mapped();
        // SAFETY: the symbol's type is fixed by the ABI contract (EntryFn).
        let entry: libloading::Symbol<EntryFn> = unsafe { lib.get(ENTRY_SYMBOL.as_bytes()) }
            .map_err(|reason| PluginError::NoEntry {
                path: path.to_path_buf(),
                symbol: ENTRY_SYMBOL,
                reason,
            })?;
        // SAFETY: the entry takes no arguments and cannot unwind (it returns a static).
        let table = unsafe { entry() };
        if table.is_null() {
            return Err(PluginError::NullTable {
                path: path.to_path_buf(),
            });
        }
        // SAFETY: non-null, and every ABI version's table starts with these two fields.
        let prefix = unsafe { std::ptr::read(table.cast::<VersionPrefix>()) };
        check_table(path, prefix)?;
        // SAFETY: both lie inside the checked 2.0 prefix of the table, and are plain integers.
        let (header, layout) = unsafe {
            (
                std::ptr::read_unaligned(std::ptr::addr_of!((*table).header)),
                std::ptr::read_unaligned(std::ptr::addr_of!((*table).layout)),
            )
        };
        check_build(path, &header, &layout)?;
        // SAFETY: non-null, `vtable_size` bytes (checked to be at least 2.0's) of the layout
        // just checked.
        let vt = unsafe { copy_table(table, prefix.vtable_size as usize) };
        let ports = if prefix.vtable_size as usize >= std::mem::size_of::<PluginVTable>() {
            // SAFETY: the table holds the 2.1 `ports` entry point (size checked).
            unsafe { read_ports(&vt) }
        } else {
            PluginPorts::default()
        };
        Ok(Arc::new(Plugin {
            name: cstr_field(&vt.name),
            version: cstr_field(&vt.plugin_version),
            minor: vt.header.minor,
            vtable: vt,
            ports,
            path: path.to_path_buf(),
            _lib: lib,
            _image: image,
        }))
    }

    /// The minor ABI version the plug-in was built for (may be newer than the host's).
    pub fn abi_minor(&self) -> u32 {
        self.minor
    }

    /// The signal ports it declares (none for a plug-in of ABI 2.0).
    pub fn ports(&self) -> &PluginPorts {
        &self.ports
    }

    /// The controller's name as the plug-in reports it.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The plug-in crate's version.
    pub fn version(&self) -> &str {
        &self.version
    }

    /// The file it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn vt(&self) -> &PluginVTable {
        // Its entry points stay valid while the library is mapped, i.e. while self lives.
        &self.vtable
    }

    /// Creates a controller instance from JSON parameters.
    pub fn create(
        self: &Arc<Self>,
        info: &CreateInfo,
        params_json: &str,
    ) -> Result<ControllerInstance, PluginError> {
        let mut buf = MsgBuf::new();
        let mut obj: *mut c_void = std::ptr::null_mut();
        // SAFETY: all pointers are valid for the call; the plug-in catches its panics.
        let st = unsafe {
            (self.vt().create)(
                info,
                params_json.as_ptr(),
                params_json.len(),
                &mut obj,
                buf.eb(),
            )
        };
        if st != STATUS_OK || obj.is_null() {
            return Err(PluginError::Create {
                plugin: self.name.clone(),
                message: buf.text(),
            });
        }
        Ok(ControllerInstance {
            obj,
            id: controller_id(&self.name),
            period_s: info.period_s,
            last_cycle: None,
            every: 1,
            msg: MsgBuf::new(),
            plugin: Arc::clone(self),
        })
    }
}

/// Major version and size: only the prefix is read until both are known to be good.
fn check_table(path: &Path, prefix: VersionPrefix) -> Result<(), PluginError> {
    if prefix.abi_version != ABI_VERSION {
        return Err(PluginError::AbiVersion {
            path: path.to_path_buf(),
            found: prefix.abi_version,
            expected: ABI_VERSION,
        });
    }
    // A 2.0 table (without `ports`) is the smallest this host accepts.
    let expected = VTABLE_SIZE_2_0 as u32;
    if prefix.vtable_size < expected {
        return Err(PluginError::TableSize {
            path: path.to_path_buf(),
            found: prefix.vtable_size,
            expected,
        });
    }
    Ok(())
}

/// Copies the plug-in's table of `size` bytes (at least [`VTABLE_SIZE_2_0`]) into host memory.
/// A table that ends before `ports` (ABI 2.0) gets [`no_ports`] there; what a newer minor
/// appends past the host's table is not read.
///
/// # Safety
/// `table` points to at least `size` readable bytes, `size >= VTABLE_SIZE_2_0`, and the bytes
/// are a `PluginVTable` of this ABI major and layout (header and layouts checked).
unsafe fn copy_table(table: *const PluginVTable, size: usize) -> PluginVTable {
    const FULL: usize = std::mem::size_of::<PluginVTable>();
    // `ports` is the only field 2.1 added, and the last: a 2.0 table lacks exactly it.
    const _: () = assert!(VTABLE_SIZE_2_0 + std::mem::size_of::<usize>() == FULL);
    let n = if size >= FULL { FULL } else { VTABLE_SIZE_2_0 };
    let mut t = std::mem::MaybeUninit::<PluginVTable>::uninit();
    // SAFETY: `n <= size` bytes are readable at `table` (caller); the destination holds FULL
    // >= n bytes; a byte copy needs no alignment of the source.
    unsafe { std::ptr::copy_nonoverlapping(table.cast::<u8>(), t.as_mut_ptr().cast::<u8>(), n) };
    if n < FULL {
        // SAFETY: the field is inside `t`; written through a raw pointer, never read before.
        unsafe { std::ptr::addr_of_mut!((*t.as_mut_ptr()).ports).write(no_ports) };
    }
    // SAFETY: every field is initialised: the first `n` bytes from the plug-in's table of the
    // same layout (caller), `ports` above.
    unsafe { t.assume_init() }
}

/// The `ports` entry point of a 2.0 table: no ports (never called: `load` reads ports only
/// from a table that has them).
unsafe extern "C" fn no_ports(out: *mut PortTable) {
    if !out.is_null() {
        // SAFETY: the caller passes a writable PortTable.
        unsafe { out.write(PortTable::EMPTY) };
    }
}

/// The signal ports a plug-in declares, copied out of its static arrays at load.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PluginPorts {
    /// Inputs, in the order of the step context's `inputs`.
    pub inputs: Vec<Port>,
    /// Outputs, in the order of the step context's `outputs`.
    pub outputs: Vec<Port>,
}

/// Calls the table's `ports` entry point and copies what it reports.
///
/// # Safety
/// `vt` is a checked table at least as large as the host's [`PluginVTable`].
unsafe fn read_ports(vt: &PluginVTable) -> PluginPorts {
    let mut t = PortTable::EMPTY;
    // SAFETY: the entry point exists (caller); it writes a PortTable and catches its panics.
    unsafe { (vt.ports)(&mut t) };
    let copy = |p: *const Port, n: usize| -> Vec<Port> {
        if p.is_null() || n == 0 || n > 64 {
            return Vec::new();
        }
        // SAFETY: the plug-in reports static arrays of `n` ports.
        unsafe { std::slice::from_raw_parts(p, n) }.to_vec()
    };
    if (t.size as usize) < std::mem::size_of::<PortTable>() {
        // An older plug-in's smaller table: its counts and pointers may not be what we read.
        return PluginPorts::default();
    }
    PluginPorts {
        inputs: copy(t.inputs, t.input_count),
        outputs: copy(t.outputs, t.output_count),
    }
}

/// How the plug-in was built: its panic strategy and the layout of every shared type.
fn check_build(
    path: &Path,
    header: &VTableHeader,
    layout: &LayoutFingerprint,
) -> Result<(), PluginError> {
    if header.build_flags & BUILD_PANIC_ABORT != 0 {
        return Err(PluginError::PanicAbort {
            path: path.to_path_buf(),
        });
    }
    for (which, p, h) in layout.pairs(&LayoutFingerprint::CURRENT) {
        if p != h {
            return Err(PluginError::Layout {
                path: path.to_path_buf(),
                which,
                plugin: format!("{p:?}"),
                host: format!("{h:?}"),
            });
        }
    }
    Ok(())
}

/// Parameters parsed and validated by a plug-in, ready to be swapped into one of its instances.
pub struct PreparedParams {
    ptr: *mut c_void,
    plugin: Arc<Plugin>,
}

// SAFETY: Controller::Params is required Send; the host moves but never shares it.
unsafe impl Send for PreparedParams {}

impl Drop for PreparedParams {
    fn drop(&mut self) {
        // SAFETY: ptr came from this plug-in's parse_params and is freed once; the library is
        // mapped while self.plugin lives.
        unsafe { (self.plugin.vt().free_params)(self.ptr) };
    }
}

impl Plugin {
    /// Parses and validates parameters (JSON) without touching any instance.
    pub fn parse_params(
        self: &Arc<Self>,
        params_json: &str,
    ) -> Result<PreparedParams, PluginError> {
        let mut buf = MsgBuf::new();
        let mut ptr: *mut c_void = std::ptr::null_mut();
        // SAFETY: valid buffers for the call; the plug-in catches its panics.
        let st = unsafe {
            (self.vt().parse_params)(params_json.as_ptr(), params_json.len(), &mut ptr, buf.eb())
        };
        if st != STATUS_OK || ptr.is_null() {
            return Err(PluginError::Create {
                plugin: self.name.clone(),
                message: buf.text(),
            });
        }
        Ok(PreparedParams {
            ptr,
            plugin: Arc::clone(self),
        })
    }
}
