//! Monotonic clock and absolute-deadline sleeping for the loops.
//!
//! The real-time path's only calls outside the transport are here: `CLOCK_MONOTONIC` read
//! through the vDSO, and the sleeps until a deadline (`clock_nanosleep`, or the `read` of a
//! periodic timerfd, [`Ticker`]).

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

/// `ns` nanoseconds (a time on the monotonic clock, or a duration) as a `timespec`.
fn timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    }
}

/// Sleeps until `deadline_ns` with an absolute `clock_nanosleep`, waking `spin_ns` early and
/// spinning the rest (sleep alone is tens of µs late here; see machine-facts).
pub fn sleep_until(deadline_ns: u64, spin_ns: u64) {
    let wake = deadline_ns.saturating_sub(spin_ns);
    if now_ns() < wake {
        let ts = timespec(wake);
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

/// A loop's clock: tick `k` is due at `t0 + k · period`; [`Ticker::wait`] blocks until
/// `spin` before it, then spins. Backed by a periodic `timerfd` armed once, which the kernel
/// re-arms as it fires: a loop that gives up its CPU after each tick then does so at once.
/// `clock_nanosleep` arms its timer inside the sleep call, and on this VM that is a
/// hypervisor exit (7–11 µs in 55 % of 1 kHz ticks, BENCHMARKS.md) which a lower-priority
/// peer sharing the CPU — the scheduler waiting for the tick's sample — sits through. Where
/// the kernel refuses a timerfd, [`sleep_until`] does the same job.
pub struct Ticker {
    fd: Option<std::os::fd::OwnedFd>,
    t0: u64,
    period: u64,
    spin: u64,
    /// Expirations read so far: expiration `j` (from 1) comes `spin` before tick `j`.
    fired: u64,
}

impl Ticker {
    /// Arms the clock (two syscalls: call it before the loop).
    pub fn new(t0_ns: u64, period_ns: u64, spin_ns: u64) -> Self {
        let fd = (spin_ns < period_ns)
            .then(|| periodic_timerfd(t0_ns + period_ns - spin_ns, period_ns))
            .flatten();
        Self {
            fd,
            ..Self::sleeping(t0_ns, period_ns, spin_ns)
        }
    }

    /// The same clock without the timerfd: each tick is a [`sleep_until`].
    pub fn sleeping(t0_ns: u64, period_ns: u64, spin_ns: u64) -> Self {
        Self {
            fd: None,
            t0: t0_ns,
            period: period_ns,
            spin: spin_ns,
            fired: 0,
        }
    }

    /// Whether it blocks on a periodic timerfd (the kernel may refuse one, and a spin as long
    /// as the period needs none); otherwise it sleeps with [`sleep_until`].
    pub fn periodic(&self) -> bool {
        self.fd.is_some()
    }

    /// Until tick `k` is due (at once when it is past). Real-time path: one `read` of the
    /// timerfd while the tick's expiration has not come, then the spin.
    pub fn wait(&mut self, k: u64) {
        let deadline = self.t0 + k * self.period;
        let Some(fd) = &self.fd else {
            return sleep_until(deadline, self.spin);
        };
        use std::os::fd::AsRawFd;
        while self.fired < k && now_ns() + self.spin < deadline {
            let mut n = 0u64;
            // SAFETY: reads 8 bytes into a u64 owned here from a timerfd this struct owns.
            let got = unsafe { libc::read(fd.as_raw_fd(), (&raw mut n).cast(), 8) };
            if got == 8 {
                self.fired += n;
            } else if std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
                // Never seen; but spinning out every period at SCHED_FIFO would starve the CPU,
                // so the clock falls back to `clock_nanosleep` for the rest of the run.
                self.fd = None;
                return sleep_until(deadline, self.spin);
            }
        }
        while now_ns() < deadline {
            std::hint::spin_loop();
        }
    }
}

/// A CLOCK_MONOTONIC timerfd first firing at `first_ns`, then every `period_ns`.
fn periodic_timerfd(first_ns: u64, period_ns: u64) -> Option<std::os::fd::OwnedFd> {
    use std::os::fd::FromRawFd;
    // SAFETY: plain syscall; the fd it returns is owned by the OwnedFd below.
    let raw = unsafe { libc::timerfd_create(libc::CLOCK_MONOTONIC, libc::TFD_CLOEXEC) };
    if raw < 0 {
        return None;
    }
    // SAFETY: `raw` is a fresh fd nobody else owns.
    let fd = unsafe { std::os::fd::OwnedFd::from_raw_fd(raw) };
    let spec = libc::itimerspec {
        it_interval: timespec(period_ns),
        it_value: timespec(first_ns),
    };
    // SAFETY: valid fd and itimerspec; a null old value is allowed.
    let ok =
        unsafe { libc::timerfd_settime(raw, libc::TFD_TIMER_ABSTIME, &spec, std::ptr::null_mut()) };
    (ok == 0).then_some(fd)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ticker_is_never_early_and_a_past_tick_returns_at_once() {
        let (period, spin) = (2_000_000, 50_000);
        // A host stall of a few ms lands the last waits past their ticks, which then read
        // no expiration: such a round says nothing of the timer and is run again (a ticker
        // that never reads or that spins fails every round).
        let mut rounds = 0;
        let (t0, mut t) = loop {
            rounds += 1;
            let t0 = now_ns();
            let mut t = Ticker::new(t0, period, spin);
            assert!(t.fd.is_some(), "timerfd refused here");
            let cpu0 = thread_cpu_ns();
            for k in 1..=5 {
                t.wait(k);
            }
            // Never early: 5 periods (10 ms) passed.
            assert!(now_ns() >= t0 + 5 * period);
            // It blocked on the timer between ticks rather than spinning them out: the
            // thread ran for far less than the 10 ms (its spins are 50 µs each).
            let cpu = thread_cpu_ns() - cpu0;
            // Expirations were read (one a tick; a tick that came late may find the next too).
            let (blocked, read) = (cpu < 5 * period / 2, t.fired >= 4);
            if (blocked && read) || rounds == 10 {
                assert!(blocked, "the thread ran {cpu} ns of 10 ms");
                assert!(read, "{} expirations read", t.fired);
                break (t0, t);
            }
        };
        // Behind the clock: tick 6 is 3 periods past, so waiting reads nothing more.
        std::thread::sleep(std::time::Duration::from_nanos(4 * period));
        let fired = t.fired;
        t.wait(6);
        assert_eq!(t.fired, fired, "a past tick read the timer");
        // A spin as long as the period never sleeps: no timer at all.
        assert!(Ticker::new(t0, period, period).fd.is_none());
    }

    /// CPU time of the calling thread [ns].
    fn thread_cpu_ns() -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: ts is a valid out-pointer; the clock exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }
}
