//! Where the loop threads run and how the scheduler waits for its sample there: the
//! placement rules of [`super::apply_as`] and [`super::apply_for`] (the highest CPU shared by
//! scheduler and driver up to 2 kHz, apart above, apart in lockstep) and the waits that follow
//! from a placement (by the clock, blocking on the event, or polling).

use super::{RtReport, fast_realtime, never_sleeps, os};
use crate::config::{Experiment, Mode, RtRole, WaitStrategy};

/// Pins the calling thread to the highest CPU it may use, where a loop up to 2 kHz shares its
/// CPU with its peer; the CPUs set (empty: refused). The bench's bare loop takes it too, so
/// its baseline is placed like the loop.
pub fn place_shared() -> Vec<usize> {
    pin(os::allowed_cpu_list(0).last().copied())
}

/// Whether `role`'s loop thread, left at normal priority (not asked for, or refused), goes to
/// the highest allowed CPU as a FIFO loop does up to 2 kHz ([`super::apply_as`]), so scheduler and
/// driver share it: in real time up to 2 kHz, where its wait sleeps (a loop that never sleeps
/// would take the CPU its peer needs), where neither process was given `cpus` (given ones
/// say where each goes; a scheduler on CPUs given apart from its driver's would also switch
/// to the timed wait, [`timed_wait`], which was not measured at normal priority), and, for
/// the driver, where the scheduler cannot be at SCHED_FIFO: a FIFO scheduler may wait by the
/// clock, spinning on that CPU when the driver must publish (a driver refused its own FIFO
/// while the scheduler got its lower priority).
///
/// Floating, the driver's sample woke the scheduler on the other vCPU, which had halted: a
/// second halting wake-up per cycle. 1 kHz pass-through runs without the RT options, six
/// rounds of 3 s, the bare timer loop, floating and shared rotated (BENCHMARKS.md,
/// 2026-12-24): lateness p50 52–65 µs shared against 84–170 floating (bare 51–66), p99
/// 311–883 against 512–1951, missed 263 against 935 of ~18 000; under two CPU hogs p99
/// 196–734 against 493–805, missed 494 against 572. Over four idle A/Bs sharing missed 1 475
/// against 3 841, but on a quiet host more (50 floating against 147 in seven quiet 5 s
/// pairs): `cpus` given (every CPU it may use, `[0, 1]` here) keeps a loop floating.
pub(super) fn shares_at_normal_priority(exp: &Experiment, role: RtRole, r: &RtReport) -> bool {
    exp.mode == Mode::Realtime
        && !fast_realtime(exp)
        && r.applied.priority == 0
        && exp.realtime.scheduler.cpus.is_empty()
        && exp.realtime.driver.cpus.is_empty()
        && never_sleeps(exp, role).is_none()
        && !(role == RtRole::Driver && scheduler_may_get_fifo(exp))
}

/// Whether the scheduler of `exp` may run at SCHED_FIFO: it asks for it, the spin rule lets
/// it ([`never_sleeps`]), and this process could get that priority (the same user and limits).
fn scheduler_may_get_fifo(exp: &Experiment) -> bool {
    let p = exp.realtime_for(RtRole::Scheduler).priority.unwrap_or(0);
    p > 0 && never_sleeps(exp, RtRole::Scheduler).is_none() && os::may_get_fifo(p)
}

/// Why a loop thread runs on CPUs it did not ask for (the report's `placement`).
pub const APART: &str = "scheduler and driver kept on CPUs apart";

/// Whether the scheduler's loop, reported as `sched`, waits for each sample by the clock
/// (sleeps until [`super::CLOCK_SPIN_NS`] before it is due, then spins) rather than by polling with
/// short sleeps: in real time with `SpinThenWait`, where its spin cannot starve the driver —
/// on a CPU of its own ([`loop_apart`]) or below the driver's priority ([`driver_preempts`]).
/// A FIFO scheduler above a driver on its CPU would hold the CPU the driver needs to publish
/// (tried: lateness p50 125 µs). Floating at normal priority, the clock wait gained nothing
/// where tried: Linux's default 50 µs timer slack makes its sleep as late as the polling
/// (10 kHz, two 3 s runs: 29–35 % missed against 36 % polling), so it is not used there.
pub fn timed_wait(exp: &Experiment, sched: &RtReport) -> bool {
    exp.mode == Mode::Realtime
        && matches!(exp.wait, WaitStrategy::SpinThenWait { .. })
        && (loop_apart(exp, sched) || driver_preempts(exp, sched))
}

