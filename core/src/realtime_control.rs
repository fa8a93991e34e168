//! Where the scheduler's control thread runs beside its loop thread in real time.
//!
//! The control thread loads plug-ins, parses parameters and answers requests: milliseconds of
//! CPU around each change, on the two CPUs the loop and its driver share. Placed by the loop
//! thread (which knows whether it got SCHED_FIFO) once, after its own options and before its
//! first steady-state cycle:
//!
//! - loop at SCHED_FIFO: the control thread keeps normal scheduling. The loop preempts it
//!   whenever it wakes, so nothing lower helps the loop, and at normal priority the control
//!   thread still answers `status` promptly on a loaded machine (at nice 10 a cold test run's
//!   monitor saw answers late).
//! - loop without SCHED_FIFO (not asked for, or refused): nice [`CONTROL_THREAD_NICE`], so
//!   the loop wins the CPUs it wants more often. SCHED_IDLE, which any waking normal thread
//!   preempts at once, was tried and measured worse: side by side with nice 10 (bench
//!   figure 6 without RT options, 8 interleaved runs each, loaded machine) its quiet
//!   windows missed 7.5 % against 2.9 %, and plain runs with no change at all 1527 against
//!   932 misses over 6 × 5000 cycles; a thread that gets no CPU while the machine is busy
//!   also answers nothing.
//! - loop pinned (`realtime.scheduler.cpus`, or placed: `realtime::apply_as`, `apply_for`):
//!   the control thread is pinned to the CPUs the loop is not on, if the process may use any.

use super::{RtReport, os};
use crate::config::{Experiment, Mode};

/// Nice value of the control thread beside a loop without SCHED_FIFO.
pub const CONTROL_THREAD_NICE: i32 = 10;

/// The calling thread's id, for [`place_control_thread`].
pub fn current_tid() -> i32 {
    os::gettid()
}

/// Places the control thread `tid` beside a loop whose options came out as `loop_rt` (see
/// the module doc); returns what it did, for [`RtReport::control_thread`] (empty: nothing, as
/// in lockstep or with no control thread, `tid` 0). Refusals are in the text; never fatal.
pub fn place_control_thread(exp: &Experiment, loop_rt: &RtReport, tid: i32) -> String {
    if exp.mode != Mode::Realtime || tid <= 0 {
        return String::new();
    }
    let mut parts = Vec::new();
    if loop_rt.applied.priority > 0 {
        parts.push("normal priority (the loop runs at SCHED_FIFO)".to_string());
    } else {
        match os::set_nice_of(tid, CONTROL_THREAD_NICE) {
            Ok(()) => parts.push(format!(
                "nice {CONTROL_THREAD_NICE} (the loop runs without SCHED_FIFO)"
            )),
            Err(why) => parts.push(format!("normal priority; nice REFUSED: {why}")),
        }
    }
    let away = cpus_away_from(&loop_rt.applied.cpus, &os::allowed_cpu_list(tid));
    if !away.is_empty() {
        match os::set_affinity_of(tid, &away) {
            Ok(()) => parts.push(format!("CPUs {away:?}")),
            Err(why) => parts.push(format!("cpus REFUSED: {why}")),
        }
    }
    parts.join(", ")
}

/// The CPUs of `allowed` that are not the loop's (`loop_cpus` empty: the loop is not pinned,
/// nothing to keep away from; every allowed CPU the loop's: nowhere else to go).
fn cpus_away_from(loop_cpus: &[usize], allowed: &[usize]) -> Vec<usize> {
    if loop_cpus.is_empty() {
        return Vec::new();
    }
    allowed
        .iter()
        .copied()
        .filter(|c| !loop_cpus.contains(c))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_control_thread_is_kept_off_the_loops_cpus_when_there_are_others() {
        assert_eq!(cpus_away_from(&[1], &[0, 1]), vec![0]);
        assert_eq!(cpus_away_from(&[1, 3], &[0, 1, 2, 3]), vec![0, 2]);
        assert!(cpus_away_from(&[], &[0, 1]).is_empty(), "loop not pinned");
        assert!(cpus_away_from(&[0, 1], &[0, 1]).is_empty(), "no other CPU");
    }
}
