//! Payload types shared by every process of a bench.
//!
//! All are `#[repr(C)]` and `Copy`, so they cross the plug-in ABI by pointer; with the
//! `iceoryx2` feature (which the runtime turns on) they also derive iceoryx2's `ZeroCopySend`
//! and live directly in shared memory. iceoryx2 matches services by type name
//! (`backdrive_sdk::sample::...`), size and alignment, so every process must take them from
//! this one crate. They derive `bytemuck::Pod` too, which refuses to compile a type with
//! padding, so recorders copy them to and from bytes without `unsafe`.
//!
//! ```
//! use backdrive_sdk::sample::{SensorSample, ActuatorCommand};
//! let s = SensorSample::default();
//! let mut c = ActuatorCommand::answering(&s);
//! c.torque_ref[0] = 0.1;
//! assert_eq!(c.cycle, s.cycle);
//! ```

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::*;

/// Largest number of joints one sample can carry; the bench uses one.
pub const MAX_JOINTS: usize = 4;
/// Number of named diagnostic slots per joint in an [`ActuatorCommand`].
pub const DIAG_SLOTS: usize = 4;

/// Diagnostic slot: the controller's estimate of the external load torque d̂_L [Nm].
pub const DIAG_D_HAT: usize = 0;
/// Diagnostic slot: the load-side velocity reference ω_L* [rad/s].
pub const DIAG_OMEGA_L_REF: usize = 1;
/// Diagnostic slot: free for a controller's own use.
pub const DIAG_AUX0: usize = 2;
/// Diagnostic slot: free for a controller's own use.
pub const DIAG_AUX1: usize = 3;

/// Sensor status: the sample is the last one of the run; the driver stops after answering it.
pub const SENSOR_LAST: u32 = 1 << 0;
/// Sensor status: the driver did not get a fresh command for this period and held/zeroed it.
pub const SENSOR_COMMAND_MISSED: u32 = 1 << 1;

/// Command status: the controller faulted in this cycle; the torque is the safe fallback (zero).
pub const COMMAND_FAULT: u32 = 1 << 0;
/// Command status: this is the last command of the run.
pub const COMMAND_LAST: u32 = 1 << 1;

/// Readings of one joint at the sample instant, in SI units.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct JointSensor {
    /// Motor-side encoder angle θ_M [rad] (quantised like the encoder).
    pub motor_angle: f64,
    /// Load-side encoder angle θ_L [rad] (quantised like the encoder).
    pub load_angle: f64,
    /// Motor torque T_M [Nm] as the current sensor reports it.
    pub motor_torque: f64,
    /// Force-sensor reading of the external load torque [Nm].
    pub force: f64,
}

/// One sensor sample, published by a driver once per control period.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct SensorSample {
    /// Control cycle index k (0-based) this sample opens.
    pub cycle: u64,
    /// Plant time t_k [s].
    pub time: f64,
    /// Number of valid entries in `joints`.
    pub joint_count: u32,
    /// `SENSOR_*` flags.
    pub status: u32,
    /// Per-joint readings; entries past `joint_count` are zero.
    pub joints: [JointSensor; MAX_JOINTS],
}

/// The actuator command answering one [`SensorSample`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct ActuatorCommand {
    /// The sensor cycle this command answers.
    pub cycle: u64,
    /// Identifier of the controller that computed it (hash of its plug-in name).
    pub controller_id: u64,
    /// Number of valid joints.
    pub joint_count: u32,
    /// `COMMAND_*` flags.
    pub status: u32,
    /// Motor torque reference T_M* per joint [Nm].
    pub torque_ref: [f64; MAX_JOINTS],
    /// Named diagnostic slots per joint (`DIAG_*`); NaN where a controller has nothing.
    pub diag: [[f64; DIAG_SLOTS]; MAX_JOINTS],
}

impl ActuatorCommand {
    /// A zero-torque command answering `sample`, diagnostics set to NaN.
    pub fn answering(sample: &SensorSample) -> Self {
        Self {
            cycle: sample.cycle,
            controller_id: 0,
            joint_count: sample.joint_count,
            status: 0,
            torque_ref: [0.0; MAX_JOINTS],
            diag: [[f64::NAN; DIAG_SLOTS]; MAX_JOINTS],
        }
    }
}

/// True plant states of one joint, only a simulator can publish them.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct JointTruth {
    /// True motor angle θ_M [rad].
    pub theta_m: f64,
    /// True load angle θ_L [rad].
    pub theta_l: f64,
    /// True motor velocity ω_M [rad/s].
    pub omega_m: f64,
    /// True load velocity ω_L [rad/s].
    pub omega_l: f64,
    /// Motor torque T_M after the current loop [Nm].
    pub torque_motor: f64,
    /// Shaft torque T_s = K·deadzone(Δθ) [Nm].
    pub shaft_torque: f64,
    /// External load torque d_L [Nm].
    pub d_l: f64,
    /// Response ω of the model 1/(J_L s + D_L) driven by d_L [rad/s].
    pub omega_model: f64,
}

/// Simulator-only ground truth at the instant of the sensor sample with the same cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct GroundTruth {
    /// Cycle index of the matching [`SensorSample`].
    pub cycle: u64,
    /// Plant time [s].
    pub time: f64,
    /// Number of valid joints.
    pub joint_count: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Per-joint truth.
    pub joints: [JointTruth; MAX_JOINTS],
}

/// Loop statistics of one cycle, published by the scheduler for recorders.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct LoopStats {
    /// Cycle index.
    pub cycle: u64,
    /// Wall-clock start of the cycle (CLOCK_MONOTONIC) [ns].
    pub t_start_ns: u64,
    /// Time from taking the sample to publishing the command [ns].
    pub compute_ns: u64,
    /// Lateness against the ideal grid (real time; 0 in lockstep) [ns].
    pub lateness_ns: u64,
    /// `STATS_*` flags.
    pub flags: u32,
    /// Samples skipped before this one (real time).
    pub skipped: u32,
}

/// Loop stats flag: this cycle missed its deadline.
pub const STATS_MISSED: u32 = 1 << 0;
/// Loop stats flag: this cycle applied a controller change.
pub const STATS_CHANGE: u32 = 1 << 1;
/// Loop stats flag: the controller faulted in this cycle.
pub const STATS_FAULT: u32 = 1 << 2;

/// How far a recorder has got: every cycle below `cycles_recorded` is in its file.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
pub struct RecorderProgress {
    /// Number of leading cycles recorded completely.
    pub cycles_recorded: u64,
}
