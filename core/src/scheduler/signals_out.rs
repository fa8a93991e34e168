//! A controller graph's named signals (an observer's d̂_L, an outer loop's ω_L*, …) published
//! for recorders, on `backdrive/<instance>/signals` ([`SignalsSample`], one per cycle) with
//! their names and units on `backdrive/<instance>/signal_layout` ([`SignalLayout`], once,
//! before the first cycle).
//!
//! Which signals: every signal a task drives, in slot order, except the graph's torque signal
//! (the command carries it) and the host's `last_torque` (the previous command). A graph
//! without such signals, and a single controller, publish nothing and get no publisher: the
//! loop pays one `Option` test per cycle.
//!
//! When: every cycle *while anyone subscribes* ([`Optional`]). A recorder or a live view
//! subscribes before the run starts; without one a cycle costs one relaxed load of the
//! subscriber count, not a loan and a 1 KiB copy that nobody reads. The layout is sent once
//! with no history: subscribers are expected before the scheduler starts (the launcher starts
//! the recorder first).
//!
//! Real-time path ([`SignalsOut::publish`]): one loan written in place and sent, fixed arrays
//! and indexing only; no allocation.

use super::handoff::RtController;
use crate::config::graph::{HOST_SIGNALS, MAX_SIGNALS};
use crate::config::{Experiment, TorqueSource};
use crate::sample::MAX_JOINTS;
use crate::transport::{Ipc, Names, Optional, TransportError, retry};
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ServiceName, ZeroCopySend};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use serde::{Deserialize, Serialize};

/// Service (leaf) of the per-cycle values.
pub const SIGNALS_SERVICE: &str = "signals";
/// Service (leaf) of the names and units.
pub const LAYOUT_SERVICE: &str = "signal_layout";
/// Bytes of JSON one [`SignalLayout`] carries (32 signals with long names fit).
pub const LAYOUT_BYTES: usize = 4096;

/// The published signals of one cycle: `values[i]` is signal `i` of the layout, per joint.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct SignalsSample {
    /// The cycle (as its command's).
    pub cycle: u64,
    /// Joints of the bench.
    pub joint_count: u32,
    /// Signals used in `values`.
    pub count: u32,
    /// The values, in layout order; the rest zero.
    pub values: [[f64; MAX_JOINTS]; MAX_SIGNALS],
}

impl Default for SignalsSample {
    fn default() -> Self {
        Self {
            cycle: 0,
            joint_count: 0,
            count: 0,
            values: [[0.0; MAX_JOINTS]; MAX_SIGNALS],
        }
    }
}

/// One published signal: its name in the graph and the unit its driving port declares.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SignalInfo {
    /// Signal name (as in the config).
    pub name: String,
    /// Unit (as the plug-in port driving it declares).
    pub unit: String,
    /// The task driving it.
    pub task: String,
}

/// The names and units of [`SignalsSample::values`], as JSON (`[{"name","unit","task"}]`).
#[repr(C)]
#[derive(Clone, Copy, ZeroCopySend)]
pub struct SignalLayout {
    /// Bytes used in `json`.
    pub len: u32,
    /// Unused (alignment).
    pub reserved: u32,
    /// A JSON array of [`SignalInfo`].
    pub json: [u8; LAYOUT_BYTES],
}

impl std::fmt::Debug for SignalLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SignalLayout({:?})", self.signals())
    }
}

impl SignalLayout {
    /// The layout of `signals` (refused if its JSON does not fit [`LAYOUT_BYTES`]).
    pub fn new(signals: &[SignalInfo]) -> Result<Self, String> {
        let text = serde_json::to_string(signals).map_err(|e| e.to_string())?;
        if text.len() > LAYOUT_BYTES {
            return Err(format!(
                "the names and units of the graph's signals take {} bytes, more than {LAYOUT_BYTES}",
                text.len()
            ));
        }
        let mut json = [0u8; LAYOUT_BYTES];
        json[..text.len()].copy_from_slice(text.as_bytes());
        Ok(Self {
            len: text.len() as u32,
            reserved: 0,
            json,
        })
    }

    /// The signals it names (empty if its JSON is damaged).
    pub fn signals(&self) -> Vec<SignalInfo> {
        let n = (self.len as usize).min(LAYOUT_BYTES);
        serde_json::from_slice(&self.json[..n]).unwrap_or_default()
    }
}

/// The published signals of `ctrl` (a graph bound to its plug-ins): (slot, info) in slot order.
pub fn published(exp: &Experiment, ctrl: &RtController) -> Vec<(usize, SignalInfo)> {
    let graph = exp.tasks();
    let Ok(plan) = graph.plan() else {
        return Vec::new();
    };
    let torque = match plan.torque {
        TorqueSource::Signal(s) => Some(s),
        TorqueSource::Task(_) => None,
    };
    let mut out = Vec::new();
    for (i, t) in ctrl.tasks().iter().enumerate() {
        let slots = t.slots();
        let ports = &t.ctrl.plugin().ports().outputs;
        for (k, port) in ports.iter().enumerate().take(slots.output_count) {
            let slot = slots.outputs[k] as usize;
            if slot < HOST_SIGNALS.len() || slot >= plan.signals.len() || Some(slot) == torque {
                continue; // unconnected (the sink), the host's, or the torque itself
            }
            let info = SignalInfo {
                name: plan.signals[slot].clone(),
                unit: port.unit_str(),
                task: graph.tasks[i].name.clone(),
            };
            out.push((slot, info));
        }
    }
    out.sort_by_key(|(s, _)| *s);
    out
}

