//! One live controller object inside a plug-in, and the host's view of its steps.

use super::msg::MsgBuf;
use super::{Plugin, PluginError, PreparedParams};
use crate::abi::{ErrorBuf, STATUS_OK, STATUS_PANIC, StepContext};
use crate::sample::{ActuatorCommand, SensorSample};
use backdrive_sdk::signals::Signal;
use std::ffi::c_void;
use std::sync::Arc;

/// How a step failed. Carries no text so the real-time path need not allocate; fetch the
/// message with [`ControllerInstance::last_error`] off that path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepFault {
    /// The controller returned an error.
    Error,
    /// The controller panicked (caught inside the plug-in).
    Panic,
}

/// One live controller object inside a plug-in.
///
/// It builds the [`StepContext`] of every step itself, from the cycle of the last sample it
/// stepped (or the last history sample it was started with), so callers only pass samples.
pub struct ControllerInstance {
    pub(super) obj: *mut c_void,
    pub(super) id: u64,
    pub(super) period_s: f64,
    /// Cycle of the last sample this controller saw; `None` before its first.
    pub(super) last_cycle: Option<u64>,
    /// It runs on every `every`-th base cycle (a slow task of a graph); its period is
    /// `period_s` (already `every` base periods).
    pub(super) every: u64,
    // Preallocated so calls on the real-time thread need not allocate for a message.
    pub(super) msg: MsgBuf,
    // Declared after obj and dropped after Drop::drop destroyed it: keeps the library mapped.
    pub(super) plugin: Arc<Plugin>,
}

// SAFETY: Controller requires Send, so the object may move between threads; the host never
// shares it (all calls take &mut self).
unsafe impl Send for ControllerInstance {}

fn fault(st: i32) -> Result<(), StepFault> {
    match st {
        STATUS_OK => Ok(()),
        STATUS_PANIC => Err(StepFault::Panic),
        _ => Err(StepFault::Error),
    }
}

impl ControllerInstance {
    /// One control step. Real-time safe: no allocation, no locks, one indirect call; the
    /// context is a few integer and float operations on the stack.
    #[inline]
    pub fn step(
        &mut self,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), StepFault> {
        self.step_io(input, out, &[], &mut [])
    }

    /// One step of a graph task: `inputs` and `outputs` are its signal values in the order of
    /// its declared ports (host-owned arrays the context points at for the call). Real-time
    /// safe like [`Self::step`].
    #[inline]
    pub fn step_io(
        &mut self,
        input: &SensorSample,
        out: &mut ActuatorCommand,
        inputs: &[Signal],
        outputs: &mut [Signal],
    ) -> Result<(), StepFault> {
        // A task running every n-th cycle counts its own runs: cycle / n.
        let n = self.every;
        let mut ctx = StepContext::between(
            self.last_cycle.map(|c| c / n),
            input.cycle / n,
            self.period_s,
        );
        if !inputs.is_empty() {
            ctx.inputs = inputs.as_ptr().cast();
            ctx.input_count = inputs.len();
        }
        if !outputs.is_empty() {
            ctx.outputs = outputs.as_mut_ptr().cast();
            ctx.output_count = outputs.len();
        }
        self.last_cycle = Some(input.cycle);
        // SAFETY: obj is live and exclusively ours; ctx/input/out and the signal arrays are
        // valid and not aliased for the call.
        let st = unsafe { (self.plugin.vt().step)(self.obj, &ctx, input, out) };
        out.controller_id = self.id;
        fault(st)
    }

    /// Makes this a task that runs every `every`-th base cycle (created with `every` base
    /// periods as its period), so its context counts its own runs.
    pub fn set_every(&mut self, every: u64) {
        self.every = every.max(1);
    }

    /// Bumpless start on the real-time thread: no allocation; on failure the message is kept
    /// for [`Self::start_error`].
    #[inline]
    pub fn start_rt(
        &mut self,
        history: &[SensorSample],
        last_command: &ActuatorCommand,
    ) -> Result<(), StepFault> {
        self.last_cycle = history.last().map(|s| s.cycle);
        let eb: *mut ErrorBuf = self.msg.eb();
        // SAFETY: obj is live; pointers valid for the call; eb points into our preallocated
        // message buffer, fresh for this call.
        let st = unsafe {
            (self.plugin.vt().start)(self.obj, history.as_ptr(), history.len(), last_command, eb)
        };
        fault(st)
    }

    /// Message of the last failed [`Self::start_rt`] (allocates: call off the real-time path).
    pub fn start_error(&self) -> String {
        self.msg.text()
    }

    /// Bumpless start from the recent samples (oldest first) and the last command.
    pub fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
    ) -> Result<(), PluginError> {
        self.last_cycle = history.last().map(|s| s.cycle);
        let mut buf = MsgBuf::new();
        let c = last_command.map_or(std::ptr::null(), |c| c as *const _);
        // SAFETY: obj is live; pointers valid or null for the call.
        let st = unsafe {
            (self.plugin.vt().start)(self.obj, history.as_ptr(), history.len(), c, buf.eb())
        };
        self.check(st, "start", &buf)
    }

    /// Swaps prepared parameters in at a cycle boundary; `params` then holds the old ones
    /// (drop it off the real-time thread). Real-time safe: no allocation.
    #[inline]
    pub fn swap_params(&mut self, params: &mut PreparedParams) -> Result<(), StepFault> {
        if !Arc::ptr_eq(&params.plugin, &self.plugin) {
            return Err(StepFault::Error);
        }
        // SAFETY: obj is live; params came from this plug-in's parse_params.
        match unsafe { (self.plugin.vt().swap_params)(self.obj, params.ptr) } {
            STATUS_OK => Ok(()),
            _ => Err(StepFault::Panic),
        }
    }

    /// Message of the last failed step (allocates: call off the real-time path).
    pub fn last_error(&self) -> String {
        let mut buf = MsgBuf::new();
        // SAFETY: obj is live; buf is valid.
        unsafe { (self.plugin.vt().last_error)(self.obj, buf.eb()) };
        buf.text()
    }

    /// The plug-in this instance came from.
    pub fn plugin(&self) -> &Arc<Plugin> {
        &self.plugin
    }

    /// Controller id written into every command.
    pub fn id(&self) -> u64 {
        self.id
    }

    fn check(&self, st: i32, op: &'static str, buf: &MsgBuf) -> Result<(), PluginError> {
        if st == STATUS_OK {
            Ok(())
        } else {
            Err(PluginError::Call {
                plugin: self.plugin.name().to_string(),
                op,
                message: buf.text(),
            })
        }
    }
}

impl Drop for ControllerInstance {
    /// Retires the controller: `stop`, then `destroy`. Retired instances are dropped off the
    /// real-time thread (the control thread frees them), so both may allocate and take time.
    fn drop(&mut self) {
        let mut buf = MsgBuf::new();
        // SAFETY: obj is live; buf is valid; the plug-in catches its panics.
        let st = unsafe { (self.plugin.vt().stop)(self.obj, buf.eb()) };
        if let Err(e) = self.check(st, "stop", &buf) {
            // Nobody is left to return it to; the instance is freed regardless.
            eprintln!("backdrive: {e}");
        }
        // SAFETY: obj is live and destroyed exactly once; the library is still mapped
        // because self.plugin is dropped after this.
        unsafe { (self.plugin.vt().destroy)(self.obj) };
    }
}