/// Whether the scheduler's loop, not waiting by the clock ([`timed_wait`]), blocks on the
/// driver's notification for each sample ([`crate::transport::Inbox::block_short_waits`])
/// rather than polling with 20 µs sleeps: in real time at periods of
/// [`super::APART_BELOW_PERIOD_NS`] and longer (up to 2 kHz). At 1 kHz, interleaved 3 s
/// pass-through pairs against polling: idle, lateness p50 35.5–44.5 against 78.5–91 µs with
/// Linux's 50 µs default slack and mostly 4–10 against 22–27 µs with 1 ns, missed 4–8
/// against 7–100 and 1–4 against 11–26 of 3 000; under `yes` × 2 alike (missed 75–137
/// against 78–161). At 10 kHz a first try was worse under the hog (10 326–13 664 missed of
/// ~30 000 against 5 377–10 744), so faster loops keep polling.
pub fn block_on_event(exp: &Experiment, sched: &RtReport) -> bool {
    exp.mode == Mode::Realtime && !fast_realtime(exp) && !timed_wait(exp, sched)
}

/// Whether a driver sharing the scheduler's CPU would preempt the scheduler's loop thread
/// (reported as `sched`): the driver asks for a higher SCHED_FIFO priority.
pub fn driver_preempts(exp: &Experiment, sched: &RtReport) -> bool {
    let driver = exp.realtime_for(RtRole::Driver).priority.unwrap_or(0);
    sched.applied.priority > 0 && driver > sched.applied.priority
}

/// Whether the driver's loop thread, reported as `driver`, may share a CPU with the
/// scheduler's at SCHED_FIFO: FIFO, not placed apart, and not given CPUs disjoint from the
/// scheduler's. There it hands the CPU over after each tick and blocks on a periodic timer
/// ([`crate::clock::Ticker`]); on a CPU of its own it sleeps with `clock_nanosleep`.
pub fn driver_shares_cpu(exp: &Experiment, driver: &RtReport) -> bool {
    let given_apart = given_apart(&driver.applied.cpus, &exp.realtime.scheduler.cpus);
    driver.applied.priority > 0 && driver.placement.is_empty() && !given_apart
}

/// No CPU in both lists.
fn share_none(a: &[usize], b: &[usize]) -> bool {
    !a.iter().any(|c| b.contains(c))
}

/// Both lists name CPUs, and none in common.
fn given_apart(a: &[usize], b: &[usize]) -> bool {
    !a.is_empty() && !b.is_empty() && share_none(a, b)
}

/// Whether the scheduler's loop thread, reported as `sched`, is known to have a CPU the
/// driver's loop does not use: placed apart, or both given disjoint `cpus`.
pub fn loop_apart(exp: &Experiment, sched: &RtReport) -> bool {
    let driver = &exp.realtime.driver.cpus;
    if !sched.placement.is_empty() {
        // Placed apart; a driver given CPUs of its own may still have been put on ours.
        return share_none(&sched.applied.cpus, driver);
    }
    given_apart(&sched.applied.cpus, driver)
}

/// Lockstep placement, on the loop thread before its ports open: with at least two CPUs and
/// no `cpus` of its own, the scheduler's loop thread goes to the highest allowed CPU and the
/// driver's to the next one, so the pair never shares a CPU. Two lockstep loops that share one
/// spin out their budget in turn and then wake each other through the kernel: measured on
/// this 2-vCPU VM (the paper's 5 000-cycle scenario, interleaved runs), such runs took 40–90
/// ms in the loop against 10–20 ms apart. Threads created later on the loop thread (the node
/// lister) inherit its CPU; the control thread is created before and floats. Returns the CPUs
/// set (empty: left alone). Best effort, like every option here.
pub fn place_lockstep(exp: &Experiment, role: RtRole) -> Vec<usize> {
    if exp.mode != Mode::Lockstep || !exp.realtime_for(role).cpus.is_empty() {
        return Vec::new();
    }
    place_apart(role)
}

/// The placement of [`place_lockstep`] for the calling thread as `role`, whatever the run
/// (the bench's raw ping-pong takes it so its baseline is placed like the loop).
pub fn place_apart(role: RtRole) -> Vec<usize> {
    pin(apart_cpu(&os::allowed_cpu_list(0), role))
}

/// Pins the calling thread to `cpu`; the CPU set, or empty (none given, or refused: best
/// effort, like every placement here).
pub(super) fn pin(cpu: Option<usize>) -> Vec<usize> {
    match cpu {
        Some(c) if os::set_affinity(&[c]).is_ok() => vec![c],
        _ => Vec::new(),
    }
}

/// The CPU of `allowed` for `role`'s lockstep loop, if there are two to keep the pair apart.
pub(super) fn apart_cpu(allowed: &[usize], role: RtRole) -> Option<usize> {
    let n = allowed.len();
    if n < 2 {
        return None;
    }
    Some(match role {
        RtRole::Scheduler => allowed[n - 1],
        RtRole::Driver => allowed[n - 2],
    })
}
