//! Allocation on the real-time thread: counted, and iceoryx2's unavoidable one served from a
//! preallocated pool, to check and keep the "no allocation" rule.
//!
//! A process that wants this installs [`CountingAlloc`] as its global allocator (the
//! scheduler binary does). The scheduler marks its loop thread with [`enter`] after the first
//! cycle and [`leave`] at the end. While marked:
//!
//! * a small request (≤ [`BLOCK`] bytes, alignment ≤ 64) is served from a static pool of
//!   [`BLOCKS`] blocks (a lock-free free list: pop on the loop thread, push from any thread;
//!   no lock, no syscall, no call into the system allocator) and counted in [`pooled`];
//! * anything else reaches the system allocator and is counted in [`count`]
//!   (`rt_allocations`), as is a small request when the pool is exhausted.
//!
//! Measured: the loop's own code allocates nothing; iceoryx2 0.10 allocates one small `Rc`
//! (`ChunkMutSharedState::new`, 48 bytes) in every `loan`, i.e. one per published sample, and a
//! few more when a peer connects or disconnects (a notifier opens its connection to a new
//! listener inside the next `notify`: some 100 allocations and a socket, which is why both
//! sides call `Outbox::connect` after the handshake, before this count starts). The pool takes the per-loan ones, so a run
//! reports `rt_allocations` of at most a handful and `rt_pooled_allocations` of one per
//! published message (the command; loop statistics too while recorded) — the end-to-end tests
//! hold both to that, so any allocation added to the loop shows up. Plug-ins have their own
//! allocator (their own copy of std) and are not counted.
//!
//! Work the loop needs but that allocates goes to an [`Offload`] helper thread. Measured: the
//! lockstep scheduler lists iceoryx2's nodes (`Node::list`: ≈ 400 system and ≈ 10 000 small
//! allocations per call) every 40 ms while its driver is overdue, to tell a dead driver from
//! a slow one; done on the loop thread, a driver descheduled for 40 ms on a loaded machine
//! put hundreds to tens of thousands into `rt_allocations`. Where an allocation comes from:
//! run with [`TRACE_ENV`]`=N` (and `backdrive run -v` to see the scheduler's stderr).
//!
//! ```
//! use backdrive_core::rtcheck;
//! rtcheck::enter();
//! let n = rtcheck::leave();
//! assert_eq!(rtcheck::count(), None); // no CountingAlloc installed in doctests
//! # let _ = n;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, UnsafeCell};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, Ordering};

/// Size of a pool block [bytes]: iceoryx2's per-loan `Rc` (48 bytes) fits.
pub const BLOCK: usize = 64;
/// Blocks in the pool: the loop holds one or two at a time; the rest is headroom.
pub const BLOCKS: usize = 1024;

thread_local! {
    // const-initialised, no destructor: safe to touch from inside the allocator.
    static ON_RT: Cell<bool> = const { Cell::new(false) };
    // This thread owns the pool (the only one that takes blocks from it).
    static OWNER: Cell<bool> = const { Cell::new(false) };
    // Inside `trace`: its own allocations go straight to the system, uncounted.
    static IN_TRACE: Cell<bool> = const { Cell::new(false) };
}

/// Environment variable: print a backtrace to stderr for each of the first N counted
/// allocations (a debugging aid; read once in [`enter`], so when unset the real-time path
/// pays one relaxed load per counted allocation, none per pooled one).
pub const TRACE_ENV: &str = "BACKDRIVE_RT_ALLOC_TRACE";
static TRACE_LEFT: AtomicU64 = AtomicU64::new(0);

static INSTALLED: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static POOLED: AtomicU64 = AtomicU64::new(0);

#[repr(C, align(64))]
struct Block(UnsafeCell<[u8; BLOCK]>);

struct Pool([Block; BLOCKS]);

// SAFETY: a block is handed to one owner at a time through the free list below; its bytes
// are only touched by whoever holds it.
unsafe impl Sync for Pool {}

static POOL: Pool = Pool([const { Block(UnsafeCell::new([0; BLOCK])) }; BLOCKS]);
static POOL_TAKEN: AtomicBool = AtomicBool::new(false);
/// Head of the free list; a free block's first word links to the next one.
static FREE: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());

fn in_pool(p: *mut u8) -> bool {
    let start = POOL.0.as_ptr() as usize;
    (start..start + BLOCK * BLOCKS).contains(&(p as usize))
}

/// Returns a block (any thread). A Treiber-stack push; with a single popping thread this is
/// free of ABA (a block can only reappear at the head after that thread popped it).
fn push(p: *mut u8) {
    let mut head = FREE.load(Ordering::Relaxed);
    loop {
        // SAFETY: `p` is a pool block nobody else holds; its first word is ours to link.
        unsafe { (p as *mut *mut u8).write(head) };
        match FREE.compare_exchange_weak(head, p, Ordering::Release, Ordering::Relaxed) {
            Ok(_) => return,
            Err(h) => head = h,
        }
    }
}

