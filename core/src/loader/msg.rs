//! The host-owned message buffer a plug-in writes its error text into.

use crate::abi::ErrorBuf;

/// A 1 KiB buffer allocated once, so calls on the real-time thread need not allocate for a
/// message.
pub(crate) struct MsgBuf {
    data: Box<[u8; 1024]>,
    eb: ErrorBuf,
}

impl MsgBuf {
    pub(crate) fn new() -> Self {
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
    pub(crate) fn eb(&mut self) -> &mut ErrorBuf {
        self.eb = ErrorBuf {
            ptr: self.data.as_mut_ptr(),
            cap: self.data.len(),
            len: 0,
        };
        &mut self.eb
    }

    /// What the plug-in wrote in the last call (allocates).
    pub(crate) fn text(&self) -> String {
        String::from_utf8_lossy(&self.data[..self.eb.len.min(self.data.len())]).into_owned()
    }
}
