//! The per-cycle logic: what happens between taking a sample and publishing its command.
//!
//! At a cycle boundary at most one due change is applied (a scheduled change at its cycle
//! first, else the next immediate one): a swap starts the new controller bumplessly from the
//! recent samples and the last command and blends from the old output; a parameter change is
//! swapped into the active controller. Then the active controller steps, checked by the
//! [`FaultPolicy`] (error, panic, non-finite or out-of-limit torque, over budget).
//!
//! A fault never reaches the output, and nothing blends from it: the same cycle gets a safe
//! output. If a fallback is armed and not itself the faulted controller, it is started
//! bumplessly and its output is sent at once, and the faulted controller is retired. Otherwise
//! the cycle gets zero torque flagged [`COMMAND_FAULT`], and the faulted controller stays
//! active unless the retire rule (see [`super::fault`]) retires it; then zero torque follows
//! until a controller is switched in. The fallback stays armed: when a switch replaces it as
//! the active controller it goes back to standing by, for the next fault. Every outcome goes
//! back to the control thread as an [`RtDone`] carrying what was replaced, to be freed there.
//!
//! Real-time path: no allocation, no locks, no syscalls but the clock (read around the step
//! when a time budget is set); the only shared state is the lock-free [`Handoff`].

use super::blend::Blend;
use super::fault::{FaultPolicy, FaultReason, Strikes};
use super::handoff::{FaultOutcome, Handoff, Retired, RtChange, RtDone, RtRefusal, Step};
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

/// A controller with its recent faults.
struct Slot<C> {
    ctrl: C,
    strikes: Strikes,
}

impl<C> Slot<C> {
    fn new(ctrl: C) -> Self {
        Self {
            ctrl,
            strikes: Strikes::default(),
        }
    }
}

/// The controllers and the state the per-cycle logic keeps between cycles.
pub struct CycleLogic<'h, C: Step> {
    handoff: &'h Handoff<C>,
    active: Option<Slot<C>>,
    // The active controller is the fallback (it goes back to standing by when replaced).
    active_is_fallback: bool,
    // The fallback standing by (none while it is active, or once retired).
    fallback: Option<Slot<C>>,
    // A scheduled change popped early, waiting for its cycle.
    due: Option<(u64, RtChange<C>)>,
    // Recent samples, oldest first, for bumpless starts.
    history: [SensorSample; HISTORY],
    hist_len: usize,
    last_cmd: ActuatorCommand,
    blend: Blend,
    policy: FaultPolicy,
    faults: u64,
}

impl<'h, C: Step> CycleLogic<'h, C> {
    /// Starts with `active` (already started) and an optional `fallback` (created, not
    /// started); swaps blend over `blend_cycles` cycles. Faults are checked with the default
    /// policy until [`Self::with_policy`].
    pub fn new(handoff: &'h Handoff<C>, active: C, fallback: Option<C>, blend_cycles: u32) -> Self {
        Self {
            handoff,
            active: Some(Slot::new(active)),
            active_is_fallback: false,
            fallback: fallback.map(Slot::new),
            due: None,
            history: [SensorSample::default(); HISTORY],
            hist_len: 0,
            last_cmd: ActuatorCommand::default(),
            blend: Blend::new(blend_cycles),
            policy: FaultPolicy::default(),
            faults: 0,
        }
    }

    /// The same logic checking steps with `policy`.
    pub fn with_policy(self, policy: FaultPolicy) -> Self {
        Self { policy, ..self }
    }

    /// The active controller (none after a fault that retired it with nothing to take over).
    pub fn active(&self) -> Option<&C> {
        self.active.as_ref().map(|a| &a.ctrl)
    }

    /// Whether a fallback is still armed: standing by, or active and not retired.
    pub fn fallback_armed(&self) -> bool {
        self.fallback.is_some() || self.active_is_fallback
    }

