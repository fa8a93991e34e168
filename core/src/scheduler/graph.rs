//! A controller graph on the real-time thread: tasks (plug-in instances) connected by signal
//! slots, stepped in a fixed order every cycle, and itself a [`Step`], so the per-cycle logic
//! (swaps, faults, fallback, blend) treats a graph like one controller.
//!
//! Per cycle `k`, for each task in [`crate::config::GraphPlan::order`] that is due
//! (`k mod every == phase`): its inputs are copied from their slots into the task's own
//! arrays, it steps into its own command (the context points at those arrays), and its
//! outputs are copied to their slots. A task that is not due keeps its outputs and its
//! command: they are held. The graph's command is the torque task's command (or the torque
//! signal), with the diagnostic slots the torque task left empty (NaN) taken from the other
//! tasks in order. The host signal `last_torque` is the torque the graph commanded in the
//! previous cycle.
//!
//! One task can be replaced or given new parameters at a cycle boundary ([`GraphChange`],
//! carried as the graph's parameters through the hand-off): the new task starts bumplessly
//! from the recent samples and the last command, every other task keeps its state.
//!
//! Real-time path: fixed arrays and indexing only; nothing allocates.

use super::handoff::Step;
use crate::config::{MAX_SIGNALS_SLOTS, TaskSlots, TorqueSource};
use crate::loader::StepFault;
use crate::sample::{ActuatorCommand, DIAG_SLOTS, MAX_JOINTS, SensorSample};
use crate::signals::{MAX_PORTS, Signal};

/// One task: a controller, its slots, its rate and what it holds between runs.
pub struct Task<C> {
    /// The controller.
    pub ctrl: C,
    slots: TaskSlots,
    every: u64,
    phase: u64,
    // Its last command and outputs, held between its runs.
    cmd: ActuatorCommand,
    ins: [Signal; MAX_PORTS],
    outs: [Signal; MAX_PORTS],
}

impl<C> Task<C> {
    /// A task running `ctrl` with `slots` on the base cycles `k mod every == phase`.
    pub fn new(ctrl: C, slots: TaskSlots, every: u32, phase: u32) -> Self {
        Self {
            ctrl,
            slots,
            every: every.max(1) as u64,
            phase: phase as u64,
            cmd: ActuatorCommand::answering(&SensorSample::default()),
            ins: [[0.0; MAX_JOINTS]; MAX_PORTS],
            outs: [[0.0; MAX_JOINTS]; MAX_PORTS],
        }
    }

    /// Its slots.
    pub fn slots(&self) -> &TaskSlots {
        &self.slots
    }
}

/// A change of one task, applied at a cycle boundary; after it, it holds what was replaced.
pub enum GraphChange<C: Step> {
    /// New parameters for task `task`.
    Params {
        /// Task index (config order).
        task: usize,
        /// The parameters (then the old ones).
        params: C::Params,
    },
    /// A new controller for task `task`, started bumplessly when applied.
    Swap {
        /// Task index (config order).
        task: usize,
        /// The controller (then the old one).
        inst: C,
    },
}

/// The graph: tasks, their order, the signal slots and where the torque comes from.
pub struct Graph<C> {
    tasks: Vec<Task<C>>,
    order: [u8; crate::config::graph::MAX_TASKS],
    torque: TorqueSource,
    // Slot i holds signal i; the last one is the sink of unconnected outputs.
    signals: [Signal; MAX_SIGNALS_SLOTS],
    last_torque: Signal,
    faulted: usize,
}

impl<C: Step> Graph<C> {
    /// A graph of `tasks` (config order) run in `order`, its torque from `torque`.
    pub fn new(tasks: Vec<Task<C>>, order: &[usize], torque: TorqueSource) -> Self {
        assert!(
            !tasks.is_empty()
                && order.len() == tasks.len()
                && tasks.len() <= crate::config::graph::MAX_TASKS
        );
        let mut o = [0u8; crate::config::graph::MAX_TASKS];
        for (d, &s) in o.iter_mut().zip(order) {
            *d = s as u8;
        }
        Self {
            tasks,
            order: o,
            torque,
            signals: [[0.0; MAX_JOINTS]; MAX_SIGNALS_SLOTS],
            last_torque: [0.0; MAX_JOINTS],
            faulted: 0,
        }
    }

    /// A graph of the one controller `ctrl` (a plain `controller:`): its command is the
    /// graph's, unchanged.
    pub fn single(ctrl: C) -> Self {
        Self::new(
            vec![Task::new(ctrl, TaskSlots::default(), 1, 0)],
            &[0],
            TorqueSource::Task(0),
        )
    }

    /// The tasks, in config order.
    pub fn tasks(&self) -> &[Task<C>] {
        &self.tasks
    }

    /// The tasks, mutable (off the real-time path: first starts).
    pub fn tasks_mut(&mut self) -> &mut [Task<C>] {
        &mut self.tasks
    }

    /// The task whose command carries the torque (for a torque signal: the last to run).
    pub fn torque_task(&self) -> &C {
        let t = match self.torque {
            TorqueSource::Task(t) => t,
            TorqueSource::Signal(_) => self.order[self.tasks.len() - 1] as usize,
        };
        &self.tasks[t].ctrl
    }

    /// Index of the task whose step failed last.
    pub fn faulted_task(&self) -> usize {
        self.faulted
    }

