//! The pass-through driver: a [`Backend`] with no physics, which answers each command with the
//! next sample, so the middleware's own cost (transport, scheduler, plug-in call) can be
//! measured apart from a plant's.
//!
//! The echo, exactly (what a round-trip test checks):
//!
//! * sample k has `cycle = k`, `time = k·T`, `joint_count = 1` and the driver's status flags
//!   (`SENSOR_LAST`, `SENSOR_COMMAND_MISSED`);
//! * `joints[0].motor_torque` of sample k+1 is the `torque_ref[0]` the driver applied over
//!   [t_k, t_k+1), bit for bit: in lockstep always command k's, in real time command k's when
//!   it arrived in its period (else the held one, or zero once the driver's watchdog acted);
//!   sample 0 carries 0.0;
//! * every other field is zero, the same in every run; there is no ground truth.
//!
//! The per-cycle methods are on the real-time path: they copy a few numbers, nothing else.

use crate::driver::Backend;
use crate::sample::{ActuatorCommand, GroundTruth, SensorSample};

/// Joints the pass-through driver reports (the bench's one).
pub const PASSTHROUGH_JOINTS: u32 = 1;

/// Node-name prefix of the pass-through driver process (one of the generic driver prefixes, so
/// the scheduler's lockstep liveness check knows it).
pub const PASSTHROUGH_NODE_PREFIX: &str = crate::transport::DRIVER_NODE_PREFIX;

/// A driver backend that echoes the applied torque into the next sample (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct PassThrough {
    /// Torque applied since the last `actuate`, echoed in the next sample.
    applied: f64,
}

impl PassThrough {
    /// A pass-through backend; its first sample carries zero torque.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Backend for PassThrough {
    fn sense(&mut self, cycle: u64, time: f64) -> (SensorSample, Option<GroundTruth>) {
        let mut s = SensorSample {
            cycle,
            time,
            joint_count: PASSTHROUGH_JOINTS,
            ..Default::default()
        };
        s.joints[0].motor_torque = self.applied;
        (s, None)
    }

    fn actuate(&mut self, _cycle: u64, cmd: &ActuatorCommand) {
        self.applied = cmd.torque_ref[0];
    }

    fn advance(&mut self, _dt: f64) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_next_sample_carries_the_applied_torque_bit_for_bit() {
        let mut p = PassThrough::new();
        let (s0, truth) = p.sense(0, 0.0);
        assert!(truth.is_none());
        assert_eq!(s0.joints[0].motor_torque.to_bits(), 0.0f64.to_bits());
        for (k, torque) in [
            (0u64, 0.1f64),
            (1, -1.0e-300),
            (2, f64::MIN_POSITIVE),
            (3, -0.0),
        ] {
            let mut c = ActuatorCommand::answering(&s0);
            c.cycle = k;
            c.torque_ref[0] = torque;
            p.actuate(k, &c);
            p.advance(1e-4);
            let (s, _) = p.sense(k + 1, (k + 1) as f64 * 1e-4);
            assert_eq!(s.cycle, k + 1);
            assert_eq!(s.joint_count, PASSTHROUGH_JOINTS);
            assert_eq!(s.joints[0].motor_torque.to_bits(), torque.to_bits());
            assert_eq!(s.joints[0].motor_angle, 0.0);
            assert_eq!(s.joints[1], Default::default());
        }
    }
}
