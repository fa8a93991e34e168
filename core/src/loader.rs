//! Host side of the plug-in ABI: finds, loads and checks controller plug-ins.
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
//! The library stays mapped while any [`Plugin`] handle or [`ControllerInstance`] made from it
//! lives: each instance holds an `Arc` to its plug-in.

use crate::abi::{
    ABI_VERSION, CreateInfo, ENTRY_SYMBOL, EntryFn, ErrorBuf, LayoutFingerprint, PluginVTable,
    STATUS_OK, STATUS_PANIC, VTableHeader, controller_id, cstr_field,
};
use crate::sample::{ActuatorCommand, SensorSample};
use std::ffi::c_void;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Everything that can go wrong finding, loading, checking or calling a plug-in.
#[derive(Debug, thiserror::Error)]
pub enum PluginError {
    /// No file for the plug-in name in any directory.
    #[error("plug-in '{name}' not found: looked for {file} in {searched:?}")]
    NotFound {
        /// Requested name.
        name: String,
        /// File name looked for.
        file: String,
        /// Directories searched.
        searched: Vec<PathBuf>,
    },
    /// dlopen failed (missing file, not a shared library, ...).
    #[error("cannot load plug-in file {path}: {reason}")]
    Open {
        /// File.
        path: PathBuf,
        /// Loader error.
        reason: libloading::Error,
    },
    /// The library has no entry symbol: it is not a backdrive plug-in.
    #[error("{path} is not a backdrive plug-in: it exports no symbol '{symbol}' ({reason})")]
    NoEntry {
        /// File.
        path: PathBuf,
        /// Symbol looked for.
        symbol: &'static str,
        /// Loader error.
        reason: libloading::Error,
    },
    /// The entry returned null (it panicked while building its table).
    #[error("plug-in {path}: entry '{ENTRY_SYMBOL}' returned no function table")]
    NullTable {
        /// File.
        path: PathBuf,
    },
    /// ABI version mismatch.
    #[error(
        "plug-in {path} was built for ABI version {found}, this host speaks ABI version {expected}; rebuild the plug-in against this backdrive-core"
    )]
    AbiVersion {
        /// File.
        path: PathBuf,
        /// The plug-in's version.
        found: u32,
        /// The host's version.
        expected: u32,
    },
    /// Same version but a different table size.
    #[error(
        "plug-in {path}: function table is {found} bytes, host expects {expected} for ABI version {ABI_VERSION}"
    )]
    TableSize {
        /// File.
        path: PathBuf,
        /// Plug-in's size.
        found: u32,
        /// Host's size.
        expected: u32,
    },
    /// A sample type differs between plug-in and host.
    #[error("plug-in {path}: layout of {which} differs: plug-in has {plugin}, host has {host}")]
    Layout {
        /// File.
        path: PathBuf,
        /// Which type.
        which: &'static str,
        /// Plug-in's layout.
        plugin: String,
        /// Host's layout.
        host: String,
    },
    /// The plug-in refused to create an instance (invalid parameters etc.).
    #[error("controller '{plugin}' refused its parameters: {message}")]
    Create {
        /// Plug-in name.
        plugin: String,
        /// The plug-in's reason.
        message: String,
    },
    /// A later call (start, reset) failed.
    #[error("controller '{plugin}': {op} failed: {message}")]
    Call {
        /// Plug-in name.
        plugin: String,
        /// Operation.
        op: &'static str,
        /// The plug-in's reason.
        message: String,
    },
}

impl PluginError {
    /// The same error naming `path` instead of the file it was read from (e.g. a private copy).
    pub fn at(self, path: &Path) -> Self {
        let p = path.to_path_buf();
        match self {
            PluginError::Open { reason, .. } => PluginError::Open { path: p, reason },
            PluginError::NoEntry { symbol, reason, .. } => PluginError::NoEntry {
                path: p,
                symbol,
                reason,
            },
            PluginError::NullTable { .. } => PluginError::NullTable { path: p },
            PluginError::AbiVersion {
                found, expected, ..
            } => PluginError::AbiVersion {
                path: p,
                found,
                expected,
            },
            PluginError::TableSize {
                found, expected, ..
            } => PluginError::TableSize {
                path: p,
                found,
                expected,
            },
            PluginError::Layout {
                which,
                plugin,
                host,
                ..
            } => PluginError::Layout {
                path: p,
                which,
                plugin,
                host,
            },
            other => other,
        }
    }
}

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
    vtable: *const PluginVTable,
    name: String,
    version: String,
    path: PathBuf,
    // Dropped last: the vtable points into it.
    _lib: libloading::Library,
}

