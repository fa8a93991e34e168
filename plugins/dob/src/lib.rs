//! `dob`: the disturbance observer of the paper's conventional method 1 as a graph task —
//! the first half of `impedance_dob` split in two (the law is `impedance_law`).
//!
//! Input `torque` [N*m]: the torque command of the previous cycle (connect the host signal
//! `last_torque`); output `d_hat` [N*m]: d̂_L ([`DisturbanceObserver`], the same block
//! `impedance_dob` uses, stepped the same way, so the split is bit-identical). d̂_L also goes
//! to the command's `d_hat` diagnostic slot.
//!
//! Parameters: `(observer: "two_inertia" | "rigid", q_cutoff_hz: 30.0, nominal: (..))`;
//! `observer` defaults to two-inertia, `nominal` to Table I. `q_cutoff_hz` is one number for
//! every joint or a list of one per joint (a list of the wrong length is refused at creation,
//! naming it); `observer` and `nominal` apply to every joint.

use backdrive_sdk::abi::{Controller, CreateInfo, StepContext, Validate, require_positive};
use backdrive_sdk::blocks::{DisturbanceObserver, NominalPlant, ObserverModel};
use backdrive_sdk::per_joint::PerJoint;
use backdrive_sdk::sample::{ActuatorCommand, DIAG_D_HAT, MAX_JOINTS, SensorSample};
use backdrive_sdk::signals::{Port, SignalIo};

/// Parameters of the observer task.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Observer model.
    #[serde(default = "two_inertia")]
    pub observer: ObserverModel,
    /// Cutoff of Q [Hz], per joint.
    pub q_cutoff_hz: PerJoint,
    /// Nominal plant.
    #[serde(default)]
    pub nominal: NominalPlant,
}

fn two_inertia() -> ObserverModel {
    ObserverModel::TwoInertia
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        self.q_cutoff_hz.each("q_cutoff_hz", require_positive)?;
        self.nominal.validate("nominal")
    }
}

/// One observer per joint.
pub struct Dob {
    p: Params,
    period: f64,
    dob: [DisturbanceObserver; MAX_JOINTS],
}

impl Controller for Dob {
    const NAME: &'static str = "dob";
    type Params = Params;
    const INPUTS: &'static [Port] = &[Port::per_joint("torque", "N*m")];
    const OUTPUTS: &'static [Port] = &[Port::per_joint("d_hat", "N*m")];

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
        p.q_cutoff_hz.check_len("q_cutoff_hz", info.joint_count)?;
        let t = info.period_s;
        Ok(Self {
            p,
            period: t,
            dob: std::array::from_fn(|j| {
                DisturbanceObserver::new(p.observer, p.nominal, p.q_cutoff_hz.get(j), t)
            }),
        })
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        let joints = history.last().map_or(0, |s| s.joint_count as usize);
        for (j, d) in self.dob.iter_mut().enumerate().take(joints) {
            d.start(history, last_command, j);
        }
        Ok(())
    }

    fn process(
        &mut self,
        _ctx: &StepContext,
        _input: &SensorSample,
        _out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        Err("dob runs as a graph task: connect its input `torque` (to `last_torque`)".into())
    }

    fn process_io(
        &mut self,
        ctx: &StepContext,
        io: SignalIo<'_>,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        let (Some(torque), Some(d_hat)) = (io.inputs.first(), io.outputs.first_mut()) else {
            return self.process(ctx, input, out);
        };
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            let js = &input.joints[j];
            // The torque that went out last cycle, as `impedance_dob` records it after its step.
            self.dob[j].applied(torque[j]);
            d_hat[j] = self.dob[j].step(js.motor_angle, js.load_angle, ctx);
            out.diag[j][DIAG_D_HAT] = d_hat[j];
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
        let (p, t) = (self.p, self.period);
        for (j, d) in self.dob.iter_mut().enumerate() {
            d.retune(p.observer, p.nominal, p.q_cutoff_hz.get(j), t);
        }
    }
}

backdrive_sdk::export_controller!(Dob);

#[cfg(test)]
mod tests {
    use super::*;

    fn create(params: &str, joints: u32) -> Result<Dob, String> {
        let info = CreateInfo::new(1e-4, joints);
        Dob::new(Dob::parse_params(params)?, &info)
    }

    /// d̂ of two joints given the same torque history, after `steps` cycles.
    fn d_hat_after(c: &mut Dob, steps: u64) -> [f64; 2] {
        let mut d = [[0.0; MAX_JOINTS]];
        for k in 0..steps {
            let s = SensorSample {
                cycle: k,
                joint_count: 2,
                ..Default::default()
            };
            let mut out = ActuatorCommand::answering(&s);
            let torque = [[0.01; MAX_JOINTS]];
            let io = SignalIo::new(&torque, &mut d);
            c.process_io(&StepContext::nominal(1e-4), io, &s, &mut out)
                .unwrap();
        }
        [d[0][0], d[0][1]]
    }

    #[test]
    fn each_joint_has_its_own_cutoff() {
        let mut both = create(r#"{"q_cutoff_hz": [30.0, 30.0]}"#, 2).unwrap();
        let same = d_hat_after(&mut both, 50);
        assert_eq!(same[0], same[1]);
        assert!(same[0] != 0.0, "{same:?}");
        let mut apart = create(r#"{"q_cutoff_hz": [30.0, 5.0]}"#, 2).unwrap();
        let apart = d_hat_after(&mut apart, 50);
        assert_eq!(apart[0], same[0], "joint 0 keeps its 30 Hz");
        assert!(apart[1].abs() < apart[0].abs(), "a slower Q: {apart:?}");
    }

    #[test]
    fn a_list_of_the_wrong_length_is_refused_at_creation_by_name() {
        let e = create(r#"{"q_cutoff_hz": [30.0, 20.0]}"#, 3).err().unwrap();
        assert!(
            e.contains("`q_cutoff_hz`") && e.contains("2 values") && e.contains("3 joints"),
            "{e}"
        );
        assert!(create(r#"{"q_cutoff_hz": 30.0}"#, 3).is_ok());
    }
}
