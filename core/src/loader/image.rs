//! The private file a plug-in is mapped from: exactly the bytes that were checked
//! ([`crate::plugin_file::read_checked`]), never the user's file itself, so a build that
//! rewrites the file after the check cannot change what gets mapped.
//!
//! Preferred: an anonymous, sealed `memfd` opened by the loader through `/proc/self/fd/<n>`.
//! Nothing lands on disk and the kernel frees it with the last reference, so even a SIGKILL
//! leaves nothing behind. If memfd is unavailable, an owner-only `tempfile` with an
//! unpredictable name is used and unlinked right after it is mapped.

use std::ffi::CString;
use std::io::Write;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};

/// Where the checked bytes live while the library is mapped.
pub(super) enum Image {
    /// Anonymous memory file; kept open while the library may be mapped (see [`Drop`]).
    Memfd {
        /// The file.
        fd: Option<OwnedFd>,
        /// `/proc/self/fd/<n>`.
        path: PathBuf,
    },
    /// Owner-only temporary file, removed once mapped.
    Temp {
        /// The file, until it is mapped.
        file: Option<tempfile::NamedTempFile>,
        /// Its path.
        path: PathBuf,
    },
}

impl Image {
    /// Writes `data` to a memfd, or else to an owner-only temporary file; `name` is only a
    /// label (shown in `/proc/<pid>/maps`).
    pub(super) fn new(data: &[u8], name: &str) -> std::io::Result<Self> {
        match memfd(data, name) {
            Ok(fd) => {
                let path = PathBuf::from(format!("/proc/self/fd/{}", fd.as_raw_fd()));
                Ok(Image::Memfd { fd: Some(fd), path })
            }
            Err(_) => {
                let mut f = tempfile::Builder::new()
                    .prefix("backdrive-plugin-")
                    .suffix(".so")
                    .tempfile()?;
                f.write_all(data)?;
                f.flush()?;
                let path = f.path().to_path_buf();
                Ok(Image::Temp {
                    file: Some(f),
                    path,
                })
            }
        }
    }

    /// The path to hand to the dynamic loader.
    pub(super) fn path(&self) -> &Path {
        match self {
            Image::Memfd { path, .. } | Image::Temp { path, .. } => path,
        }
    }

    /// Called once the library is mapped: a temporary file can go now (the mapping stays
    /// valid after unlink); a memfd must stay open (see [`Drop`]).
    pub(super) fn mapped(&mut self) {
        if let Image::Temp { file, .. } = self
            && let Some(f) = file.take()
        {
            let _ = f.close();
        }
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        // Runs after the library handle was closed. The dynamic loader finds an already
        // loaded library by its path string; if this one is still resident (a plug-in that
        // used thread-locals with destructors is never unloaded), closing the fd would let a
        // later plug-in get the same `/proc/self/fd/<n>` path and silently receive the old
        // code. So the fd is given up (kept open) exactly in that case.
        let Image::Memfd { fd, path } = self else {
            return;
        };
        let Ok(c) = CString::new(path.as_os_str().as_encoded_bytes()) else {
            return;
        };
        // SAFETY: RTLD_NOLOAD never loads or initialises anything; it only returns a new
        // reference to an already resident library (closed again right away).
        let h = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOLOAD | libc::RTLD_LAZY) };
        if !h.is_null() {
            // SAFETY: `h` is the reference just taken above.
            unsafe { libc::dlclose(h) };
            std::mem::forget(fd.take());
        }
    }
}

/// A sealed memfd holding `data`.
fn memfd(data: &[u8], name: &str) -> std::io::Result<OwnedFd> {
    let label = CString::new(format!("backdrive-plugin:{name}").replace('\0', "?"))
        .unwrap_or_else(|_| c"backdrive-plugin".to_owned());
    // SAFETY: memfd_create takes a NUL-terminated label and flags; it returns a new fd or -1.
    let raw =
        unsafe { libc::memfd_create(label.as_ptr(), libc::MFD_CLOEXEC | libc::MFD_ALLOW_SEALING) };
    if raw < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: `raw` is a fresh fd owned by nobody else.
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    let mut file = std::fs::File::from(fd);
    file.write_all(data)?;
    let fd = OwnedFd::from(file);
    // Sealed: nothing, not even this process, can change the checked bytes any more.
    let seals = libc::F_SEAL_SHRINK | libc::F_SEAL_GROW | libc::F_SEAL_WRITE | libc::F_SEAL_SEAL;
    // SAFETY: fcntl on our own fd with an integer argument.
    if unsafe { libc::fcntl(fd.as_raw_fd(), libc::F_ADD_SEALS, seals) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(fd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memfd_holds_the_bytes_and_is_sealed() {
        let img = Image::new(b"checked bytes", "libx.so").unwrap();
        let Image::Memfd { path, .. } = &img else {
            panic!("memfd expected on Linux");
        };
        assert_eq!(std::fs::read(path).unwrap(), b"checked bytes");
        let w = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|mut f| f.write_all(b"changed"));
        assert!(w.is_err(), "a sealed memfd must refuse writes");
    }
}
