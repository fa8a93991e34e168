//! Binding a resolved graph to the ports its plug-ins declare: each task's connections become
//! slot indices in port order, checked for names, units and kinds.

use super::graph::{Driver, GraphConfig, GraphError, GraphPlan, HOST_SIGNALS, MAX_SIGNALS};
use backdrive_sdk::signals::{KIND_PER_JOINT, MAX_PORTS, Port};

/// Slot of the sink an unconnected output writes into (nobody reads it).
pub const SINK_SLOT: u8 = MAX_SIGNALS as u8;

/// One task's signal slots in the order of its declared ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TaskSlots {
    /// Slot read by each input port.
    pub inputs: [u8; MAX_PORTS],
    /// Number of input ports.
    pub input_count: usize,
    /// Slot written by each output port ([`SINK_SLOT`] when unconnected).
    pub outputs: [u8; MAX_PORTS],
    /// Number of output ports.
    pub output_count: usize,
}

/// The declared ports of one task's plug-in.
#[derive(Debug, Clone, Copy)]
pub struct TaskPorts<'a> {
    /// Plug-in name, for messages.
    pub plugin: &'a str,
    /// Declared inputs.
    pub inputs: &'a [Port],
    /// Declared outputs.
    pub outputs: &'a [Port],
}

fn describe(p: &Port) -> String {
    format!("{} ({})", p.unit_str(), p.kind_str())
}

fn names(ports: &[Port]) -> String {
    if ports.is_empty() {
        "none".into()
    } else {
        ports
            .iter()
            .map(|p| format!("`{}`", p.name_str()))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl GraphPlan {
    /// Binds every task (`ports[i]` is task `i`'s plug-in) to its slots; the unit and kind of
    /// each signal is that of the port (or host signal) driving it.
    pub fn bind(
        &self,
        graph: &GraphConfig,
        ports: &[TaskPorts<'_>],
    ) -> Result<Vec<TaskSlots>, GraphError> {
        let mut slots = Vec::with_capacity(graph.tasks.len());
        // (unit, kind) of each signal, from its driver.
        let mut types: Vec<Option<Port>> = vec![None; self.signals.len()];
        for (h, (name, unit)) in HOST_SIGNALS.iter().enumerate() {
            types[h] = Some(Port::new(name, unit, KIND_PER_JOINT));
        }
        for (i, (t, p)) in graph.tasks.iter().zip(ports).enumerate() {
            let unknown = |dir, port: &String, declared: &[Port]| GraphError::UnknownPort {
                task: t.name.clone(),
                plugin: p.plugin.to_string(),
                dir,
                port: port.clone(),
                declared: names(declared),
            };
            if p.inputs.len() > MAX_PORTS || p.outputs.len() > MAX_PORTS {
                return Err(GraphError::Task {
                    task: t.name.clone(),
                    message: format!("its plug-in declares more than {MAX_PORTS} ports"),
                });
            }
            let mut s = TaskSlots {
                input_count: p.inputs.len(),
                output_count: p.outputs.len(),
                outputs: [SINK_SLOT; MAX_PORTS],
                ..TaskSlots::default()
            };
            for port in t.outputs.keys() {
                if !p.outputs.iter().any(|d| d.name_str() == *port) {
                    return Err(unknown("output", port, p.outputs));
                }
            }
            for port in t.inputs.keys() {
                if !p.inputs.iter().any(|d| d.name_str() == *port) {
                    return Err(unknown("input", port, p.inputs));
                }
            }
            for (k, d) in p.outputs.iter().enumerate() {
                if let Some(sig) = t.outputs.get(&d.name_str()) {
                    let slot = self.slot(sig);
                    debug_assert_eq!(self.drivers[slot], Driver::Task(i));
                    types[slot] = Some(*d);
                    s.outputs[k] = slot as u8;
                }
            }
            slots.push(s);
        }
        for (i, (t, p)) in graph.tasks.iter().zip(ports).enumerate() {
            for (k, d) in p.inputs.iter().enumerate() {
                let Some(sig) = t.inputs.get(&d.name_str()) else {
                    return Err(GraphError::Unconnected {
                        task: t.name.clone(),
                        plugin: p.plugin.to_string(),
                        port: d.name_str(),
                    });
                };
                let slot = self.slot(sig);
                let driven = types[slot].expect("every signal has a driver");
                if driven.unit_str() != d.unit_str() || driven.kind != d.kind {
                    let driver = match self.drivers[slot] {
                        Driver::Host(_) => "the host".to_string(),
                        Driver::Task(w) => format!("task `{}`", graph.tasks[w].name),
                    };
                    return Err(GraphError::Mismatch {
                        signal: sig.clone(),
                        detail: format!(
                            "{driver} writes {} but task `{}` input `{}` reads {}",
                            describe(&driven),
                            t.name,
                            d.name_str(),
                            describe(d)
                        ),
                    });
                }
                slots[i].inputs[k] = slot as u8;
            }
        }
        Ok(slots)
    }

    /// Slot of signal `name` (which `plan` resolved).
    pub fn slot(&self, name: &str) -> usize {
        self.signals
            .iter()
            .position(|s| s == name)
            .expect("a resolved signal")
    }
}
