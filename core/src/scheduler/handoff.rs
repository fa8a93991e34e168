//! The lock-free hand-off between the control thread and the real-time thread.
//!
//! Loading a library, creating and validating a controller, and parsing parameters all happen
//! on the control thread. The real-time thread only pops a ready [`RtChange`] at a cycle
//! boundary and pushes back an [`RtDone`] carrying whatever it replaced ([`Retired`]), so old
//! instances and parameter objects are freed off the real-time thread too.
//!
//! The types are generic over [`Step`], the part of a controller the real-time thread uses, so
//! the per-cycle logic can be tested with a mock controller instead of a plug-in file.

use super::fault::FaultReason;
use crate::loader::{ControllerInstance, PreparedParams, StepFault};
use crate::sample::{ActuatorCommand, SensorSample};
use crate::signals::Signal;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64};

/// What the real-time thread does with a controller. Every method is real-time safe: no
/// allocation, no locks.
pub trait Step: Send {
    /// Prepared parameters it can swap in.
    type Params: Send;
    /// One control step.
    fn step(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), StepFault>;
    /// Bumpless start from the recent samples (oldest first) and the last command.
    fn start_rt(
        &mut self,
        history: &[SensorSample],
        last_command: &ActuatorCommand,
    ) -> Result<(), StepFault>;
    /// Swaps `params` in (they then hold the old ones). [`StepFault::Error`]: they belong to
    /// another plug-in; [`StepFault::Panic`]: the controller panicked taking them.
    fn swap_params(&mut self, params: &mut Self::Params) -> Result<(), StepFault>;
    /// One step of a graph task with its signal values (declared port order); the default
    /// ignores them.
    #[inline]
    fn step_io(
        &mut self,
        input: &SensorSample,
        out: &mut ActuatorCommand,
        _inputs: &[Signal],
        _outputs: &mut [Signal],
    ) -> Result<(), StepFault> {
        self.step(input, out)
    }
    /// [`Step::swap_params`] with the recent samples and the last command at hand, for a
    /// change that starts something bumplessly (a graph swapping one task). The default
    /// ignores them.
    #[inline]
    fn swap_params_at(
        &mut self,
        params: &mut Self::Params,
        _history: &[SensorSample],
        _last_command: &ActuatorCommand,
    ) -> Result<(), StepFault> {
        self.swap_params(params)
    }
}

impl Step for ControllerInstance {
    type Params = PreparedParams;
    #[inline]
    fn step(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), StepFault> {
        ControllerInstance::step(self, input, out)
    }
    #[inline]
    fn start_rt(
        &mut self,
        history: &[SensorSample],
        last_command: &ActuatorCommand,
    ) -> Result<(), StepFault> {
        ControllerInstance::start_rt(self, history, last_command)
    }
    #[inline]
    fn swap_params(&mut self, params: &mut PreparedParams) -> Result<(), StepFault> {
        ControllerInstance::swap_params(self, params)
    }
    #[inline]
    fn step_io(
        &mut self,
        input: &SensorSample,
        out: &mut ActuatorCommand,
        inputs: &[Signal],
        outputs: &mut [Signal],
    ) -> Result<(), StepFault> {
        ControllerInstance::step_io(self, input, out, inputs, outputs)
    }
}

/// What the scheduler runs: a controller graph of plug-in instances (a plain `controller:`
/// is a graph of one task).
pub type RtController = super::graph::Graph<ControllerInstance>;

/// A change handed to the real-time thread, ready to apply.
pub enum RtChange<C: Step = RtController> {
    /// Swap in a created (not yet started) controller.
    Switch {
        /// Request id.
        id: u64,
        /// The new controller.
        inst: C,
    },
    /// Swap parsed parameters into the active controller.
    Params {
        /// Request id.
        id: u64,
        /// The new parameters.
        params: C::Params,
    },
}

/// Something the real-time thread gives back, to be freed off it.
pub enum Retired<C: Step = RtController> {
    /// Nothing.
    Nothing,
    /// A controller taken out of service.
    Instance(C),
    /// Parameters swapped out (the old ones) or refused.
    Params(C::Params),
}

/// Why the real-time thread could not apply a change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RtRefusal {
    /// The new controller's bumpless start failed (or the fallback's, with request id 0).
    StartFailed(StepFault),
    /// The fallback started but its first step faulted (request id 0); it is retired.
    TakeoverFailed(FaultReason),
    /// Parameters belong to another plug-in than the active one (it changed meanwhile).
    WrongPlugin,
    /// No controller is active (after a fault without fallback).
    NoActive,
    /// The controller panicked in `swap_params`; an [`RtDone::Fault`] retiring it follows.
    Panicked,
}

