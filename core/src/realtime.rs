//! Applies a process's real-time options (config section `realtime:`) to the calling thread
//! and reports what was asked for, what took effect and what the OS refused, with its reason.
//!
//! Called once per process on its loop thread, after the handshake and before the first
//! steady-state cycle: the set-up (`mlockall` faults every mapped page in, milliseconds) runs
//! before the loop and at normal priority, SCHED_FIFO is taken last. Nothing here is ever
//! fatal: a refused option is reported and the run goes on without it.
//!
//! Spinning at SCHED_FIFO: the kernel throttles real-time threads that use more than
//! `sched_rt_runtime_us` of each second (950 ms by default; here a ~50 ms stall every second),
//! so a process whose wait never sleeps must not take SCHED_FIFO. [`apply_for`] refuses the
//! priority (reported, the run goes on at normal priority) for `wait: Spin`, for any
//! spin-then-wait in lockstep (the peer answers within the spin budget, so the wait never
//! blocks), for a spin budget that covers the whole period in real time, and for a driver's
//! clock spin or the scheduler's timed wait where their 50 µs spin is the whole period. The
//! spin is not made to yield instead: `sched_yield` at FIFO does not let a lower-priority
//! thread run.

use crate::config::{Experiment, Mode, ProcessRt, RtRole, WaitStrategy};
use serde::{Deserialize, Serialize};

/// Stack touched after locking memory, so the loop's deeper calls take no page fault later.
pub const STACK_RESERVE: usize = 256 * 1024;

/// The real-time driver wakes this long before each tick and spins the rest (driver.rs).
pub const CLOCK_SPIN_NS: u64 = 50_000;

/// Real-time options as values: what was requested, or what took effect.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RtSettings {
    /// SCHED_FIFO priority; 0: SCHED_OTHER.
    pub priority: u8,
    /// CPUs of the loop thread; empty: unchanged (requested), not pinned (applied). A
    /// SCHED_FIFO thread that asked for none is placed (`apply_as`): on the highest CPU, with
    /// its peer up to 2 kHz and apart from it above; up to 2 kHz a real-time loop at normal
    /// priority shares that CPU too (`apply_for`).
    pub cpus: Vec<usize>,
    /// Memory locked (`mlockall(MCL_CURRENT | MCL_FUTURE)`).
    pub lock_memory: bool,
    /// Timer slack [ns]; 0: unchanged.
    pub timer_slack_ns: u64,
    /// Idle CPUs kept polling (a PM QoS request held while the process runs).
    pub idle_poll: bool,
}

impl RtSettings {
    /// Nothing at all.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// One option the OS (or the spin rule) refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RtRefusal {
    /// The field: `priority`, `cpus`, `lock_memory`, `timer_slack_ns` or `idle_poll`.
    pub option: String,
    /// Why, with the OS's error text where it was the OS.
    pub reason: String,
}

/// What one process asked for and got; the default is "nothing requested".
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RtReport {
    /// `scheduler` or `driver`.
    pub process: String,
    /// The options after auto resolution.
    pub requested: RtSettings,
    /// What took effect.
    pub applied: RtSettings,
    /// What did not, and why.
    pub refused: Vec<RtRefusal>,
    /// Stack bytes pre-faulted after locking memory.
    pub prefaulted_bytes: u64,
    /// Time spent applying (mostly `mlockall` faulting pages in) [ms].
    pub setup_ms: f64,
    /// How the scheduler's control thread runs beside this loop (see [`place_control_thread`];
    /// empty: left alone, as in lockstep and in the driver).
    pub control_thread: String,
    /// Why the loop thread runs on `applied.cpus` without asking, where it is apart from its
    /// peer (see [`place_lockstep`]; empty: it asked, was not placed, or shares the highest
    /// CPU with its peer, which [`loop_apart`] and [`driver_shares_cpu`] read as not apart).
    pub placement: String,
}

impl RtReport {
    /// Anything was requested (so there is something to report).
    pub fn used(&self) -> bool {
        !self.requested.is_empty()
            || !self.refused.is_empty()
            || !self.placement.is_empty()
            || !self.applied.cpus.is_empty()
    }

    /// One line for people: what is in force, then each refusal with its reason, e.g.
    /// `SCHED_FIFO 80, CPUs [1], memory locked, timer slack 1 ns, idle CPUs polling; refused: ...`.
    pub fn describe(&self) -> String {
        let a = &self.applied;
        let mut parts = Vec::new();
        if a.priority > 0 {
            parts.push(format!("SCHED_FIFO {}", a.priority));
        } else {
            parts.push("normal priority".to_string());
        }
        if !a.cpus.is_empty() && !self.placement.is_empty() {
            parts.push(format!("CPUs {:?} ({})", a.cpus, self.placement));
        } else if !a.cpus.is_empty() {
            parts.push(format!("CPUs {:?}", a.cpus));
        }
        if a.lock_memory {
            parts.push(format!("memory locked ({:.1} ms set-up)", self.setup_ms));
        }
        if a.timer_slack_ns > 0 {
            parts.push(format!("timer slack {} ns", a.timer_slack_ns));
        }
        if a.idle_poll {
            parts.push("idle CPUs polling".to_string());
        }
        let mut line = parts.join(", ");
        for r in &self.refused {
            line.push_str(&format!("; {} REFUSED: {}", r.option, r.reason));
        }
        if !self.control_thread.is_empty() {
            line.push_str(&format!("; control thread: {}", self.control_thread));
        }
        line
    }