// SAFETY: the vtable is immutable static data of the library and its functions are
// thread-agnostic entry points; the Library handle itself is Send + Sync.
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
    /// Loads `path` and checks ABI version, table size and sample layouts before any call.
    pub fn load(path: &Path) -> Result<Arc<Plugin>, PluginError> {
        // SAFETY: loading a library runs its initialisers; plug-ins are trusted code chosen by
        // the user's config. Nothing else from it is used before the checks below.
        let lib =
            unsafe { libloading::Library::new(path) }.map_err(|reason| PluginError::Open {
                path: path.to_path_buf(),
                reason,
            })?;
        // SAFETY: the symbol's type is fixed by the ABI contract (EntryFn).
        let entry: libloading::Symbol<EntryFn> = unsafe { lib.get(ENTRY_SYMBOL.as_bytes()) }
            .map_err(|reason| PluginError::NoEntry {
                path: path.to_path_buf(),
                symbol: ENTRY_SYMBOL,
                reason,
            })?;
        // SAFETY: the entry takes no arguments and catches its own panics.
        let table = unsafe { entry() };
        if table.is_null() {
            return Err(PluginError::NullTable {
                path: path.to_path_buf(),
            });
        }
        // SAFETY: every ABI version starts with a VTableHeader; we read only that until the
        // version is known to match.
        let header: VTableHeader = unsafe { std::ptr::read(table.cast::<VTableHeader>()) };
        if header.abi_version != ABI_VERSION {
            return Err(PluginError::AbiVersion {
                path: path.to_path_buf(),
                found: header.abi_version,
                expected: ABI_VERSION,
            });
        }
        let expected = std::mem::size_of::<PluginVTable>() as u32;
        if header.vtable_size != expected {
            return Err(PluginError::TableSize {
                path: path.to_path_buf(),
                found: header.vtable_size,
                expected,
            });
        }
        // SAFETY: version and size match, so the table has our layout.
        let vt = unsafe { &*table };
        let host = LayoutFingerprint::current();
        for (which, p, h) in [
            ("SensorSample", vt.layout.sensor, host.sensor),
            ("ActuatorCommand", vt.layout.command, host.command),
            ("CreateInfo", vt.layout.create_info, host.create_info),
        ] {
            if p != h {
                return Err(PluginError::Layout {
                    path: path.to_path_buf(),
                    which,
                    plugin: format!("{p:?}"),
                    host: format!("{h:?}"),
                });
            }
        }
        let name = cstr_field(&vt.name);
        let version = cstr_field(&vt.plugin_version);
        Ok(Arc::new(Plugin {
            vtable: table,
            name,
            version,
            path: path.to_path_buf(),
            _lib: lib,
        }))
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
        // SAFETY: checked in load; valid while the library is mapped, i.e. while self lives.
        unsafe { &*self.vtable }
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
            msg: MsgBuf::new(),
            plugin: Arc::clone(self),
        })
    }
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

/// Host-owned message buffer handed to the plug-in.
struct MsgBuf {
    data: Box<[u8; 1024]>,
    eb: ErrorBuf,
}

impl MsgBuf {
    fn new() -> Self {
        Self {
            data: Box::new([0u8; 1024]),
            eb: ErrorBuf {
                ptr: std::ptr::null_mut(),
                cap: 0,
                len: 0,
            },
        }
    }

    /// The buffer descriptor for one call, its pointer taken fresh from `data` (a pointer kept
    /// across moves of the box would not be a valid borrow).
    fn eb(&mut self) -> &mut ErrorBuf {
        self.eb = ErrorBuf {
            ptr: self.data.as_mut_ptr(),
            cap: self.data.len(),
            len: 0,
        };
        &mut self.eb
    }

    fn text(&self) -> String {
        String::from_utf8_lossy(&self.data[..self.eb.len.min(self.data.len())]).into_owned()
    }
}

/// How a step failed. Carries no text so the real-time path need not allocate; fetch the
/// message with [`ControllerInstance::last_error`] off that path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepFault {
    /// The controller returned an error.
    Error,
    /// The controller panicked (caught inside the plug-in).
    Panic,
}