/// The layout service: one message per scheduler start, so a small buffer (the bench's deep
/// one would reserve megabytes of shared memory for 4 KiB messages).
fn layout_factory(
    node: &Node<Ipc>,
    name: &str,
) -> Result<PortFactory<Ipc, SignalLayout, ()>, String> {
    let sn = ServiceName::new(name).map_err(|e| format!("{e:?}"))?;
    node.service_builder(&sn)
        .publish_subscribe::<SignalLayout>()
        .subscriber_max_buffer_size(LAYOUT_BUFFER)
        .max_subscribers(8)
        .max_publishers(2)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| format!("{e:?}"))
}

/// Layout messages a subscriber keeps.
const LAYOUT_BUFFER: usize = 4;

/// A subscriber to the signal layout of the bench `names` (for recorders).
pub fn layout_subscriber(
    node: &Node<Ipc>,
    names: &Names,
) -> Result<Subscriber<Ipc, SignalLayout, ()>, TransportError> {
    let name = names.service(LAYOUT_SERVICE);
    retry(&name, || {
        layout_factory(node, &name)?
            .subscriber_builder()
            .buffer_size(LAYOUT_BUFFER)
            .create()
            .map_err(|e| format!("{e:?}"))
    })
}

/// The loop's publisher of a graph's signals.
pub struct SignalsOut {
    data: Optional<SignalsSample>,
    slots: [u8; MAX_SIGNALS],
    count: usize,
    /// Tasks of the graph: a different active controller (a fallback, a whole-controller
    /// swap) has none of these signals, and nothing is published while it runs.
    tasks: usize,
    /// Kept open: a dropped publisher takes its unread samples (the layout) with it.
    _layout: Publisher<Ipc, SignalLayout, ()>,
}

impl SignalsOut {
    /// The publisher for `ctrl`'s signals, after sending their layout; `None` when it has no
    /// signals to publish. Off the real-time path (allocates).
    pub fn open(
        node: &Node<Ipc>,
        instance: &str,
        exp: &Experiment,
        ctrl: &RtController,
    ) -> Result<Option<Self>, TransportError> {
        let published = published(exp, ctrl);
        if published.is_empty() {
            return Ok(None);
        }
        let names = Names::new(instance);
        let layout_service = names.service(LAYOUT_SERVICE);
        let infos: Vec<SignalInfo> = published.iter().map(|(_, i)| i.clone()).collect();
        let layout = SignalLayout::new(&infos).map_err(|message| TransportError::Service {
            service: layout_service.clone(),
            message,
        })?;
        let lp: Publisher<Ipc, SignalLayout, ()> = retry(&layout_service, || {
            layout_factory(node, &layout_service)?
                .publisher_builder()
                .create()
                .map_err(|e| format!("{e:?}"))
        })?;
        // Best effort: without a subscriber there is nobody to tell.
        let _ = lp.send_copy(layout);
        let mut slots = [0u8; MAX_SIGNALS];
        for (d, (s, _)) in slots.iter_mut().zip(&published) {
            *d = *s as u8;
        }
        Ok(Some(Self {
            data: Optional::new(node, &names.service(SIGNALS_SERVICE))?,
            slots,
            count: published.len(),
            tasks: ctrl.tasks().len(),
            _layout: lp,
        }))
    }

    /// Publishes the signals of cycle `cycle` if anyone subscribes and `active` is the graph.
    /// Real-time safe: one loan, written in place.
    #[inline]
    pub fn publish(&self, cycle: u64, joint_count: u32, active: Option<&RtController>) {
        let Some(g) = active.filter(|g| g.tasks().len() == self.tasks) else {
            return;
        };
        let init = SignalsSample {
            cycle,
            joint_count,
            count: self.count as u32,
            ..Default::default()
        };
        self.data.publish_with(init, |m| {
            for (v, &s) in m.values.iter_mut().zip(&self.slots[..self.count]) {
                *v = *g.signal(s as usize);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_layout_round_trips_and_one_too_large_is_refused() {
        let s = vec![SignalInfo {
            name: "d_hat_l".into(),
            unit: "N*m".into(),
            task: "observer".into(),
        }];
        let l = SignalLayout::new(&s).unwrap();
        assert_eq!(l.signals(), s);
        let long = vec![
            SignalInfo {
                name: "x".repeat(LAYOUT_BYTES),
                unit: String::new(),
                task: String::new(),
            };
            1
        ];
        let e = SignalLayout::new(&long).unwrap_err();
        assert!(e.contains("more than 4096"), "{e}");
    }
}
