//! `damper`: T_M* = −b·ω_M, a virtual viscous damper on the motor — the smallest useful
//! controller, and the template for writing your own.
//!
//! Copy this crate, rename it, add it to the workspace members, `cargo build --release
//! --workspace`, and run it with `--set controller.plugin=<name>`. Parameters: `(b: 0.005)`
//! [Nms/rad], one number for every joint or a list of one per joint. The crate depends on
//! `backdrive-sdk` and `serde` only.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate, require_non_negative};
use backdrive_sdk::blocks::BackwardDiff;
use backdrive_sdk::per_joint::PerJoint;
use backdrive_sdk::sample::{ActuatorCommand, MAX_JOINTS, SensorSample};

/// Parameters, parsed and validated off the real-time thread.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Damping [Nms/rad], per joint.
    pub b: PerJoint,
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        self.b.each("b", require_non_negative)
    }
}

/// The damper: one differentiator per joint, nothing allocated per step.
pub struct Damper {
    p: Params,
    vel: [BackwardDiff; MAX_JOINTS],
}

impl Controller for Damper {
    const NAME: &'static str = "damper";
    type Params = Params;

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
        p.b.check_len("b", info.joint_count)?;
        Ok(Self {
            p,
            vel: [BackwardDiff::new(info.period_s); MAX_JOINTS],
        })
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        _last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        // Bumpless: continue differentiating from the last motor angle.
        if let Some(last) = history.last() {
            for (v, j) in self.vel.iter_mut().zip(&last.joints) {
                v.prime(j.motor_angle);
            }
        }
        Ok(())
    }

    fn process(
        &mut self,
        ctx: &StepContext,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            out.torque_ref[j] =
                -self.p.b.get(j) * self.vel[j].step(input.joints[j].motor_angle, ctx);
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }
}

backdrive_sdk::export_controller!(Damper);

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// A motor turning at a constant 2 rad/s, sampled with gaps: the damping torque stays
    /// −b·2 rad/s on every sample, where a nominal-period difference would jump (skipped + 1)×.
    #[test]
    fn damping_torque_has_no_spike_over_skipped_samples() {
        let (t, w, b) = (1e-4, 2.0, 0.01);
        let info = CreateInfo {
            period_s: t,
            joint_count: 1,
            reserved: 0,
        };
        let mut c = Damper::new(Damper::parse_params(r#"{"b": 0.01}"#).unwrap(), &info).unwrap();
        let mut cycle = 0u64;
        for (i, skipped) in [0, 0, 2, 0, 6, 0, 1, 0].into_iter().enumerate() {
            cycle += skipped + 1;
            let mut s = SensorSample {
                cycle,
                joint_count: 1,
                ..Default::default()
            };
            s.joints[0].motor_angle = w * cycle as f64 * t;
            let mut out = ActuatorCommand::answering(&s);
            c.process(&StepContext::after_skipping(t, skipped), &s, &mut out)
                .unwrap();
            if i > 0 {
                assert_relative_eq!(out.torque_ref[0], -b * w, max_relative = 1e-9);
            }
        }
    }
}
