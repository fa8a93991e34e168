//! `damper`: T_M* = −b·ω_M, a virtual viscous damper on the motor — the smallest useful
//! controller, and the template for writing your own.
//!
//! Copy this crate, rename it, add it to the workspace members, `cargo build --release
//! --workspace`, and run it with `--set controller.plugin=<name>`. Parameters: `(b: 0.005)`
//! [Nms/rad].

use backdrive_core::abi::{Controller, CreateInfo, parse_params, require_non_negative};
use backdrive_core::blocks::BackwardDiff;
use backdrive_core::sample::{ActuatorCommand, MAX_JOINTS, SensorSample};

/// Parameters, parsed and validated off the real-time thread.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Damping [Nms/rad].
    pub b: f64,
}

/// The damper: one differentiator per joint, nothing allocated per step.
pub struct Damper {
    p: Params,
    vel: [BackwardDiff; MAX_JOINTS],
}

impl Controller for Damper {
    const NAME: &'static str = "damper";
    type Params = Params;

    fn parse_params(json: &str) -> Result<Params, String> {
        let p: Params = parse_params(json)?;
        require_non_negative("b", p.b)?;
        Ok(p)
    }

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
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

    fn process(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String> {
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            out.torque_ref[j] = -self.p.b * self.vel[j].step(input.joints[j].motor_angle);
        }
        Ok(())
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
    }
}

backdrive_core::export_controller!(Damper);
