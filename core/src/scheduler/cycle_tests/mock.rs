//! A mock controller and helpers to run and inspect the per-cycle logic.

use crate::loader::StepFault;
use crate::sample::{ActuatorCommand, COMMAND_FAULT, SensorSample};
use crate::scheduler::cycle::{CycleLogic, CycleOutcome};
use crate::scheduler::fault::FaultReason;
use crate::scheduler::handoff::{
    FaultOutcome, Handoff, Retired, RtChange, RtDone, RtRefusal, Step,
};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

thread_local! {
    // The fake clock of this test thread [ns]; a slow mock step advances it.
    static NOW: Cell<u64> = const { Cell::new(0) };
}

/// The fake clock a test's fault policy reads.
pub(super) fn fake_now() -> u64 {
    NOW.with(|n| n.get())
}

/// How a mock misbehaves at its fault cycles.
#[derive(Debug, Clone, Copy)]
pub(super) enum Bad {
    /// Returns this fault (garbage in the output).
    Step(StepFault),
    /// Commands this torque and reports success.
    Torque(f64),
    /// Takes this long [ns] on the fake clock.
    Slow(u64),
}

/// Commands a constant torque `gain`; misbehaves on cycles `from..from + count`.
pub(super) struct Mock {
    pub(super) id: u64,
    pub(super) gain: f64,
    pub(super) fail_at: Option<(u64, u64, Bad)>,
    pub(super) start_fails: bool,
    // History length and last torque it was started from.
    pub(super) started: Option<(usize, f64)>,
    pub(super) _drops: DropCount,
}

pub(super) struct MockParams {
    owner: u64,
    gain: f64,
    panic: bool,
}

impl Step for Mock {
    type Params = MockParams;
    fn step(&mut self, s: &SensorSample, out: &mut ActuatorCommand) -> Result<(), StepFault> {
        // Garbage on failure: the logic must not publish what a failed step wrote.
        out.torque_ref[0] = self.gain;
        out.controller_id = self.id;
        match self.fail_at {
            Some((from, count, bad)) if (from..from + count).contains(&s.cycle) => match bad {
                Bad::Step(f) => {
                    out.torque_ref[0] = 999.0;
                    Err(f)
                }
                Bad::Torque(u) => {
                    out.torque_ref[0] = u;
                    Ok(())
                }
                Bad::Slow(ns) => {
                    NOW.with(|n| n.set(n.get() + ns));
                    Ok(())
                }
            },
            _ => Ok(()),
        }
    }
    fn start_rt(&mut self, h: &[SensorSample], last: &ActuatorCommand) -> Result<(), StepFault> {
        self.started = Some((h.len(), last.torque_ref[0]));
        if self.start_fails {
            Err(StepFault::Error)
        } else {
            Ok(())
        }
    }
    fn swap_params(&mut self, p: &mut MockParams) -> Result<(), StepFault> {
        if p.owner != self.id {
            Err(StepFault::Error)
        } else if p.panic {
            Err(StepFault::Panic)
        } else {
            std::mem::swap(&mut self.gain, &mut p.gain);
            Ok(())
        }
    }
}

/// Counts the drops of the mock holding it.
pub(super) struct DropCount(Arc<AtomicUsize>);

impl Drop for DropCount {
    fn drop(&mut self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

/// Makes mocks sharing one drop counter.
#[derive(Default)]
pub(super) struct Factory {
    drops: Arc<AtomicUsize>,
}

impl Factory {
    pub(super) fn mock(&self, id: u64, gain: f64) -> Mock {
        Mock {
            id,
            gain,
            fail_at: None,
            start_fails: false,
            started: None,
            _drops: DropCount(Arc::clone(&self.drops)),
        }
    }
    pub(super) fn failing(&self, id: u64, gain: f64, k: u64, f: StepFault) -> Mock {
        self.bad(id, gain, k, 1, Bad::Step(f))
    }
    pub(super) fn bad(&self, id: u64, gain: f64, from: u64, count: u64, bad: Bad) -> Mock {
        Mock {
            fail_at: Some((from, count, bad)),
            ..self.mock(id, gain)
        }
    }
    pub(super) fn drops(&self) -> usize {
        self.drops.load(Ordering::Relaxed)
    }
}

/// An outcome in a comparable form: instances by id, parameters by gain.
#[derive(Debug, PartialEq)]
pub(super) enum Seen {
    Applied(u64, u64, Ret),
    Refused(u64, u64, RtRefusal, Ret),
    /// Reason (as [`kind`]), cycle, retired, outcome, fallback still armed.
    Fault(&'static str, u64, Ret, FaultOutcome, bool),
}

/// A comparable name of a fault reason (a NaN torque is not equal to itself).
pub(super) fn kind(r: FaultReason) -> &'static str {
    match r {
        FaultReason::Panic => "panic",
        FaultReason::Error => "error",
        FaultReason::NonFinite { .. } => "non-finite",
        FaultReason::OverLimit { .. } => "over-limit",
        FaultReason::OverBudget { .. } => "over-budget",
    }
}

#[derive(Debug, PartialEq)]
pub(super) enum Ret {
    Nothing,
    Instance(u64),
    Params(f64),
}

pub(super) fn ret(r: Retired<Mock>) -> Ret {
    match r {
        Retired::Nothing => Ret::Nothing,
        Retired::Instance(m) => Ret::Instance(m.id),
        Retired::Params(p) => Ret::Params(p.gain),
    }
}

pub(super) fn seen(h: &Handoff<Mock>) -> Vec<Seen> {
    std::iter::from_fn(|| h.done.pop())
        .map(|d| match d {
            RtDone::Applied { id, cycle, retired } => Seen::Applied(id, cycle, ret(retired)),
            RtDone::Refused {
                id,
                cycle,
                reason,
                retired,
            } => Seen::Refused(id, cycle, reason, ret(retired)),
            RtDone::Fault {
                reason,
                cycle,
                retired,
                outcome,
                fallback_armed,
            } => Seen::Fault(kind(reason), cycle, ret(retired), outcome, fallback_armed),
        })
        .collect()
}

pub(super) fn sample(k: u64) -> SensorSample {
    SensorSample {
        cycle: k,
        joint_count: 1,
        ..Default::default()
    }
}

/// Runs cycle `k`; returns the torque, whether it was flagged faulted, and the outcome.
pub(super) fn run(logic: &mut CycleLogic<'_, Mock>, k: u64) -> (f64, bool, CycleOutcome) {
    let mut cmd = ActuatorCommand::default();
    let o = logic.cycle(&sample(k), &mut cmd);
    assert_eq!(cmd.cycle, k);
    (cmd.torque_ref[0], cmd.status & COMMAND_FAULT != 0, o)
}

pub(super) fn torques(logic: &mut CycleLogic<'_, Mock>, ks: std::ops::Range<u64>) -> Vec<f64> {
    ks.map(|k| run(logic, k).0).collect()
}

pub(super) fn switch(id: u64, inst: Mock) -> RtChange<Mock> {
    RtChange::Switch { id, inst }
}

pub(super) fn params(id: u64, owner: u64, gain: f64, panic: bool) -> RtChange<Mock> {
    RtChange::Params {
        id,
        params: MockParams { owner, gain, panic },
    }
}
