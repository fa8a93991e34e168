//! `velocity_loop`: motor-side velocity P control as a graph task, the fast inner loop of a
//! cascade: T_M* = K_p (ω* − ω_M), ω_M by backward difference of the motor encoder.
//!
//! Input `omega_ref` [rad/s] (e.g. the ω_L* of a slower `impedance_law`, held between its
//! runs); output: the command torque, and ω* in the command's `omega_l_ref` diagnostic slot.
//!
//! Parameters: `(k_p: 3.0)`: one number for every joint or a list of one per joint (a list
//! of the wrong length is refused at creation, naming it).

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate, require_non_negative};
use backdrive_sdk::blocks::BackwardDiff;
use backdrive_sdk::per_joint::PerJoint;
use backdrive_sdk::sample::{ActuatorCommand, DIAG_OMEGA_L_REF, MAX_JOINTS, SensorSample};
use backdrive_sdk::signals::{Port, SignalIo};

/// Parameters of the velocity loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Velocity P gain K_p [Nms/rad], per joint.
    pub k_p: PerJoint,
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        self.k_p.each("k_p", require_non_negative)
    }
}

/// One differentiator per joint.
pub struct VelocityLoop {
    p: Params,
    vel: [BackwardDiff; MAX_JOINTS],
}

impl Controller for VelocityLoop {
    const NAME: &'static str = "velocity_loop";
    type Params = Params;
    const INPUTS: &'static [Port] = &[Port::per_joint("omega_ref", "rad/s")];

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
        p.k_p.check_len("k_p", info.joint_count)?;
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
        if let Some(last) = history.last() {
            for (j, v) in self.vel.iter_mut().enumerate() {
                v.prime(last.joints[j].motor_angle);
            }
        }
        Ok(())
    }

    fn process(
        &mut self,
        _ctx: &StepContext,
        _input: &SensorSample,
        _out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        Err("velocity_loop runs as a graph task: connect its input `omega_ref`".into())
    }

    fn process_io(
        &mut self,
        ctx: &StepContext,
        io: SignalIo<'_>,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        let Some(w_ref) = io.inputs.first() else {
            return self.process(ctx, input, out);
        };
        let joints = (input.joint_count as usize).min(MAX_JOINTS);
        for (j, &w) in w_ref.iter().enumerate().take(joints) {
            let w_m = self.vel[j].step(input.joints[j].motor_angle, ctx);
            out.torque_ref[j] = self.p.k_p.get(j) * (w - w_m);
            out.diag[j][DIAG_OMEGA_L_REF] = w;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }
}

backdrive_sdk::export_controller!(VelocityLoop);

#[cfg(test)]
mod tests {
    use super::*;

    fn info(joints: u32) -> CreateInfo {
        CreateInfo {
            period_s: 1e-4,
            joint_count: joints,
            reserved: 0,
        }
    }

    fn create(params: &str, joints: u32) -> Result<VelocityLoop, String> {
        VelocityLoop::new(VelocityLoop::parse_params(params)?, &info(joints))
    }

    #[test]
    fn each_joint_runs_with_its_own_gain() {
        let mut c = create(r#"{"k_p": [1.0, 2.0, 4.0]}"#, 3).unwrap();
        // At rest (ω_M = 0), so each torque is k_p[j] × ω*.
        let s = SensorSample {
            joint_count: 3,
            ..Default::default()
        };
        let mut out = ActuatorCommand::answering(&s);
        let w_ref = [[0.5; MAX_JOINTS]];
        let io = SignalIo::new(&w_ref, &mut []);
        c.process_io(&StepContext::nominal(1e-4), io, &s, &mut out)
            .unwrap();
        assert_eq!(out.torque_ref[..3], [0.5, 1.0, 2.0]);
    }

    #[test]
    fn a_list_of_the_wrong_length_is_refused_at_creation_by_name() {
        let e = create(r#"{"k_p": [1.0, 2.0]}"#, 3).err().unwrap();
        assert!(
            e.contains("`k_p`") && e.contains("2 values") && e.contains("3 joints"),
            "{e}"
        );
        assert!(create(r#"{"k_p": 2.0}"#, 3).is_ok());
    }
}