    fn refuse(&mut self, option: &str, reason: impl Into<String>) {
        self.refused.push(RtRefusal {
            option: option.to_string(),
            reason: reason.into(),
        });
    }
}

/// Resolves `role`'s options for this run ([`Experiment::realtime_for`]), applies the spin
/// rule (see the module doc) and [`apply`]s them to the calling thread.
pub fn apply_for(exp: &Experiment, role: RtRole) -> RtReport {
    let mut rt = exp.realtime_for(role);
    let fifo = rt.priority.unwrap_or(0);
    let spin = if fifo > 0 {
        never_sleeps(exp, role)
    } else {
        None
    };
    if spin.is_some() {
        rt.priority = Some(0);
    }
    let mut report = apply_as(&rt, role.name(), role, fast_realtime(exp));
    if let Some(why) = spin {
        report.requested.priority = fifo;
        report.refuse(
            "priority",
            format!(
                "{why}: at SCHED_FIFO it would hit the kernel's RT throttling; runs at normal priority"
            ),
        );
    }
    if shares_at_normal_priority(exp, role, &report) {
        report.applied.cpus = place_shared();
    }
    report
}

/// Why `role`'s wait in this run never sleeps, if it does not.
fn never_sleeps(exp: &Experiment, role: RtRole) -> Option<String> {
    let period_ns = (exp.period_s() * 1e9) as u64;
    let waits_on_peer = role == RtRole::Scheduler || exp.mode == Mode::Lockstep;
    if !waits_on_peer {
        // The real-time driver sleeps on the clock and spins only the last CLOCK_SPIN_NS.
        return (CLOCK_SPIN_NS >= period_ns).then(|| {
            format!(
                "the driver's clock spins the last {} µs of every tick, the whole {} µs period",
                CLOCK_SPIN_NS / 1000,
                period_ns / 1000
            )
        });
    }
    let timed = exp.mode == Mode::Realtime && matches!(exp.wait, WaitStrategy::SpinThenWait { .. });
    if role == RtRole::Scheduler && timed && CLOCK_SPIN_NS >= period_ns {
        return Some(format!(
            "the scheduler's timed wait spins the last {} µs before each sample, the whole {} µs period",
            CLOCK_SPIN_NS / 1000,
            period_ns / 1000
        ));
    }
    match exp.wait {
        WaitStrategy::Spin => Some("wait: Spin never sleeps".to_string()),
        WaitStrategy::SpinThenWait { .. } if exp.mode == Mode::Lockstep => Some(
            "wait: SpinThenWait in lockstep never sleeps (the peer answers within the spin)"
                .to_string(),
        ),
        WaitStrategy::SpinThenWait { spin_us } if u64::from(spin_us) * 1000 >= period_ns => {
            Some(format!(
                "wait: SpinThenWait spins {spin_us} µs, the whole {} µs period",
                period_ns / 1000
            ))
        }
        _ => None,
    }
}

/// Applies `rt` to the calling thread (`mlockall` to the process); `None` and zero fields are
/// left alone. `what` names the process in the report. A SCHED_FIFO thread without `cpus`
/// goes where the scheduler's loop would (see [`apply_as`]).
pub fn apply(rt: &ProcessRt, what: &str) -> RtReport {
    apply_as(rt, what, RtRole::Scheduler, false)
}

/// Real-time loops with a shorter period than this are placed apart ([`apply_as`]); slower
/// ones share one CPU.
pub const APART_BELOW_PERIOD_NS: u64 = 500_000;

/// A real-time run faster than 2 kHz (period under [`APART_BELOW_PERIOD_NS`]).
pub fn fast_realtime(exp: &Experiment) -> bool {
    let period_ns = (exp.period_s() * 1e9) as u64;
    exp.mode == Mode::Realtime && period_ns < APART_BELOW_PERIOD_NS
}

