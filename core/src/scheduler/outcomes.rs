//! The control thread's side of [`RtDone`]: free what the real-time thread retired, update the
//! plan, publish the event and answer the client that asked.

use super::control_thread::{ControlThread, Events, Origin, PendingChange, SCHEDULER};
use super::fault::FaultReason;
use super::handoff::{FaultOutcome, Retired, RtDone, RtRefusal};
use crate::control::{Answer, ChangeDone, ChangeOp, ControlEvent, Event, Refusal, respond};
use crate::incident::{Incident, IncidentKind};

/// Publishes `event` on `events` (so recordings have it); a full or peerless service drops it.
pub(super) fn publish(events: &Events, cycle: u64, event: &Event) {
    let _ = events.send_copy(ControlEvent::of(cycle, event));
}

/// Why the real-time thread refused a change, naming the controller where one is known.
pub(super) fn refusal_text(reason: RtRefusal, retired: &Retired) -> String {
    match (reason, retired) {
        (RtRefusal::StartFailed(_), Retired::Instance(i)) => format!(
            "controller '{}' failed to start: {}",
            i.plugin().name(),
            i.start_error()
        ),
        (RtRefusal::TakeoverFailed(r), Retired::Instance(i)) => format!(
            "fallback '{}' faulted taking over ({}): it is retired",
            i.plugin().name(),
            r.describe()
        ),
        (RtRefusal::Panicked, _) => "the controller panicked while taking the parameters".into(),
        (RtRefusal::WrongPlugin, _) => {
            "the active controller changed before the parameters could apply".into()
        }
        (RtRefusal::NoActive, _) => "no active controller".into(),
        (reason, _) => format!("{reason:?}"),
    }
}

impl ControlThread {
    /// Handles one outcome of the real-time thread.
    pub(super) fn done(&mut self, d: RtDone, events: &Events) {
        match d {
            RtDone::Applied { id, cycle, retired } => {
                drop(retired); // freed here, off the real-time thread
                if let Some(p) = self.pending.remove(&id) {
                    self.applied(p, cycle, events);
                }
            }
            RtDone::Refused {
                id,
                cycle,
                reason,
                retired,
            } => {
                let why = refusal_text(reason, &retired);
                if reason == RtRefusal::Panicked {
                    self.params_panic = Some(cycle);
                }
                drop(retired);
                self.setup.plan.refused();
                if let Some(book) = &mut self.tasks {
                    book.refused();
                }
                self.report.refused += 1;
                self.report.incidents.push(Incident::new(
                    cycle,
                    IncidentKind::Refused,
                    SCHEDULER,
                    &why,
                ));
                publish(
                    events,
                    cycle,
                    &Event::Refused {
                        reason: why.clone(),
                    },
                );
                if let Some(PendingChange {
                    origin: Origin::Client(req, _),
                    ..
                }) = self.pending.remove(&id)
                {
                    let r = Refusal {
                        error: why,
                        cycle: Some(cycle),
                    };
                    respond(req, &Answer::Refused(r));
                }
            }
            RtDone::Fault {
                reason,
                cycle,
                retired,
                outcome,
                fallback_armed,
            } => {
                let text = self.fault_text(reason, cycle, &retired, outcome);
                self.fault(cycle, text, outcome, fallback_armed, events);
                drop(retired); // freed here, off the real-time thread
            }
        }
    }

    fn applied(&mut self, p: PendingChange, cycle: u64, events: &Events) {
        let mut task = None;
        let done = if let Some(u) = p.task {
            // One task of a graph: a swap if its plug-in changed, else a parameter change.
            let swapped = u.swap;
            task = Some(u.cfg.name.clone());
            let (plugin, params) = (u.plugin.name().to_string(), u.cfg.params.clone());
            if swapped {
                self.report.swaps += 1;
            } else {
                self.report.param_changes += 1;
            }
            if let Some(book) = &mut self.tasks {
                book.applied(u);
            }
            let op = if swapped {
                ChangeOp::Switch
            } else {
                ChangeOp::Set
            };
            (op, plugin, params)
        } else if let Some(meta) = p.switch_to {
            self.report.swaps += 1;
            let (plugin, params) = (meta.name.clone(), meta.params.clone());
            self.setup.plan.switched(meta, cycle);
            (ChangeOp::Switch, plugin, params)
        } else {
            let merged = p.set.unwrap_or_default();
            self.report.param_changes += 1;
            self.setup.plan.set_applied(merged.clone());
            (ChangeOp::Set, self.setup.plan.active.name.clone(), merged)
        };
        let (op, plugin, params) = done;
        let event = match op {
            ChangeOp::Switch => Event::Switch {
                plugin: plugin.clone(),
                params: params.clone(),
                task,
            },
            ChangeOp::Set => Event::Set {
                plugin: plugin.clone(),
                params: params.clone(),
                task,
            },
        };
        publish(events, cycle, &event);
        if let Origin::Client(req, asked) = p.origin {
            self.report.latency_cycles.push(cycle.saturating_sub(asked));
            let d = ChangeDone {
                op,
                plugin,
                params,
                active_cycle: cycle,
                requested_cycle: Some(asked),
            };
            respond(req, &Answer::Done(d));
        }
    }

    /// What faulted, why, and what the cycle got instead, naming the plug-ins.
    fn fault_text(
        &mut self,
        reason: FaultReason,
        cycle: u64,
        retired: &Retired,
        outcome: FaultOutcome,
    ) -> String {
        let (mut msg, name) = match retired {
            Retired::Instance(i) => (i.last_error(), i.plugin().name().to_string()),
            _ => (String::new(), self.setup.plan.active.name.clone()),
        };
        if self.params_panic.take() == Some(cycle) {
            msg = "it panicked in swap_params while taking new parameters".into();
        }
        let what = if reason.retires_at_once() {
            format!("{} in controller '{name}': {msg}", reason.describe())
        } else {
            format!("controller '{name}': {}", reason.describe())
        };
        let then = match (outcome, &self.setup.plan.fallback) {
            (FaultOutcome::Fallback, Some(f)) => format!("fallback '{}' took over", f.name),
            (FaultOutcome::Kept, _) => "zero torque for this cycle, the controller stays".into(),
            _ => "retired, zero torque until a controller is switched in".into(),
        };
        format!("{what}; {then}")
    }

    /// Records, publishes and applies to the plan a fault described by `text`.
    fn fault(
        &mut self,
        cycle: u64,
        text: String,
        outcome: FaultOutcome,
        fallback_armed: bool,
        events: &Events,
    ) {
        if self.report.first_fault.is_none() {
            self.report.first_fault = Some((cycle, text.clone()));
        }
        let fallback = outcome == FaultOutcome::Fallback;
        let incidents = &mut self.report.incidents;
        incidents.push(Incident::new(
            cycle,
            IncidentKind::ControllerFault,
            SCHEDULER,
            &text,
        ));
        if let (true, Some(f)) = (fallback, &self.setup.plan.fallback) {
            let detail = format!(
                "fallback '{}' took over from '{}'",
                f.name, self.setup.plan.active.name
            );
            incidents.push(Incident::new(
                cycle,
                IncidentKind::Fallback,
                SCHEDULER,
                detail,
            ));
        }
        publish(
            events,
            cycle,
            &Event::Fault {
                error: text,
                fallback,
            },
        );
        self.setup.plan.faulted(outcome, fallback_armed, cycle);
        if outcome != FaultOutcome::Kept {
            // The graph is gone (the fallback or zero torque took over): no task to address.
            self.tasks = None;
        }
    }
}
