//! `impedance_law`: the velocity-based impedance law of the paper's conventional method 1 as
//! a graph task — the second half of `impedance_dob` split in two (the observer is `dob`).
//!
//! Input `d_hat` [N*m]: the external torque estimate; outputs: the command torque
//! T_M* = K_p (ω_L* − ω_M) and `omega_l_ref` [rad/s], ω_L* = d̂_L / (J_model s + D_model)
//! ([`ImpedanceLaw`], the block `impedance_dob` uses). ω_L* also goes to the command's
//! `omega_l_ref` diagnostic slot. As the outer loop of a cascade it runs slower and its
//! `omega_l_ref` feeds a motor velocity loop.
//!
//! Parameters: `(k_p: 3.0, j_model: 0.870e-3, d_model: 1.71e-3)`; the model defaults to
//! Table I's load. Each is one number for every joint or a list of one per joint (a list of
//! the wrong length is refused at creation, naming it).

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext};
use backdrive_sdk::blocks::ImpedanceLaw;
use backdrive_sdk::sample::{ActuatorCommand, DIAG_OMEGA_L_REF, MAX_JOINTS, SensorSample};
use backdrive_sdk::signals::{Port, SignalIo};

/// Parameters: the shared impedance law's, one set per bench.
pub use backdrive_sdk::blocks::ImpedanceParams as Params;

/// One law per joint.
pub struct Law {
    p: Params,
    period: f64,
    law: [ImpedanceLaw; MAX_JOINTS],
}

impl Controller for Law {
    const NAME: &'static str = "impedance_law";
    type Params = Params;
    const INPUTS: &'static [Port] = &[Port::per_joint("d_hat", "N*m")];
    const OUTPUTS: &'static [Port] = &[Port::per_joint("omega_l_ref", "rad/s")];

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
        p.check_joints(info.joint_count)?;
        Ok(Self {
            p,
            period: info.period_s,
            law: std::array::from_fn(|j| p.law(j, info.period_s)),
        })
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        let joints = history.last().map_or(0, |s| s.joint_count as usize);
        for (j, l) in self.law.iter_mut().enumerate().take(joints) {
            l.start(history, last_command, j, self.period);
        }
        Ok(())
    }

    fn process(
        &mut self,
        _ctx: &StepContext,
        _input: &SensorSample,
        _out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        Err("impedance_law runs as a graph task: connect its input `d_hat`".into())
    }

    fn process_io(
        &mut self,
        ctx: &StepContext,
        io: SignalIo<'_>,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        let (Some(d_hat), Some(w_out)) = (io.inputs.first(), io.outputs.first_mut()) else {
            return self.process(ctx, input, out);
        };
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            let (torque, w_ref) = self.law[j].step(d_hat[j], input.joints[j].motor_angle, ctx);
            out.torque_ref[j] = torque;
            out.diag[j][DIAG_OMEGA_L_REF] = w_ref;
            w_out[j] = w_ref;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
        let (p, t) = (self.p, self.period);
        for (j, l) in self.law.iter_mut().enumerate() {
            l.retune(p.k_p.get(j), p.j_model.get(j), p.d_model.get(j), t);
        }
    }
}

backdrive_sdk::export_controller!(Law);

#[cfg(test)]
mod tests {
    use super::*;

    fn create(params: &str, joints: u32) -> Result<Law, String> {
        let info = CreateInfo::new(1e-4, joints);
        Law::new(Law::parse_params(params)?, &info)
    }

    #[test]
    fn each_joint_runs_with_its_own_gains() {
        // Joints 0 and 1 differ only in k_p, so at rest their torques differ by its ratio.
        let mut c = create(r#"{"k_p": [1.0, 3.0], "j_model": [1e-3, 1e-3]}"#, 2).unwrap();
        let s = SensorSample {
            joint_count: 2,
            ..Default::default()
        };
        let mut out = ActuatorCommand::answering(&s);
        let d_hat = [[0.02; MAX_JOINTS]];
        let mut w = [[0.0; MAX_JOINTS]];
        let io = SignalIo::new(&d_hat, &mut w);
        c.process_io(&StepContext::nominal(1e-4), io, &s, &mut out)
            .unwrap();
        assert!(out.torque_ref[0] != 0.0, "{:?}", out.torque_ref);
        assert_eq!(w[0][0], w[0][1], "same model, same ω_L*");
        let (t0, t1) = (out.torque_ref[0], out.torque_ref[1]);
        assert!(
            (t1 - 3.0 * t0).abs() <= 1e-12 * t1.abs(),
            "{t1} vs 3 × {t0}"
        );
    }

    #[test]
    fn a_list_of_the_wrong_length_is_refused_at_creation_by_name() {
        for (params, name) in [
            (r#"{"k_p": [1.0, 2.0]}"#, "`k_p`"),
            (
                r#"{"k_p": 1.0, "j_model": [1e-3, 1e-3, 1e-3, 1e-3]}"#,
                "`j_model`",
            ),
            (r#"{"k_p": 1.0, "d_model": [0.0, 0.0]}"#, "`d_model`"),
        ] {
            let e = create(params, 3).err().unwrap();
            assert!(e.contains(name) && e.contains("3 joints"), "{params}: {e}");
        }
        assert!(create(r#"{"k_p": [1.0, 2.0, 3.0]}"#, 3).is_ok());
    }
}