/// Outcome of an [`RtChange`] or a fault, reported by the real-time thread.
pub enum RtDone<C: Step = RtController> {
    /// Applied from the start of `cycle`.
    Applied {
        /// Request id.
        id: u64,
        /// First cycle it affected.
        cycle: u64,
        /// What it replaced.
        retired: Retired<C>,
    },
    /// Not applied.
    Refused {
        /// Request id.
        id: u64,
        /// Cycle of the attempt.
        cycle: u64,
        /// Why.
        reason: RtRefusal,
        /// The change itself, returned.
        retired: Retired<C>,
    },
    /// The active controller faulted in `cycle`; that cycle got a safe output.
    Fault {
        /// What was wrong.
        reason: FaultReason,
        /// Cycle.
        cycle: u64,
        /// The faulted controller if it was taken out of service (else it stays active).
        retired: Retired<C>,
        /// What commanded the cycle and what happens next.
        outcome: FaultOutcome,
        /// Whether a fallback is still armed (standing by or active) after this.
        fallback_armed: bool,
    },
}

/// What a fault led to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultOutcome {
    /// The fallback took over in the same cycle; the faulted controller is retired.
    Fallback,
    /// Zero torque for this cycle; the faulted controller stays active (below the retire rule).
    Kept,
    /// Zero torque from this cycle until a controller is switched in; the faulted one is retired.
    Retired,
}

/// Capacity of each queue towards the real-time thread.
pub const CHANGE_QUEUE: usize = 64;
/// Capacity of the queue of outcomes back to the control thread.
pub const DONE_QUEUE: usize = 1024;

/// Lock-free queues between the control thread and the real-time thread.
pub struct Handoff<C: Step = RtController> {
    /// Changes to apply at the next cycle boundary.
    pub immediate: crossbeam_queue::ArrayQueue<RtChange<C>>,
    /// Changes to apply at a given cycle, in cycle order.
    pub scheduled: crossbeam_queue::ArrayQueue<(u64, RtChange<C>)>,
    /// Outcomes back to the control thread. When it is full the real-time thread leaks the
    /// outcome (freeing what it carries there would run the plug-in's `stop` and `destroy` and
    /// free memory on the loop) and counts it in `lost`: the control thread drains the queue
    /// every 1 ms at most, so that takes over a thousand changes and faults within that time.
    pub done: crossbeam_queue::ArrayQueue<RtDone<C>>,
    /// Outcomes the full `done` queue did not take (leaked, see there).
    pub lost: AtomicU64,
}

impl<C: Step> Default for Handoff<C> {
    fn default() -> Self {
        Self {
            immediate: crossbeam_queue::ArrayQueue::new(CHANGE_QUEUE),
            scheduled: crossbeam_queue::ArrayQueue::new(CHANGE_QUEUE),
            done: crossbeam_queue::ArrayQueue::new(DONE_QUEUE),
            lost: AtomicU64::new(0),
        }
    }
}

/// The refusal text of a change the full queue did not take.
pub const BUSY: &str = "busy: too many changes in flight";

impl<C: Step> Handoff<C> {
    /// Queues `change` for the next cycle boundary; when the queue is full the change is freed
    /// here (on the calling, non-real-time thread) and the refusal reason returned.
    pub fn offer(&self, change: RtChange<C>) -> Result<(), &'static str> {
        self.immediate.push(change).map_err(|refused| {
            drop(refused);
            BUSY
        })
    }
}

/// Loop state the real-time thread publishes with relaxed atomic stores every cycle.
///
/// Cache-padded (128-byte aligned, like `crossbeam_utils::CachePadded` on x86_64, which
/// prefetches lines in pairs): the counters the real-time thread writes every cycle share
/// their lines with nothing else — not the `Arc`'s reference counts, not a neighbouring
/// allocation — so the only other core touching them is the control thread's reader.
#[derive(Default)]
#[repr(C, align(128))]
pub struct LiveStatus {
    /// Cycles completed.
    pub cycles: AtomicU64,
    /// Cycle index of the last sample.
    pub cycle: AtomicU64,
    /// Cycle of the last sample in the driver's own numbering (a restarted driver counts
    /// from 0 again), for the launcher's progress view.
    pub driver_cycle: AtomicU64,
    /// Missed deadlines.
    pub missed: AtomicU64,
    /// Controller faults (each fault once, not the zero-torque cycles after it).
    pub faults: AtomicU64,
    /// Worst compute time of an ordinary cycle [ns].
    pub max_compute_ns: AtomicU64,
    /// Worst compute time of a cycle that applied a change [ns].
    pub max_change_compute_ns: AtomicU64,
    /// Set when the loop has ended.
    pub finished: AtomicBool,
    /// Thread id of the control thread (0: none), for the loop to place it beside itself.
    pub control_tid: AtomicI32,
    /// The control thread, set before the loop starts: the loop wakes it as soon as it ends,
    /// so both threads tear down their iceoryx2 ports at once.
    pub control_thread: std::sync::OnceLock<std::thread::Thread>,
}

impl LiveStatus {
    /// Marks the loop as ended and wakes the control thread (off the real-time path).
    pub fn finish(&self) {
        self.finished
            .store(true, std::sync::atomic::Ordering::Release);
        if let Some(t) = self.control_thread.get() {
            t.unpark();
        }
    }
}