    /// The current value of signal slot `slot`.
    pub fn signal(&self, slot: usize) -> &Signal {
        &self.signals[slot]
    }

    /// Every signal slot (the last one is the sink).
    pub fn signals(&self) -> &[Signal; MAX_SIGNALS_SLOTS] {
        &self.signals
    }

    fn step_task(&mut self, i: usize, input: &SensorSample) -> Result<(), StepFault> {
        let signals = &mut self.signals;
        let t = &mut self.tasks[i];
        let (ni, no) = (t.slots.input_count, t.slots.output_count);
        for p in 0..ni {
            t.ins[p] = signals[t.slots.inputs[p] as usize];
        }
        t.cmd = ActuatorCommand::answering(input);
        t.ctrl
            .step_io(input, &mut t.cmd, &t.ins[..ni], &mut t.outs[..no])?;
        for p in 0..no {
            signals[t.slots.outputs[p] as usize] = t.outs[p];
        }
        Ok(())
    }

    /// The graph's command from the tasks' (held) commands.
    fn compose(&self, input: &SensorSample, out: &mut ActuatorCommand) {
        let torque_task = match self.torque {
            TorqueSource::Task(t) => {
                *out = self.tasks[t].cmd;
                out.cycle = input.cycle;
                out.joint_count = input.joint_count;
                Some(t)
            }
            TorqueSource::Signal(s) => {
                out.torque_ref = self.signals[s];
                out.controller_id = self.torque_task_id();
                None
            }
        };
        if self.tasks.len() == 1 {
            return;
        }
        let joints = (input.joint_count as usize).min(MAX_JOINTS);
        for &i in &self.order[..self.tasks.len()] {
            if Some(i as usize) == torque_task {
                continue;
            }
            let c = &self.tasks[i as usize].cmd;
            for j in 0..joints {
                for d in 0..DIAG_SLOTS {
                    if out.diag[j][d].is_nan() {
                        out.diag[j][d] = c.diag[j][d];
                    }
                }
            }
        }
    }

    fn torque_task_id(&self) -> u64 {
        let last = self.order[self.tasks.len() - 1] as usize;
        self.tasks[last].cmd.controller_id
    }
}

impl<C: Step> Step for Graph<C> {
    type Params = GraphChange<C>;

    /// Steps every due task in order, then composes the command. Real-time safe.
    fn step(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), StepFault> {
        self.signals[0] = self.last_torque;
        let k = input.cycle;
        for n in 0..self.tasks.len() {
            let i = self.order[n] as usize;
            let t = &self.tasks[i];
            if k % t.every != t.phase {
                continue;
            }
            if let Err(f) = self.step_task(i, input) {
                self.faulted = i;
                return Err(f);
            }
        }
        self.compose(input, out);
        self.last_torque = out.torque_ref;
        Ok(())
    }

    /// Starts every task bumplessly; `last_torque` continues from the last command.
    fn start_rt(
        &mut self,
        history: &[SensorSample],
        last_command: &ActuatorCommand,
    ) -> Result<(), StepFault> {
        self.last_torque = last_command.torque_ref;
        for (i, t) in self.tasks.iter_mut().enumerate() {
            if let Err(f) = t.ctrl.start_rt(history, last_command) {
                self.faulted = i;
                return Err(f);
            }
        }
        Ok(())
    }

    fn swap_params(&mut self, change: &mut GraphChange<C>) -> Result<(), StepFault> {
        self.swap_params_at(change, &[], &ActuatorCommand::default())
    }

    /// Applies a change of one task; a swapped-in task starts from `history` and
    /// `last_command` (a failed start leaves the old task in place: [`StepFault::Error`]).
    fn swap_params_at(
        &mut self,
        change: &mut GraphChange<C>,
        history: &[SensorSample],
        last_command: &ActuatorCommand,
    ) -> Result<(), StepFault> {
        match change {
            GraphChange::Params { task, params } => match self.tasks.get_mut(*task) {
                Some(t) => t.ctrl.swap_params(params),
                None => Err(StepFault::Error),
            },
            GraphChange::Swap { task, inst } => {
                let Some(t) = self.tasks.get_mut(*task) else {
                    return Err(StepFault::Error);
                };
                inst.start_rt(history, last_command)
                    .map_err(|_| StepFault::Error)?;
                std::mem::swap(&mut t.ctrl, inst);
                Ok(())
            }
        }
    }
}

impl Graph<crate::loader::ControllerInstance> {
    /// The plug-in of the torque task (what "the controller" of a graph is called).
    pub fn plugin(&self) -> &std::sync::Arc<crate::loader::Plugin> {
        self.torque_task().plugin()
    }

    /// Message of the last failed step, naming the task when there are several (allocates:
    /// call off the real-time path).
    pub fn last_error(&self) -> String {
        self.task_message(self.tasks[self.faulted].ctrl.last_error())
    }

    /// Message of the last failed start (allocates: off the real-time path).
    pub fn start_error(&self) -> String {
        self.task_message(self.tasks[self.faulted].ctrl.start_error())
    }

    fn task_message(&self, msg: String) -> String {
        if self.tasks.len() == 1 {
            msg
        } else {
            let c = &self.tasks[self.faulted].ctrl;
            format!("task {} ({}): {msg}", self.faulted, c.plugin().name())
        }
    }
}
