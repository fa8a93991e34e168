//! The per-cycle logic: what happens between taking a sample and publishing its command.
//!
//! At a cycle boundary at most one due change is applied (a scheduled change at its cycle
//! first, else the next immediate one): a swap starts the new controller bumplessly from the
//! recent samples and the last command and blends from the old output; a parameter change is
//! swapped into the active controller. Then the active controller steps. A fault (error or
//! panic in `step`, or a panic in `swap_params`) retires the controller; the configured
//! fallback, if any is left, is started and takes over, else the loop commands zero torque,
//! flagged [`COMMAND_FAULT`], until a controller is switched in. Every outcome goes back to the
//! control thread as an [`RtDone`] carrying what was replaced, to be freed there.
//!
//! Real-time path: no allocation, no locks, no syscalls; the only shared state is the
//! lock-free [`Handoff`].

use super::blend::Blend;
use super::handoff::{Handoff, Retired, RtChange, RtDone, RtRefusal, Step};
use crate::abi::HISTORY;
use crate::loader::StepFault;
use crate::sample::{ActuatorCommand, COMMAND_FAULT, SensorSample};

/// What one cycle did, for the loop's statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleOutcome {
    /// A change (swap or parameters) was taken from the queues, applied or refused.
    pub changed: bool,
    /// The active controller faulted in this cycle.
    pub fault: bool,
}

/// The controllers and the state the per-cycle logic keeps between cycles.
pub struct CycleLogic<'h, C: Step> {
    handoff: &'h Handoff<C>,
    active: Option<C>,
    fallback: Option<C>,
    // A scheduled change popped early, waiting for its cycle.
    due: Option<(u64, RtChange<C>)>,
    // Recent samples, oldest first, for bumpless starts.
    history: [SensorSample; HISTORY],
    hist_len: usize,
    last_cmd: ActuatorCommand,
    blend: Blend,
    faults: u64,
}

impl<'h, C: Step> CycleLogic<'h, C> {
    /// Starts with `active` (already started) and an optional `fallback` (created, not
    /// started); swaps blend over `blend_cycles` cycles.
    pub fn new(handoff: &'h Handoff<C>, active: C, fallback: Option<C>, blend_cycles: u32) -> Self {
        Self {
            handoff,
            active: Some(active),
            fallback,
            due: None,
            history: [SensorSample::default(); HISTORY],
            hist_len: 0,
            last_cmd: ActuatorCommand::default(),
            blend: Blend::new(blend_cycles),
            faults: 0,
        }
    }

    /// The active controller (none after a fault without fallback).
    pub fn active(&self) -> Option<&C> {
        self.active.as_ref()
    }

    /// Cycles run faulted so far: the cycle of each fault plus every zero-torque cycle.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// Whether a blend is running.
    pub fn blending(&self) -> bool {
        self.blend.running()
    }

    /// Computes the command for `s` into `cmd`. Real-time safe: no allocation.
    pub fn cycle(&mut self, s: &SensorSample, cmd: &mut ActuatorCommand) -> CycleOutcome {
        let k = s.cycle;
        let change = self.next_change(k);
        let changed = change.is_some();
        let mut outgoing: Option<(u64, C)> = None;
        let mut fault = None;
        match change {
            Some(RtChange::Switch { id, inst }) => outgoing = self.switch_in(id, inst, k),
            Some(RtChange::Params { id, params }) => fault = self.swap_params(id, params, k),
            None => {}
        }
        *cmd = ActuatorCommand::answering(s);
        // The old controller's output of this cycle is the blend's starting point; if it fails,
        // the last command (which already includes any running blend) is.
        let mut u_old = self.last_cmd.torque_ref;
        let mut old_ok = false;
        let swapped = outgoing.is_some();
        if let Some((id, mut old)) = outgoing {
            let mut tmp = ActuatorCommand::answering(s);
            if old.step(s, &mut tmp).is_ok() {
                u_old = tmp.torque_ref;
                old_ok = true;
            }
            // Reported before a possible fault of the new controller below, so the control
            // thread sees the swap first.
            self.report(RtDone::Applied {
                id,
                cycle: k,
                retired: Retired::Instance(old),
            });
        }
        if fault.is_none() {
            fault = self.step_active(s, cmd);
        }
        if let Some(f) = fault {
            self.fault(f, s, cmd);
        } else if swapped {
            // A swap during a running blend continues what was actually commanded.
            if old_ok {
                self.blend.add_remaining(&mut u_old);
            }
            self.blend.begin(&u_old, cmd);
        }
        self.blend.apply(cmd);
        self.remember(s, cmd);
        CycleOutcome {
            changed,
            fault: fault.is_some(),
        }
    }