/// [`apply`] for the loop thread of `role`: a SCHED_FIFO thread that asked for no CPUs goes to
/// the highest allowed CPU — the scheduler and its driver then share it — or, with `apart`,
/// is placed like a lockstep loop ([`place_lockstep`]: the scheduler on the highest CPU, the
/// driver on the next). Measured on this 2-vCPU VM (BENCHMARKS.md, "Placement and the timed
/// wait"): apart, the scheduler waits for each sample by the clock (`scheduler::rt_loop`) and
/// sees it 1–4 µs after it is published instead of 35–50 µs; at 10 kHz that also missed fewer
/// deadlines (idle 234–482 vs 382–761 of ~19 800), at 1 kHz under a CPU hog more (13–25 vs
/// 0–9 of 5 000: two vCPUs' host stalls reach the loop instead of one). Hence
/// [`APART_BELOW_PERIOD_NS`].
pub fn apply_as(rt: &ProcessRt, what: &str, role: RtRole, apart: bool) -> RtReport {
    let start = std::time::Instant::now();
    let allowed = os::allowed_cpu_list(0);
    let mut r = RtReport {
        process: what.to_string(),
        requested: RtSettings {
            priority: rt.priority.unwrap_or(0),
            cpus: rt.cpus.clone(),
            lock_memory: rt.lock_memory.unwrap_or(false),
            timer_slack_ns: rt.timer_slack_ns.unwrap_or(0),
            idle_poll: rt.idle_poll.unwrap_or(false),
        },
        ..Default::default()
    };
    let req = r.requested.clone();
    if !req.cpus.is_empty() {
        match os::set_affinity(&req.cpus) {
            Ok(()) => r.applied.cpus = req.cpus.clone(),
            Err(why) => r.refuse("cpus", why),
        }
    }
    if req.lock_memory {
        match os::lock_memory() {
            Ok(()) => r.applied.lock_memory = true,
            Err(why) => r.refuse("lock_memory", why),
        }
        // Also when locking was refused: faulted in now rather than on the loop.
        prefault_stack();
        r.prefaulted_bytes = STACK_RESERVE as u64;
    }
    if req.timer_slack_ns > 0 {
        match os::set_timer_slack(req.timer_slack_ns) {
            Ok(()) => r.applied.timer_slack_ns = req.timer_slack_ns,
            Err(why) => r.refuse("timer_slack_ns", why),
        }
    }
    if req.idle_poll {
        match hold_idle_poll_for_process() {
            Ok(()) => r.applied.idle_poll = true,
            Err(why) => r.refuse("idle_poll", why),
        }
    }
    if req.priority > 0 {
        match os::set_fifo(req.priority) {
            Ok(()) => r.applied.priority = req.priority,
            Err(why) => r.refuse("priority", why),
        }
    }
    if req.cpus.is_empty() && r.applied.priority > 0 {
        // Shared, or only one CPU: the loop goes to the highest.
        let own = apart.then(|| apart_cpu(&allowed, role)).flatten();
        r.applied.cpus = match own {
            Some(cpu) => pin(Some(cpu)),
            None => place_shared(),
        };
        if own.is_some() && !r.applied.cpus.is_empty() {
            r.placement = APART.into();
        }
    }
    r.setup_ms = start.elapsed().as_secs_f64() * 1e3;
    r
}

/// A held request that idle CPUs poll rather than halt (PM QoS: 0 µs wake-up latency on
/// `/dev/cpu_dma_latency`); released when dropped. On this VM (haltpoll cpuidle), 1 kHz
/// pass-through runs with the RT options, four interleaved 3 s pairs: the sample's lateness at
/// the scheduler p50 3.3–5.2 against 11.5–57 µs, p99 25.5–162 against 149.5–397.5 µs.
pub struct IdlePoll(#[allow(dead_code)] std::fs::File);

impl IdlePoll {
    /// Opens the device and asks for 0 µs; the error names the device and the OS's reason.
    pub fn hold() -> Result<Self, String> {
        use std::io::Write;
        let path = "/dev/cpu_dma_latency";
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| format!("{path}: {e}"))?;
        f.write_all(&0i32.to_ne_bytes())
            .map_err(|e| format!("{path}: {e}"))?;
        Ok(Self(f))
    }
}

/// The process's request, held until it exits (a second call keeps the first).
fn hold_idle_poll_for_process() -> Result<(), String> {
    static HELD: std::sync::OnceLock<IdlePoll> = std::sync::OnceLock::new();
    if HELD.get().is_none() {
        let _ = HELD.set(IdlePoll::hold()?);
    }
    Ok(())
}

/// [`apply_for`] on a loop thread that [`place_lockstep`] placed on `placed`: the placement is
/// reported as applied CPUs, with why.
pub fn apply_placed(exp: &Experiment, role: RtRole, placed: &[usize]) -> RtReport {
    let mut r = apply_for(exp, role);
    if r.applied.cpus.is_empty() && !placed.is_empty() {
        r.applied.cpus = placed.to_vec();
        r.placement = APART.into();
    }
    r
}

/// Writes [`STACK_RESERVE`] bytes of this thread's stack below the caller's frame.
#[inline(never)]
fn prefault_stack() {
    let mut reserve = [0u8; STACK_RESERVE];
    // black_box keeps the writes: the compiler cannot prove nothing reads them.
    std::hint::black_box(&mut reserve);
}

#[path = "realtime_control.rs"]
mod control;
#[path = "realtime_os.rs"]
mod os;
#[path = "realtime_place.rs"]
mod place;

pub use control::{CONTROL_THREAD_NICE, current_tid, place_control_thread};
pub use place::{
    APART, block_on_event, driver_preempts, driver_shares_cpu, loop_apart, place_apart,
    place_lockstep, place_shared, timed_wait,
};
use place::{apart_cpu, pin, shares_at_normal_priority};

#[cfg(test)]
#[path = "realtime_tests.rs"]
mod tests;
