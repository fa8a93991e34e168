//! The system calls behind [`super::apply`], each returning the OS's refusal as text that
//! names the limit involved (errno text, the rlimit, the CPUs available).

use std::io;

/// The text of the last OS error (`Operation not permitted (os error 1)`).
fn last_error() -> String {
    io::Error::last_os_error().to_string()
}

/// A soft rlimit (`RLIM_INFINITY` for unlimited); `None` if it cannot be read.
fn soft_rlimit(resource: libc::__rlimit_resource_t) -> Option<libc::rlim_t> {
    let mut l = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `l` is a valid out-pointer for getrlimit.
    (unsafe { libc::getrlimit(resource, &mut l) } == 0).then_some(l.rlim_cur)
}

/// A soft rlimit as text (`unlimited` or the number).
fn rlimit(resource: libc::__rlimit_resource_t) -> String {
    match soft_rlimit(resource) {
        None => "unknown".to_string(),
        Some(libc::RLIM_INFINITY) => "unlimited".to_string(),
        Some(n) => n.to_string(),
    }
}

/// The CPUs thread `tid` (0: the calling thread) may run on; empty if unknown.
pub(super) fn allowed_cpu_list(tid: libc::pid_t) -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; all zeroes is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `tid` names a thread (or 0, this one); the size matches `set`.
    if unsafe { libc::sched_getaffinity(tid, std::mem::size_of_val(&set), &mut set) } != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: `cpu` is below CPU_SETSIZE, inside `set`.
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect()
}

/// The CPUs the calling thread may run on, as `0-1` or `0,2,5`.
fn allowed_cpus() -> String {
    let cpus = allowed_cpu_list(0);
    if cpus.is_empty() {
        return "unknown".to_string();
    }
    let contiguous = cpus.windows(2).all(|w| w[1] == w[0] + 1);
    match (cpus.first(), cpus.last()) {
        (Some(a), Some(b)) if contiguous && a != b => format!("{a}-{b}"),
        _ => cpus
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(","),
    }
}

/// Pins the calling thread to `cpus` (each below `CPU_SETSIZE`, checked by the config).
pub(super) fn set_affinity(cpus: &[usize]) -> Result<(), String> {
    set_affinity_of(0, cpus)
}

/// Pins thread `tid` (0: the calling thread) to `cpus`.
pub(super) fn set_affinity_of(tid: libc::pid_t, cpus: &[usize]) -> Result<(), String> {
    // SAFETY: cpu_set_t is plain data; all zeroes is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &cpu in cpus {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(format!("CPU {cpu} is beyond CPU_SETSIZE"));
        }
        // SAFETY: `cpu` is below CPU_SETSIZE, inside `set`.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    let before = allowed_cpus();
    // SAFETY: `tid` names a thread (or 0, this one); the size matches `set`.
    if unsafe { libc::sched_setaffinity(tid, std::mem::size_of_val(&set), &set) } != 0 {
        return Err(format!(
            "{} (CPUs {cpus:?} requested; this thread may run on CPUs {before})",
            last_error()
        ));
    }
    Ok(())
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: every page mapped now is faulted in and locked, and so
/// is every page mapped later (the transport's segments of a peer that connects later).
pub(super) fn lock_memory() -> Result<(), String> {
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(format!(
            "{} (RLIMIT_MEMLOCK {} bytes; locking everything needs CAP_IPC_LOCK or a limit above the process's size)",
            last_error(),
            rlimit(libc::RLIMIT_MEMLOCK)
        ));
    }
    Ok(())
}

/// Sets the calling thread's timer slack [ns] (no privilege needed; SCHED_FIFO threads get
/// none from the kernel anyway, so this matters when FIFO is refused).
pub(super) fn set_timer_slack(ns: u64) -> Result<(), String> {
    // SAFETY: PR_SET_TIMERSLACK takes an unsigned long and affects only this thread.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) } != 0 {
        return Err(last_error());
    }
    Ok(())
}

/// Sets thread `tid`'s nice value (Linux: `setpriority` on a thread id is per thread).
pub(super) fn set_nice_of(tid: libc::pid_t, nice: i32) -> Result<(), String> {
    // SAFETY: PRIO_PROCESS with a thread id changes only that thread's nice value.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice) } != 0 {
        return Err(last_error());
    }
    Ok(())
}

/// The calling thread's id.
pub(super) fn gettid() -> libc::pid_t {
    // SAFETY: gettid has no arguments and cannot fail.
    unsafe { libc::gettid() }
}

/// Whether this process may take SCHED_FIFO `priority`, as far as can be told without trying:
/// as root (CAP_SYS_NICE is not looked at apart), or with a soft RLIMIT_RTPRIO of at least
/// `priority`. A cgroup without a real-time budget can still refuse it.
pub(super) fn may_get_fifo(priority: u8) -> bool {
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } == 0 {
        return true;
    }
    // RLIM_INFINITY is the largest value, so it passes the comparison too.
    soft_rlimit(libc::RLIMIT_RTPRIO).is_some_and(|n| n >= libc::rlim_t::from(priority))
}

/// Switches the calling thread to SCHED_FIFO at `priority`, reset on fork so a process or
/// thread started from it later does not inherit real-time priority.
pub(super) fn set_fifo(priority: u8) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(priority),
    };
    let policy = libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK;
    // SAFETY: pid 0 is the calling thread on Linux; `param` is a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        return Err(format!(
            "{} (RLIMIT_RTPRIO {}; SCHED_FIFO {priority} needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority})",
            last_error(),
            rlimit(libc::RLIMIT_RTPRIO)
        ));
    }
    Ok(())
}
