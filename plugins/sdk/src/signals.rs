//! Named signals between chained controllers: the ports a plug-in declares and the view of
//! its input and output values during a step.
//!
//! A plug-in declares its ports ([`Controller::INPUTS`](crate::abi::Controller::INPUTS) and
//! `OUTPUTS`, names and units); the host reads them through the table's `ports` entry point
//! (ABI 2.1) and checks every connection of the experiment's graph against them at load. On
//! the loop the host points the step context's `inputs`/`outputs` at fixed arrays of
//! [`Signal`] values, one per declared port, in declaration order; [`SignalIo`] is the safe
//! view of them.
//!
//! ```
//! use backdrive_sdk::signals::{Port, Signal, SignalIo};
//! const D_HAT: Port = Port::per_joint("d_hat", "N*m");
//! assert_eq!(D_HAT.name_str(), "d_hat");
//! let ins = [[0.5; 4]];
//! let mut outs = [[0.0; 4]];
//! let mut io = SignalIo::new(&ins, &mut outs);
//! io.outputs[0][0] = 2.0 * io.inputs[0][0];
//! assert_eq!(outs[0][0], 1.0);
//! ```

use crate::sample::MAX_JOINTS;

/// One signal value: an `f64` per joint.
pub type Signal = [f64; MAX_JOINTS];

/// Most input (and most output) ports a task may have.
pub const MAX_PORTS: usize = 8;

/// [`Port::kind`]: one value per joint (the only kind this version defines).
pub const KIND_PER_JOINT: u32 = 0;
/// [`Port::kind`]: one value for the whole bench, in joint 0's entry.
pub const KIND_SCALAR: u32 = 1;

/// A declared input or output of a plug-in.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Port {
    /// Port name, NUL-padded.
    pub name: [u8; 32],
    /// Unit as text (e.g. `N*m`, `rad/s`), NUL-padded; connected ports must agree.
    pub unit: [u8; 16],
    /// `KIND_*`: what the values mean per joint; connected ports must agree.
    pub kind: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Port {
    /// A per-joint port named `name` in `unit`.
    pub const fn per_joint(name: &str, unit: &str) -> Self {
        Self::new(name, unit, KIND_PER_JOINT)
    }

    /// A port of kind `kind` (`KIND_*`).
    pub const fn new(name: &str, unit: &str, kind: u32) -> Self {
        Self {
            name: crate::abi::types::fixed(name),
            unit: crate::abi::types::fixed(unit),
            kind,
            reserved: 0,
        }
    }

    /// The name as text.
    pub fn name_str(&self) -> String {
        crate::abi::cstr_field(&self.name)
    }

    /// The unit as text.
    pub fn unit_str(&self) -> String {
        crate::abi::cstr_field(&self.unit)
    }

    /// The kind as text, for messages.
    pub fn kind_str(&self) -> &'static str {
        match self.kind {
            KIND_PER_JOINT => "per-joint",
            KIND_SCALAR => "scalar",
            _ => "unknown",
        }
    }
}

impl std::fmt::Debug for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} [{}, {}]",
            self.name_str(),
            self.unit_str(),
            self.kind_str()
        )
    }
}

/// What the table's `ports` entry point reports: static arrays of the plug-in's ports.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PortTable {
    /// `size_of::<PortTable>()` in the plug-in's build (fields may be appended later).
    pub size: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Input ports, in the order of the step context's `inputs`.
    pub inputs: *const Port,
    /// Number of input ports.
    pub input_count: usize,
    /// Output ports, in the order of the step context's `outputs`.
    pub outputs: *const Port,
    /// Number of output ports.
    pub output_count: usize,
}

impl PortTable {
    /// The table of two static port lists.
    pub const fn of(inputs: &'static [Port], outputs: &'static [Port]) -> Self {
        Self {
            size: std::mem::size_of::<Self>() as u32,
            reserved: 0,
            inputs: inputs.as_ptr(),
            input_count: inputs.len(),
            outputs: outputs.as_ptr(),
            output_count: outputs.len(),
        }
    }

    /// No ports (a plug-in of ABI 2.0, or one that declares none).
    pub const EMPTY: Self = Self::of(&[], &[]);
}

/// A task's input and output values during one step, in the order of its declared ports.
/// Outputs keep their previous values until written (the host holds them between runs).
pub struct SignalIo<'a> {
    /// Input values, one per declared input port.
    pub inputs: &'a [Signal],
    /// Output values, one per declared output port.
    pub outputs: &'a mut [Signal],
}

impl<'a> SignalIo<'a> {
    /// A view of `inputs` and `outputs`.
    pub fn new(inputs: &'a [Signal], outputs: &'a mut [Signal]) -> Self {
        Self { inputs, outputs }
    }

    /// No signals (a controller running alone).
    pub fn none() -> SignalIo<'static> {
        SignalIo {
            inputs: &[],
            outputs: &mut [],
        }
    }
}