/// Takes a block (the owning thread only), or null when the pool is exhausted.
fn pop() -> *mut u8 {
    let mut head = FREE.load(Ordering::Acquire);
    while !head.is_null() {
        // SAFETY: `head` is a free block (only this thread pops, so it stays free while we
        // read its link).
        let next = unsafe { (head as *mut *mut u8).read() };
        match FREE.compare_exchange_weak(head, next, Ordering::Acquire, Ordering::Acquire) {
            Ok(_) => return head,
            Err(h) => head = h,
        }
    }
    head
}

/// A pool block for `layout` if this is the marked owning thread and it fits.
#[inline]
fn from_pool(layout: Layout) -> *mut u8 {
    let mine =
        ON_RT.try_with(Cell::get).unwrap_or(false) && OWNER.try_with(Cell::get).unwrap_or(false);
    if !mine || layout.size() > BLOCK || layout.align() > 64 {
        return std::ptr::null_mut();
    }
    let p = pop();
    if !p.is_null() {
        POOLED.fetch_add(1, Ordering::Relaxed);
    }
    p
}

/// The system allocator, counting allocations made by a thread marked with [`enter`] and
/// serving its small ones from the pool.
pub struct CountingAlloc;

// SAFETY: pool blocks are 64-byte aligned, BLOCK bytes long and handed out once until freed;
// everything else is forwarded unchanged to the system allocator. The bookkeeping touches only
// atomics and const thread-locals, neither of which allocates.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if tracing() {
            // SAFETY: same contract as the caller's.
            return unsafe { System.alloc(layout) };
        }
        let p = from_pool(layout);
        if !p.is_null() {
            return p;
        }
        note(layout);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if in_pool(ptr) {
            push(ptr);
            return;
        }
        // SAFETY: same contract as the caller's (not a pool block, so the system's).
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if tracing() {
            // SAFETY: same contract as the caller's.
            return unsafe { System.alloc_zeroed(layout) };
        }
        let p = from_pool(layout);
        if !p.is_null() {
            // SAFETY: a pool block of at least layout.size() bytes.
            unsafe { p.write_bytes(0, layout.size()) };
            return p;
        }
        note(layout);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if in_pool(ptr) {
            // SAFETY: the new layout is valid (the caller's contract); a pool block holds
            // layout.size() initialised bytes, copied before the block goes back.
            unsafe {
                let new = self.alloc(Layout::from_size_align_unchecked(new_size, layout.align()));
                if !new.is_null() {
                    new.copy_from_nonoverlapping(ptr, layout.size().min(new_size));
                    push(ptr);
                }
                return new;
            }
        }
        if !tracing() {
            note(layout);
        }
        // SAFETY: same contract as the caller's (not a pool block, so the system's).
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[inline]
fn note(layout: Layout) {
    if ON_RT.try_with(Cell::get).unwrap_or(false) {
        let n = ALLOCS.fetch_add(1, Ordering::Relaxed) + 1;
        if TRACE_LEFT.load(Ordering::Relaxed) > 0 {
            trace(n, layout);
        }
    }
}

#[inline]
fn tracing() -> bool {
    IN_TRACE.try_with(Cell::get).unwrap_or(true)
}

/// Prints where counted allocation `n` came from ([`TRACE_ENV`]). Runs inside the allocator:
/// the guard sends the capture's and the printing's own allocations to the system uncounted.
#[cold]
fn trace(n: u64, layout: Layout) {
    if IN_TRACE.try_with(|t| t.replace(true)).unwrap_or(true) {
        return;
    }
    TRACE_LEFT.fetch_sub(1, Ordering::Relaxed);
    let bt = std::backtrace::Backtrace::force_capture();
    eprintln!(
        "rt allocation #{n} ({} B, align {}) on the real-time thread:\n{bt}",
        layout.size(),
        layout.align()
    );
    IN_TRACE.with(|t| t.set(false));
}

/// Declares that [`CountingAlloc`] is this process's global allocator.
pub fn installed() {
    INSTALLED.store(true, Ordering::Relaxed);
}

/// Marks the calling thread as the real-time thread; the first thread to do so owns the pool
/// (filled here, once).
pub fn enter() {
    if POOL_TAKEN
        .compare_exchange(false, true, Ordering::AcqRel, Ordering::Relaxed)
        .is_ok()
    {
        for b in POOL.0.iter().rev() {
            push(b.0.get() as *mut u8);
        }
        OWNER.with(|o| o.set(true));
        // Read here, before the thread is marked: reading the environment allocates.
        let n = std::env::var(TRACE_ENV).ok().and_then(|v| v.parse().ok());
        TRACE_LEFT.store(n.unwrap_or(0), Ordering::Relaxed);
    }
    ON_RT.with(|f| f.set(true));
}

/// Unmarks it; returns the allocations counted so far.
pub fn leave() -> u64 {
    ON_RT.with(|f| f.set(false));
    ALLOCS.load(Ordering::Relaxed)
}