/// One live controller object inside a plug-in.
pub struct ControllerInstance {
    obj: *mut c_void,
    id: u64,
    // Preallocated so calls on the real-time thread need not allocate for a message.
    msg: MsgBuf,
    // Declared after obj and dropped after Drop::drop destroyed it: keeps the library mapped.
    plugin: Arc<Plugin>,
}

// SAFETY: Controller requires Send, so the object may move between threads; the host never
// shares it (all calls take &mut self).
unsafe impl Send for ControllerInstance {}

impl ControllerInstance {
    /// One control step. Real-time safe: no allocation, no locks, one indirect call.
    #[inline]
    pub fn step(
        &mut self,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), StepFault> {
        // SAFETY: obj is live and exclusively ours; input/out are valid for the call.
        let st = unsafe { (self.plugin.vt().step)(self.obj, input, out) };
        out.controller_id = self.id;
        match st {
            STATUS_OK => Ok(()),
            STATUS_PANIC => Err(StepFault::Panic),
            _ => Err(StepFault::Error),
        }
    }

    /// Bumpless start on the real-time thread: no allocation; on failure the message is kept
    /// for [`Self::start_error`].
    #[inline]
    pub fn start_rt(
        &mut self,
        history: &[SensorSample],
        last_command: &ActuatorCommand,
    ) -> Result<(), StepFault> {
        let eb: *mut ErrorBuf = self.msg.eb();
        // SAFETY: obj is live; pointers valid for the call; eb points into our preallocated
        // message buffer, fresh for this call.
        let st = unsafe {
            (self.plugin.vt().start)(self.obj, history.as_ptr(), history.len(), last_command, eb)
        };
        match st {
            STATUS_OK => Ok(()),
            STATUS_PANIC => Err(StepFault::Panic),
            _ => Err(StepFault::Error),
        }
    }

    /// Message of the last failed [`Self::start_rt`] (allocates: call off the real-time path).
    pub fn start_error(&self) -> String {
        self.msg.text()
    }

    /// Bumpless start from the recent samples (oldest first) and the last command.
    pub fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
    ) -> Result<(), PluginError> {
        let mut buf = MsgBuf::new();
        let c = last_command.map_or(std::ptr::null(), |c| c as *const _);
        // SAFETY: obj is live; pointers valid or null for the call.
        let st = unsafe {
            (self.plugin.vt().start)(self.obj, history.as_ptr(), history.len(), c, buf.eb())
        };
        self.check(st, "start", &buf)
    }

    /// Swaps prepared parameters in at a cycle boundary; `params` then holds the old ones
    /// (drop it off the real-time thread). Real-time safe: no allocation.
    #[inline]
    pub fn swap_params(&mut self, params: &mut PreparedParams) -> Result<(), StepFault> {
        if !Arc::ptr_eq(&params.plugin, &self.plugin) {
            return Err(StepFault::Error);
        }
        // SAFETY: obj is live; params came from this plug-in's parse_params.
        match unsafe { (self.plugin.vt().swap_params)(self.obj, params.ptr) } {
            STATUS_OK => Ok(()),
            _ => Err(StepFault::Panic),
        }
    }

    /// Clears the controller's states.
    pub fn reset(&mut self) -> Result<(), PluginError> {
        let mut buf = MsgBuf::new();
        // SAFETY: obj is live.
        let st = unsafe { (self.plugin.vt().reset)(self.obj, buf.eb()) };
        self.check(st, "reset", &buf)
    }

    /// Message of the last failed step (allocates: call off the real-time path).
    pub fn last_error(&self) -> String {
        let mut buf = MsgBuf::new();
        // SAFETY: obj is live; buf is valid.
        unsafe { (self.plugin.vt().last_error)(self.obj, buf.eb()) };
        buf.text()
    }

    /// The plug-in this instance came from.
    pub fn plugin(&self) -> &Arc<Plugin> {
        &self.plugin
    }

    /// Controller id written into every command.
    pub fn id(&self) -> u64 {
        self.id
    }

    fn check(&self, st: i32, op: &'static str, buf: &MsgBuf) -> Result<(), PluginError> {
        if st == STATUS_OK {
            Ok(())
        } else {
            Err(PluginError::Call {
                plugin: self.plugin.name.clone(),
                op,
                message: buf.text(),
            })
        }
    }
}

impl Drop for ControllerInstance {
    fn drop(&mut self) {
        // SAFETY: obj is live and destroyed exactly once; the library is still mapped
        // because self.plugin is dropped after this.
        unsafe { (self.plugin.vt().destroy)(self.obj) };
    }
}
