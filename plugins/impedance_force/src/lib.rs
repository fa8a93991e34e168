//! `impedance_force`: impedance control with a force sensor — the paper's conventional method 2.
//!
//! The external torque d_L is measured by the force-sensor channel instead of estimated;
//! ω_L* = d_L / (J_model s + D_model) and T_M* = K_p (ω_L* − ω_M) as in `impedance_dob`
//! (same [`ImpedanceLaw`]). The measured d_L and ω_L* go to the diagnostic slots.
//!
//! Parameters: `(k_p: 3.0, j_model: 0.870e-3, d_model: 1.71e-3)`; the model defaults to Table I.
//! Each is one number for every joint or a list of one per joint.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext};
use backdrive_sdk::blocks::ImpedanceLaw;
use backdrive_sdk::sample::{
    ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, MAX_JOINTS, SensorSample,
};

/// Parameters: the shared impedance law's, one set per bench.
pub use backdrive_sdk::blocks::ImpedanceParams as Params;

/// Per-joint impedance law fed by the force sensor.
pub struct ImpedanceForce {
    p: Params,
    period: f64,
    law: [ImpedanceLaw; MAX_JOINTS],
}

impl ImpedanceForce {
    fn with(p: Params, period: f64) -> Self {
        Self {
            p,
            period,
            law: std::array::from_fn(|j| p.law(j, period)),
        }
    }
}

impl Controller for ImpedanceForce {
    const NAME: &'static str = "impedance_force";
    type Params = Params;

    fn new(params: Params, info: &CreateInfo) -> Result<Self, String> {
        params.check_joints(info.joint_count)?;
        Ok(Self::with(params, info.period_s))
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        let joints = history.last().map_or(0, |s| s.joint_count as usize);
        for j in 0..joints.min(MAX_JOINTS) {
            self.law[j].start(history, last_command, j, self.period);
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
            let js = &input.joints[j];
            let (torque, w_ref) = self.law[j].step(js.force, js.motor_angle, ctx);
            out.torque_ref[j] = torque;
            out.diag[j][DIAG_D_HAT] = js.force;
            out.diag[j][DIAG_OMEGA_L_REF] = w_ref;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
        let (p, t) = (self.p, self.period);
        for (j, law) in self.law.iter_mut().enumerate() {
            law.retune(p.k_p.get(j), p.j_model.get(j), p.d_model.get(j), t);
        }
    }
}

backdrive_sdk::export_controller!(ImpedanceForce);

#[cfg(test)]
mod tests {
    use super::*;

    fn moving(k: u64, w: f64) -> SensorSample {
        let mut s = SensorSample {
            cycle: k,
            joint_count: 1,
            ..Default::default()
        };
        s.joints[0].motor_angle = w * k as f64 * 1e-4;
        s.joints[0].load_angle = w * k as f64 * 1e-4 - 0.001;
        s
    }

    /// Swapped in while motor and load turn together at 2 rad/s, the controller continues the
    /// motion: ω_L* starts at the load's velocity, so the first torque is small instead of
    /// K_p · (0 − 2 rad/s) = −6 Nm.
    #[test]
    fn bumpless_start_continues_the_motion() {
        let info = CreateInfo {
            period_s: 1e-4,
            joint_count: 1,
            reserved: 0,
        };
        let mut c = ImpedanceForce::new(
            ImpedanceForce::parse_params(r#"{"k_p": 3.0}"#).unwrap(),
            &info,
        )
        .unwrap();
        let history: Vec<SensorSample> = (0..4).map(|k| moving(k, 2.0)).collect();
        c.start(&history, None).unwrap();
        let s = moving(4, 2.0);
        let mut out = ActuatorCommand::answering(&s);
        c.process(&StepContext::nominal(1e-4), &s, &mut out)
            .unwrap();
        // Only the model's own deceleration (no force applied) remains: K_p·ω·D_L·T/J_L ≈ 1.2 mNm.
        assert!(
            out.torque_ref[0].abs() < 2e-3,
            "first torque {}",
            out.torque_ref[0]
        );
        assert!((out.diag[0][DIAG_OMEGA_L_REF] - 2.0).abs() < 1e-3);

        // Without the history it would have started from rest.
        let mut cold = ImpedanceForce::new(
            ImpedanceForce::parse_params(r#"{"k_p": 3.0}"#).unwrap(),
            &info,
        )
        .unwrap();
        cold.start(&history[3..], None).unwrap();
        let mut out = ActuatorCommand::answering(&s);
        cold.process(&StepContext::nominal(1e-4), &s, &mut out)
            .unwrap();
        assert!(
            out.torque_ref[0] < -5.0,
            "cold start torque {}",
            out.torque_ref[0]
        );
    }
}
