//! Errors of finding, loading, checking and calling plug-ins.

use crate::abi::{ABI_VERSION, ENTRY_SYMBOL};
use std::path::PathBuf;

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
    /// The file is unreadable, incomplete, foreign or still being written (checked before
    /// anything is mapped).
    #[error(transparent)]
    File(#[from] crate::plugin_file::PluginFileError),
    /// The private copy to map could not be made.
    #[error("cannot make a private copy of plug-in file {path} to load: {reason}")]
    Copy {
        /// File.
        path: PathBuf,
        /// OS error.
        reason: std::io::Error,
    },
    /// dlopen failed (missing file, not a shared library, ...).
    #[error("cannot load plug-in file {path}: {}", with_sources(reason))]
    Open {
        /// File.
        path: PathBuf,
        /// Loader error.
        reason: libloading::Error,
    },
    /// The library has no entry symbol: it is not a backdrive plug-in.
    #[error(
        "{path} is not a backdrive plug-in: it exports no symbol '{symbol}' ({})",
        with_sources(reason)
    )]
    NoEntry {
        /// File.
        path: PathBuf,
        /// Symbol looked for.
        symbol: &'static str,
        /// Loader error.
        reason: libloading::Error,
    },
    /// The entry returned null.
    #[error("plug-in {path}: entry '{ENTRY_SYMBOL}' returned no function table")]
    NullTable {
        /// File.
        path: PathBuf,
    },
    /// ABI major version mismatch.
    #[error(
        "plug-in {path} was built for ABI version {found}, this host speaks ABI version {expected}; rebuild the plug-in against this backdrive-sdk"
    )]
    AbiVersion {
        /// File.
        path: PathBuf,
        /// The plug-in's version.
        found: u32,
        /// The host's version.
        expected: u32,
    },
    /// Same major version but a table smaller than the host's.
    #[error(
        "plug-in {path}: function table is {found} bytes, host needs at least {expected} for ABI version {ABI_VERSION}"
    )]
    TableSize {
        /// File.
        path: PathBuf,
        /// Plug-in's size.
        found: u32,
        /// Host's size.
        expected: u32,
    },
    /// The plug-in was built with `panic = "abort"`: a panic in it would kill the host.
    #[error(
        "plug-in {path} was built with panic = \"abort\", so its panics cannot be caught; rebuild it with panic = \"unwind\""
    )]
    PanicAbort {
        /// File.
        path: PathBuf,
    },
    /// A type crossing the ABI differs between plug-in and host.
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
    /// A later call (start, ...) failed.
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

/// `e` and its sources, e.g. libloading's "dlopen failed" with the loader's own reason.
fn with_sources(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cur = e.source();
    while let Some(s) = cur {
        text.push_str(": ");
        text.push_str(&s.to_string());
        cur = s.source();
    }
    text
}
