//! Monotonic clock and absolute-deadline sleeping for the loops.
//!
//! `CLOCK_MONOTONIC` read through the vDSO is the only syscall-like call the real-time path
//! makes besides the transport.

/// Nanoseconds on `CLOCK_MONOTONIC`.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` with an absolute `clock_nanosleep`, waking `spin_ns` early and
/// spinning the rest (sleep alone is tens of µs late here; see machine-facts).
pub fn sleep_until(deadline_ns: u64, spin_ns: u64) {
    let wake = deadline_ns.saturating_sub(spin_ns);
    if now_ns() < wake {
        let ts = libc::timespec {
            tv_sec: (wake / 1_000_000_000) as libc::time_t,
            tv_nsec: (wake % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
    }
    while now_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// Start-up timeline: with `BACKDRIVE_MARKS=<file>` set, appends `<now_ns> <pid> <label>` to
/// that file (every process of a run inherits it), so the phases of a run's start and end can
/// be laid side by side on one clock. Off the real-time path; a no-op without the variable.
pub fn mark(label: &str) {
    use std::io::Write as _;
    static FILE: std::sync::OnceLock<Option<std::path::PathBuf>> = std::sync::OnceLock::new();
    let Some(path) = FILE.get_or_init(|| std::env::var_os("BACKDRIVE_MARKS").map(Into::into))
    else {
        return;
    };
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
    {
        // One write per line: the processes of a run append to the same file.
        let line = format!("{} {} {label}\n", now_ns(), std::process::id());
        let _ = f.write_all(line.as_bytes());
    }
}
