//! Starting the control thread: it is spawned first, opens its node and ports (but its request
//! server) while the loop thread waits for the driver, and only then takes its parts (the
//! loaded controllers' plan).
//!
//! Opening them at the loop's start cost a few milliseconds of CPU while the lockstep pair
//! was spinning on the machine's CPUs, and the control thread started before the loop thread
//! is placed (`realtime::place_lockstep`) does not inherit the loop's CPU.

use super::SchedulerError;
use super::control_thread::{ControlParts, ControlReport, ControlThread};
use crate::control::ControlEvent;
use crate::loader::PluginError;
use crate::transport::{Ipc, Names, Optional, Progress, node, publisher};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

/// The control thread's node and ports (made on that thread: iceoryx2 ports are not `Send`).
/// Not its request server: that is made when the thread starts serving (`ControlThread::run`),
/// so no client gets a change in before the loop runs.
pub(super) struct ControlPorts {
    pub(super) events: iceoryx2::port::publisher::Publisher<Ipc, ControlEvent, ()>,
    pub(super) progress: Optional<Progress>,
    /// Dropped after the ports above.
    pub(super) node: iceoryx2::node::Node<Ipc>,
}

impl ControlPorts {
    /// Opens the control services of `instance` on a node of their own.
    fn open(instance: &str) -> Result<Self, SchedulerError> {
        let node = node(&format!("backdrive-control-{instance}"))?;
        let names = Names::new(instance);
        Ok(Self {
            events: publisher::<ControlEvent>(&node, &names.service("events"))?,
            progress: Optional::<Progress>::new(&node, &names.service("progress"))?,
            node,
        })
    }
}

type Handle = JoinHandle<Result<ControlReport, SchedulerError>>;

/// A started control thread waiting for its parts; dropped unused (a failed start-up), it
/// ends the thread and joins it.
pub(super) struct ControlStart {
    handle: Option<Handle>,
    parts: Option<Sender<ControlParts>>,
    ready: Receiver<Option<SchedulerError>>,
    plugin: String,
}

impl ControlStart {
    /// Spawns the control thread of `instance`, which opens its ports at once.
    pub(super) fn spawn(instance: &str, plugin: &str) -> Result<Self, SchedulerError> {
        let (parts_tx, parts_rx) = channel::<ControlParts>();
        let (ready_tx, ready_rx) = channel();
        let inst = instance.to_string();
        let handle = std::thread::Builder::new()
            .name("backdrive-control".into())
            .spawn(move || {
                let ports = ControlPorts::open(&inst);
                // No parts: the start-up failed elsewhere, and that error is the one reported.
                let Ok(parts) = parts_rx.recv() else {
                    return Ok(ControlReport::default());
                };
                let ports = match ports {
                    Ok(p) => p,
                    Err(e) => {
                        let _ = ready_tx.send(Some(e));
                        return Ok(ControlReport::default());
                    }
                };
                // Before the loop starts: it places this thread beside itself
                // (realtime_control.rs) and wakes it when it ends.
                let tid = crate::realtime::current_tid();
                parts.live.control_tid.store(tid, Ordering::Relaxed);
                let _ = parts.live.control_thread.set(std::thread::current());
                let mut control = ControlThread::new(parts);
                match control.prepare_schedule() {
                    Ok(()) => {
                        let _ = ready_tx.send(None);
                        control.run(ports)
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Some(e));
                        Ok(ControlReport::default())
                    }
                }
            })
            .map_err(|e| Self::failed(plugin, format!("cannot start the control thread: {e}")))?;
        Ok(Self {
            handle: Some(handle),
            parts: Some(parts_tx),
            ready: ready_rx,
            plugin: plugin.to_string(),
        })
    }

    /// Hands the thread its parts and waits until its ports are open and the schedule is
    /// prepared.
    pub(super) fn finish(mut self, parts: ControlParts) -> Result<Handle, SchedulerError> {
        if let Some(tx) = self.parts.take() {
            let _ = tx.send(parts);
        }
        let answer = self.ready.recv();
        let Some(handle) = self.handle.take() else {
            unreachable!("the handle is only taken here and by drop")
        };
        match answer {
            Ok(None) => Ok(handle),
            Ok(Some(e)) => {
                let _ = handle.join();
                Err(e)
            }
            Err(_) => {
                let _ = handle.join();
                Err(Self::failed(
                    &self.plugin,
                    "the control thread died while preparing the schedule".into(),
                ))
            }
        }
    }

    fn failed(plugin: &str, message: String) -> SchedulerError {
        SchedulerError::Plugin(PluginError::Call {
            plugin: plugin.to_string(),
            op: "prepare",
            message,
        })
    }
}

impl Drop for ControlStart {
    fn drop(&mut self) {
        // Closing the channel ends a thread still waiting for its parts.
        self.parts.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
