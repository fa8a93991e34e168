//! Counting allocations made on the real-time thread, to check the "no allocation" rule.
//!
//! A process that wants the check installs [`CountingAlloc`] as its global allocator (the
//! scheduler binary does). The scheduler marks its loop thread with [`enter`] after the
//! handshake and [`leave`] at the end; every allocation made while marked is counted. Plug-ins
//! have their own allocator (their own copy of std), so this counts the host side only.
//!
//! Measured: the loop's own code allocates nothing; iceoryx2 0.10 allocates one small `Rc` in
//! every `loan` (`ChunkMutSharedState::new`), i.e. one per published sample, and a few more
//! when a peer connects or disconnects. The scheduler publishes two samples per cycle (command,
//! loop statistics), so a run reports 2 × (cycles − 1) plus at most a handful — the end-to-end
//! tests hold it to that, so any allocation added to the loop shows up.
//!
//! ```
//! use backdrive_core::rtcheck;
//! rtcheck::enter();
//! let n = rtcheck::leave();
//! assert_eq!(rtcheck::count(), None); // no CountingAlloc installed in doctests
//! # let _ = n;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

thread_local! {
    // const-initialised, no destructor: safe to touch from inside the allocator.
    static ON_RT: Cell<bool> = const { Cell::new(false) };
}

static INSTALLED: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting allocations made by a thread marked with [`enter`].
pub struct CountingAlloc;

// SAFETY: forwards every call unchanged to the system allocator; the bookkeeping touches only
// atomics and a const thread-local, neither of which allocates.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[inline]
fn note() {
    if ON_RT.try_with(Cell::get).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

/// Declares that [`CountingAlloc`] is this process's global allocator.
pub fn installed() {
    INSTALLED.store(true, Ordering::Relaxed);
}

/// Marks the calling thread as the real-time thread.
pub fn enter() {
    ON_RT.with(|f| f.set(true));
}

/// Unmarks it; returns the allocations counted so far.
pub fn leave() -> u64 {
    ON_RT.with(|f| f.set(false));
    ALLOCS.load(Ordering::Relaxed)
}

/// Allocations counted on the real-time thread, if the counting allocator is installed.
pub fn count() -> Option<u64> {
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| ALLOCS.load(Ordering::Relaxed))
}