    /// At most one change: a scheduled one whose cycle has come first, else an immediate one.
    fn next_change(&mut self, k: u64) -> Option<RtChange<C>> {
        if self.due.is_none() {
            self.due = self.handoff.scheduled.pop();
        }
        if self.due.as_ref().is_some_and(|(c, _)| *c <= k) {
            self.due.take().map(|(_, ch)| ch)
        } else {
            self.handoff.immediate.pop()
        }
    }

    fn recent(&self) -> &[SensorSample] {
        &self.history[HISTORY - self.hist_len..]
    }

    /// Starts `inst` and makes it active; returns the controller it replaced.
    fn switch_in(&mut self, id: u64, mut inst: C, k: u64) -> Option<(u64, C)> {
        if let Err(f) = inst.start_rt(self.recent(), &self.last_cmd) {
            self.report(RtDone::Refused {
                id,
                cycle: k,
                reason: RtRefusal::StartFailed(f),
                retired: Retired::Instance(inst),
            });
            return None;
        }
        match self.active.replace(inst) {
            Some(old) => Some((id, old)),
            None => {
                self.report(RtDone::Applied {
                    id,
                    cycle: k,
                    retired: Retired::Nothing,
                });
                None
            }
        }
    }

    /// Swaps `params` into the active controller; a panic there is a fault of this cycle.
    fn swap_params(&mut self, id: u64, mut params: C::Params, k: u64) -> Option<StepFault> {
        let r = match self.active.as_mut() {
            Some(a) => a.swap_params(&mut params).map_err(|f| match f {
                StepFault::Error => RtRefusal::WrongPlugin,
                StepFault::Panic => RtRefusal::Panicked,
            }),
            None => Err(RtRefusal::NoActive),
        };
        let retired = Retired::Params(params);
        match r {
            Ok(()) => self.report(RtDone::Applied {
                id,
                cycle: k,
                retired,
            }),
            Err(reason) => self.report(RtDone::Refused {
                id,
                cycle: k,
                reason,
                retired,
            }),
        }
        (r == Err(RtRefusal::Panicked)).then_some(StepFault::Panic)
    }

    /// Steps the active controller; without one, commands zero torque flagged as faulted.
    fn step_active(&mut self, s: &SensorSample, cmd: &mut ActuatorCommand) -> Option<StepFault> {
        match self.active.as_mut() {
            Some(a) => a.step(s, cmd).err(),
            None => {
                cmd.status |= COMMAND_FAULT;
                self.faults += 1;
                self.blend.stop();
                None
            }
        }
    }

    /// Retires the faulted controller; the fallback takes over if it starts and steps.
    fn fault(&mut self, f: StepFault, s: &SensorSample, cmd: &mut ActuatorCommand) {
        let k = s.cycle;
        self.faults += 1;
        let faulted = self.active.take();
        *cmd = ActuatorCommand::answering(s);
        let mut took_over = false;
        if let Some(mut fb) = self.fallback.take() {
            if fb.start_rt(self.recent(), &self.last_cmd).is_ok() && fb.step(s, cmd).is_ok() {
                self.active = Some(fb);
                took_over = true;
            } else {
                *cmd = ActuatorCommand::answering(s);
                // Freed on the control thread, like every retired instance.
                self.report(RtDone::Refused {
                    id: 0,
                    cycle: k,
                    reason: RtRefusal::StartFailed(StepFault::Error),
                    retired: Retired::Instance(fb),
                });
            }
        }
        if !took_over {
            // Safe fallback: zero torque, flagged, until a controller is switched in.
            cmd.status |= COMMAND_FAULT;
            self.blend.stop();
        }
        self.report(RtDone::Fault {
            kind: f,
            cycle: k,
            retired: faulted.map_or(Retired::Nothing, Retired::Instance),
            fallback: took_over,
        });
        if took_over {
            let u_old = self.last_cmd.torque_ref;
            self.blend.begin(&u_old, cmd);
        }
    }

    /// Restarts the active controller bumplessly from `s`, the first sample of a driver that
    /// came back: the history before the loss is dropped (it belongs to the old plant), the
    /// controller primes its filters from `s` and the last command, no blend runs.
    /// Real-time safe: no allocation.
    pub fn resume(&mut self, s: &SensorSample) {
        self.history = [*s; HISTORY];
        self.hist_len = 1;
        self.blend.stop();
        let (last, history) = (self.last_cmd, self.history);
        if let Some(a) = self.active.as_mut()
            && a.start_rt(&history[HISTORY - 1..], &last).is_err()
        {
            // Counted as a fault; the controller still steps, its own faults are handled there.
            self.faults += 1;
        }
    }

    fn report(&self, done: RtDone<C>) {
        // A full queue drops the outcome here (see `Handoff::done`).
        let _ = self.handoff.done.push(done);
    }

    fn remember(&mut self, s: &SensorSample, cmd: &ActuatorCommand) {
        self.history.copy_within(1.., 0);
        self.history[HISTORY - 1] = *s;
        self.hist_len = (self.hist_len + 1).min(HISTORY);
        self.last_cmd = *cmd;
    }
}
