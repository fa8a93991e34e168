//! A mock controller and helpers to run and inspect the per-cycle logic.

use crate::loader::StepFault;
use crate::sample::{ActuatorCommand, COMMAND_FAULT, SensorSample};
use crate::scheduler::cycle::{CycleLogic, CycleOutcome};
use crate::scheduler::handoff::{Handoff, Retired, RtChange, RtDone, RtRefusal, Step};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Commands a constant torque `gain`; fails or panics at a given cycle.
pub(super) struct Mock {
    pub(super) id: u64,
    pub(super) gain: f64,
    pub(super) fail_at: Option<(u64, StepFault)>,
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
            Some((k, f)) if k == s.cycle => {
                out.torque_ref[0] = 999.0;
                Err(f)
            }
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
        Mock {
            fail_at: Some((k, f)),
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
    Fault(StepFault, u64, Ret, bool),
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
                kind,
                cycle,
                retired,
                fallback,
            } => Seen::Fault(kind, cycle, ret(retired), fallback),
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