    /// Faults so far, each counted once (not the zero-torque cycles that follow one).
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
        let mut outgoing: Option<(u64, Slot<C>, bool)> = None;
        let mut fault = None;
        match change {
            Some(RtChange::Switch { id, inst }) => outgoing = self.switch_in(id, inst, k),
            Some(RtChange::Params { id, params }) => fault = self.swap_params(id, params, k),
            None => {}
        }
        *cmd = ActuatorCommand::answering(s);
        // The old controller's output of this cycle is the blend's starting point; if it
        // faults, the last command (which already includes any running blend) is.
        let mut u_old = self.last_cmd.torque_ref;
        let mut old_ok = false;
        let swapped = outgoing.is_some();
        if let Some((id, mut old, was_fallback)) = outgoing {
            let mut tmp = ActuatorCommand::answering(s);
            if self.policy.step(&mut old.ctrl, s, &mut tmp).is_ok() {
                u_old = tmp.torque_ref;
                old_ok = true;
            }
            // A replaced fallback stands by again; anything else is freed off this thread.
            let retired = if was_fallback {
                self.fallback = Some(old);
                Retired::Nothing
            } else {
                Retired::Instance(old.ctrl)
            };
            // Reported before a possible fault of the new controller below, so the control
            // thread sees the swap first.
            self.report(RtDone::Applied {
                id,
                cycle: k,
                retired,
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

    /// Starts `inst` and makes it active; returns the controller it replaced and whether that
    /// was the fallback.
    fn switch_in(&mut self, id: u64, mut inst: C, k: u64) -> Option<(u64, Slot<C>, bool)> {
        if let Err(f) = inst.start_rt(self.recent(), &self.last_cmd) {
            self.report(RtDone::Refused {
                id,
                cycle: k,
                reason: RtRefusal::StartFailed(f),
                retired: Retired::Instance(inst),
            });
            return None;
        }
        let was_fallback = std::mem::replace(&mut self.active_is_fallback, false);
        match self.active.replace(Slot::new(inst)) {
            Some(old) => Some((id, old, was_fallback)),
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
    fn swap_params(&mut self, id: u64, mut params: C::Params, k: u64) -> Option<FaultReason> {
        let history = &self.history[HISTORY - self.hist_len..];
        let r = match self.active.as_mut() {
            Some(a) => a
                .ctrl
                .swap_params_at(&mut params, history, &self.last_cmd)
                .map_err(|f| match f {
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
        (r == Err(RtRefusal::Panicked)).then_some(FaultReason::Panic)
    }

    /// Steps the active controller under the fault policy; without one, commands zero torque
    /// flagged as faulted.
    fn step_active(&mut self, s: &SensorSample, cmd: &mut ActuatorCommand) -> Option<FaultReason> {
        let policy = self.policy;
        match self.active.as_mut() {
            Some(a) => policy.step(&mut a.ctrl, s, cmd).err(),
            None => {
                cmd.status |= COMMAND_FAULT;
                self.blend.stop();
                None
            }
        }
    }

    /// Gives cycle `s` a safe output after a fault of the active controller: the fallback's
    /// (which then replaces it), else zero torque with the retire rule deciding its fate.
    fn fault(&mut self, reason: FaultReason, s: &SensorSample, cmd: &mut ActuatorCommand) {
        let k = s.cycle;
        self.faults += 1;
        // Nothing of the faulted output survives, and nothing blends from it.
        *cmd = ActuatorCommand::answering(s);
        self.blend.stop();
        let Some(mut slot) = self.active.take() else {
            return;
        };
        let was_fallback = std::mem::replace(&mut self.active_is_fallback, false);
        let took_over = !was_fallback && self.take_over(s, cmd);
        let (retired, outcome) = if took_over {
            (Retired::Instance(slot.ctrl), FaultOutcome::Fallback)
        } else if slot.strikes.strike(k, reason, &self.policy) {
            (Retired::Instance(slot.ctrl), FaultOutcome::Retired)
        } else {
            self.active = Some(slot);
            self.active_is_fallback = was_fallback;
            (Retired::Nothing, FaultOutcome::Kept)
        };
        if !took_over {
            *cmd = ActuatorCommand::answering(s);
            cmd.status |= COMMAND_FAULT;
        }
        self.report(RtDone::Fault {
            reason,
            cycle: k,
            retired,
            outcome,
            fallback_armed: self.fallback_armed(),
        });
    }

    /// Starts the standing-by fallback bumplessly and steps it for `s`; it becomes active if
    /// both succeed, else it is retired (reported as a refusal with request id 0).
    fn take_over(&mut self, s: &SensorSample, cmd: &mut ActuatorCommand) -> bool {
        let Some(mut fb) = self.fallback.take() else {
            return false;
        };
        let reason = match fb.ctrl.start_rt(self.recent(), &self.last_cmd) {
            Err(f) => RtRefusal::StartFailed(f),
            Ok(()) => match self.policy.step(&mut fb.ctrl, s, cmd) {
                Ok(()) => {
                    self.active = Some(fb);
                    self.active_is_fallback = true;
                    return true;
                }
                Err(r) => RtRefusal::TakeoverFailed(r),
            },
        };
        // Freed on the control thread, like every retired instance.
        self.report(RtDone::Refused {
            id: 0,
            cycle: s.cycle,
            reason,
            retired: Retired::Instance(fb.ctrl),
        });
        false
    }

    /// Restarts the active controller bumplessly from `s`, the first sample of a driver that
    /// came back: the history before the loss is dropped (it belongs to the old plant), the
    /// controller primes its filters from `s` and the last command, no blend runs.
    /// Real-time safe: no allocation.
    pub fn resume(&mut self, s: &SensorSample) {
        self.history = [*s; HISTORY];
        self.hist_len = 1;
        self.blend.stop();
        if let Some(a) = self.active.as_mut()
            && a.ctrl
                .start_rt(std::slice::from_ref(s), &self.last_cmd)
                .is_err()
        {
            // Counted as a fault; the controller still steps, its own faults are handled there.
            self.faults += 1;
        }
    }

    fn report(&self, done: RtDone<C>) {
        if let Err(lost) = self.handoff.done.push(done) {
            // Leaked, not freed here on the loop (see `Handoff::done`); reported at the end.
            std::mem::forget(lost);
            self.handoff
                .lost
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }

    fn remember(&mut self, s: &SensorSample, cmd: &ActuatorCommand) {
        self.history.copy_within(1.., 0);
        self.history[HISTORY - 1] = *s;
        self.hist_len = (self.hist_len + 1).min(HISTORY);
        self.last_cmd = *cmd;
    }
}
