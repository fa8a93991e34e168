//! "About to block" flags shared by the two ends of a bench, so a publisher notifies its
//! peer (an iceoryx2 event: a `sendto` syscall per notification) only when the peer may be
//! asleep, instead of after every message.
//!
//! The flags live in a small memfd the launcher creates for each run and hands to the
//! scheduler and every driver it starts (inherited descriptor, named by [`WAKE_FD_ENV`]). An
//! anonymous memfd has no name in `/dev/shm`, so nothing is ever left behind, and a restarted
//! driver inherits the same flags. A process started without it (by hand, a test, a hardware
//! driver) has no flags and notifies after every message as before: always correct.
//!
//! Protocol, per direction (W: the subscriber that waits; N: the publisher that notifies):
//!
//! * W, before blocking on the event: `flag := 1`, SeqCst fence, look at the queue again; a
//!   message there is taken (and the flag cleared) without blocking.
//! * W, when its wait returns a message (or ends): `flag := 0`.
//! * N, after each send: SeqCst fence, then `if flag == 1 { notify }`.
//!
//! The two fences make this the store-buffering (Dekker) pattern: of "W's second look sees the
//! message" and "N sees the flag" at least one holds, so W never blocks on a message nobody
//! notifies. A notification sent before W actually blocks stays queued in the event's socket,
//! so W's wait returns at once: no lost wake-up. A stale or spurious notification only costs W
//! one more look at the queue. Spin mode never notifies at all.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering, fence};

/// Environment variable naming the inherited descriptor of the run's wake flags.
pub const WAKE_FD_ENV: &str = "BACKDRIVE_WAKE_FD";

/// Bytes of the flag region: one cache line (128 B, against adjacent-line prefetch) per flag.
const LINE: usize = 128;
const SIZE: usize = 2 * LINE;

/// Which waiter a flag belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiter {
    /// The scheduler, waiting for sensor samples.
    Sensor = 0,
    /// The driver, waiting for commands.
    Command = 1,
}

/// One waiter's flag (in shared memory, or process-local for tests).
#[derive(Clone, Copy)]
pub struct WakeFlag(&'static AtomicU32);

impl WakeFlag {
    /// The flag of `waiter` in this process's shared flags, if it was started with them.
    pub fn shared(waiter: Waiter) -> Option<Self> {
        shared_region().map(|base| {
            // SAFETY: the region is SIZE bytes, mapped for the life of the process, page
            // aligned; each flag starts a line of its own inside it and is only ever accessed
            // atomically (by this and the peer process).
            Self(unsafe { &*(base.add(waiter as usize * LINE) as *const AtomicU32) })
        })
    }

    /// A process-local flag (leaked; for tests and in-process pairs).
    pub fn local() -> Self {
        Self(Box::leak(Box::new(AtomicU32::new(0))))
    }

    /// W: announces that it is about to block. The caller must look at its queue again
    /// before blocking.
    #[inline]
    pub fn announce(&self) {
        self.0.store(1, Ordering::Relaxed);
        fence(Ordering::SeqCst);
    }

    /// W: no longer blocking.
    #[inline]
    pub fn clear(&self) {
        self.0.store(0, Ordering::Relaxed);
    }

    /// N, after a send: whether the waiter may be asleep (so it must be notified).
    #[inline]
    pub fn waiter_may_sleep(&self) -> bool {
        fence(Ordering::SeqCst);
        self.0.load(Ordering::Relaxed) != 0
    }
}

/// The mapped region of [`WAKE_FD_ENV`], mapped once per process.
fn shared_region() -> Option<*mut u8> {
    static REGION: OnceLock<Option<usize>> = OnceLock::new();
    REGION
        .get_or_init(|| {
            let fd: i32 = std::env::var(WAKE_FD_ENV).ok()?.parse().ok()?;
            // SAFETY: maps SIZE bytes of the inherited memfd shared; a wrong descriptor makes
            // mmap fail (checked), and the mapping is never unmapped.
            let p = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    SIZE,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    fd,
                    0,
                )
            };
            (p != libc::MAP_FAILED).then_some(p as usize)
        })
        .map(|p| p as *mut u8)
}

/// The wake flags of one run, created by the launcher; children inherit the descriptor.
pub struct WakeShare {
    fd: OwnedFd,
}

impl WakeShare {
    /// Creates the flag region (all clear). The descriptor is inherited by every child the
    /// caller starts while this lives; only those given [`WakeShare::env`] use it.
    pub fn create() -> std::io::Result<Self> {
        // SAFETY: memfd_create with a static NUL-terminated name; no MFD_CLOEXEC on purpose
        // (the children inherit it).
        let raw = unsafe { libc::memfd_create(c"backdrive-wake".as_ptr(), 0) };
        if raw < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `raw` is a fresh descriptor we own.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: ftruncate on our own descriptor; zero-filled, i.e. every flag clear.
        if unsafe { libc::ftruncate(fd.as_raw_fd(), SIZE as libc::off_t) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Self { fd })
    }

    /// The environment entry that gives a child these flags.
    pub fn env(&self) -> (&'static str, String) {
        (WAKE_FD_ENV, self.fd.as_raw_fd().to_string())
    }

    /// Gives the child `cmd` will start these flags.
    pub fn share_with(&self, cmd: &mut std::process::Command) {
        let (key, fd) = self.env();
        cmd.env(key, fd);
    }
}