/// Allocations on the real-time thread that reached the system allocator, if the counting
/// allocator is installed.
pub fn count() -> Option<u64> {
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| ALLOCS.load(Ordering::Relaxed))
}

/// Allocations on the real-time thread served from the pool, if the allocator is installed.
pub fn pooled() -> Option<u64> {
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| POOLED.load(Ordering::Relaxed))
}

/// Runs one allocating job for the real-time thread on a helper thread, so the loop thread
/// itself never allocates (the job's allocations are the helper's, uncounted). [`Self::run`]
/// blocks the caller until the answer is back: meant for a rare call where the loop is
/// waiting anyway (the lockstep scheduler's node listing while its driver is overdue).
///
/// The hand-off allocates nothing on the caller's side: a flag, `unpark`, and a mutex held
/// for a move (uncontended; `futex` only when the helper holds it that instant). The answer's
/// memory is freed by whoever drops it, which any thread may do.
pub struct Offload<T: Send + 'static> {
    shared: std::sync::Arc<Shared<T>>,
    helper: Option<std::thread::JoinHandle<()>>,
}

struct Shared<T> {
    /// A request is pending (set by the caller, cleared by the helper when it answers).
    pending: AtomicBool,
    stop: AtomicBool,
    answer: std::sync::Mutex<Option<T>>,
    caller: std::sync::Mutex<Option<std::thread::Thread>>,
}

impl<T: Send + 'static> Offload<T> {
    /// Starts the helper thread `name` that runs `job` on each [`Self::run`].
    pub fn spawn(name: &str, mut job: impl FnMut() -> T + Send + 'static) -> std::io::Result<Self> {
        let shared = std::sync::Arc::new(Shared {
            pending: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            answer: std::sync::Mutex::new(None),
            caller: std::sync::Mutex::new(None),
        });
        let s = shared.clone();
        let helper = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                while !s.stop.load(Ordering::Acquire) {
                    if s.pending.load(Ordering::Acquire) {
                        let t = job();
                        *s.answer.lock().unwrap_or_else(|e| e.into_inner()) = Some(t);
                        s.pending.store(false, Ordering::Release);
                        if let Some(c) = s.caller.lock().unwrap_or_else(|e| e.into_inner()).as_ref()
                        {
                            c.unpark();
                        }
                    }
                    std::thread::park();
                }
            })?;
        Ok(Self {
            shared,
            helper: Some(helper),
        })
    }

    /// Runs the job on the helper thread and returns its answer (blocking until then).
    pub fn run(&self) -> T {
        let s = &self.shared;
        // A reference-counted handle: no allocation (except a thread's very first `current`).
        *s.caller.lock().unwrap_or_else(|e| e.into_inner()) = Some(std::thread::current());
        s.pending.store(true, Ordering::Release);
        let Some(h) = &self.helper else {
            unreachable!("the helper is only taken by drop")
        };
        h.thread().unpark();
        loop {
            if !s.pending.load(Ordering::Acquire)
                && let Some(t) = s.answer.lock().unwrap_or_else(|e| e.into_inner()).take()
            {
                return t;
            }
            // A job that panicked ended the helper: fail as loudly as it would have here.
            assert!(
                !h.is_finished(),
                "the offload helper thread died (its job panicked)"
            );
            std::thread::park_timeout(std::time::Duration::from_millis(10));
        }
    }
}

impl<T: Send + 'static> Drop for Offload<T> {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(h) = self.helper.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pool_blocks_are_reused_and_never_shared() {
        // Exercised directly (the test binary's allocator is the system's).
        enter();
        // The only test in this binary that marks a thread, so this one owns the pool.
        assert!(OWNER.with(Cell::get));
        {
            let layout = Layout::from_size_align(40, 8).unwrap();
            let a = from_pool(layout);
            let b = from_pool(layout);
            assert!(in_pool(a) && in_pool(b) && a != b);
            push(a);
            assert_eq!(from_pool(layout), a, "the freed block comes back first");
            push(a);
            push(b);
            let big = Layout::from_size_align(BLOCK + 1, 8).unwrap();
            assert!(from_pool(big).is_null(), "too large for a block");
        }
        leave();
        assert!(from_pool(Layout::from_size_align(8, 8).unwrap()).is_null());
    }

    #[test]
    fn offloaded_jobs_run_on_the_helper_thread_one_answer_per_call() {
        let mut calls = 0u32;
        let off = Offload::spawn("offload-test", move || {
            calls += 1;
            (std::thread::current().id(), calls, vec![calls; 3])
        })
        .unwrap();
        let me = std::thread::current().id();
        for want in 1..=3 {
            let (on, n, v) = off.run();
            assert_ne!(on, me, "the job ran on the caller's thread");
            assert_eq!((n, v), (want, vec![want; 3]));
        }
        drop(off); // joins the helper
    }

    #[test]
    #[should_panic(expected = "offload helper thread died")]
    fn a_panicking_job_fails_the_caller_instead_of_hanging_it() {
        let off = Offload::spawn("offload-panic", || -> u32 { panic!("job failed") }).unwrap();
        off.run();
    }
}
