//! `impedance_dob`: impedance control with a disturbance observer — the paper's conventional
//! method 1 (two-inertia observer) and its rigid-body variant.
//!
//! d̂_L from a DOB ([`DisturbanceObserver`]), ω_L* = d̂_L / (J_model s + D_model), and motor-side
//! velocity P control T_M* = K_p (ω_L* − ω_M) ([`ImpedanceLaw`]). d̂_L and ω_L* go to the
//! command's diagnostic slots.
//!
//! Parameters: `(k_p: 3.0, observer: "two_inertia" | "rigid", q_cutoff_hz: 30.0,
//! j_model: 0.870e-3, d_model: 1.71e-3, nominal: (j_m: .., d_m: .., j_l: .., d_l: ..))`;
//! `j_model`, `d_model` and `nominal` default to Table I (nominal may differ from the plant to
//! study modelling error). `k_p`, `q_cutoff_hz`, `j_model` and `d_model` are each one number
//! for every joint or a list of one per joint; `observer` and `nominal` apply to every joint.

use backdrive_sdk::abi::{
    Controller, CreateInfo, StepContext, Validate, require_non_negative, require_positive,
};
use backdrive_sdk::blocks::{DisturbanceObserver, ImpedanceLaw, NominalPlant, ObserverModel};
use backdrive_sdk::per_joint::{PerJoint, table1_d_l_all, table1_j_l_all};
use backdrive_sdk::sample::{
    ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, MAX_JOINTS, SensorSample,
};

/// Parameters of the DOB impedance controller.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Velocity P gain K_p [Nms/rad].
    pub k_p: PerJoint,
    /// Observer model.
    pub observer: ObserverModel,
    /// Cutoff of Q [Hz].
    pub q_cutoff_hz: PerJoint,
    /// Model impedance inertia [kg m²].
    #[serde(default = "table1_j_l_all")]
    pub j_model: PerJoint,
    /// Model impedance viscosity [Nms/rad].
    #[serde(default = "table1_d_l_all")]
    pub d_model: PerJoint,
    /// Nominal plant of the observer.
    #[serde(default)]
    pub nominal: NominalPlant,
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        self.k_p.each("k_p", require_non_negative)?;
        self.q_cutoff_hz.each("q_cutoff_hz", require_positive)?;
        self.j_model.each("j_model", require_positive)?;
        self.d_model.each("d_model", require_non_negative)?;
        self.nominal.validate("nominal")
    }
}

impl Params {
    /// Lists must give one value per joint of a bench of `joints`.
    fn check_joints(&self, joints: u32) -> Result<(), String> {
        self.k_p.check_len("k_p", joints)?;
        self.q_cutoff_hz.check_len("q_cutoff_hz", joints)?;
        self.j_model.check_len("j_model", joints)?;
        self.d_model.check_len("d_model", joints)
    }

    /// Joint j's impedance law at period `t`.
    fn law(&self, j: usize, t: f64) -> ImpedanceLaw {
        ImpedanceLaw::new(self.k_p.get(j), self.j_model.get(j), self.d_model.get(j), t)
    }
}

/// Per-joint observer and impedance law.
pub struct ImpedanceDob {
    p: Params,
    period: f64,
    dob: [DisturbanceObserver; MAX_JOINTS],
    law: [ImpedanceLaw; MAX_JOINTS],
}

impl ImpedanceDob {
    fn with(p: Params, period: f64) -> Self {
        Self {
            p,
            period,
            dob: std::array::from_fn(|j| {
                DisturbanceObserver::new(p.observer, p.nominal, p.q_cutoff_hz.get(j), period)
            }),
            law: std::array::from_fn(|j| p.law(j, period)),
        }
    }
}

impl Controller for ImpedanceDob {
    const NAME: &'static str = "impedance_dob";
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
        let Some(last) = history.last() else {
            return Ok(());
        };
        let prev = (history.len() >= 2).then(|| &history[history.len() - 2]);
        for j in 0..(last.joint_count as usize).min(MAX_JOINTS) {
            let angles = |s: &SensorSample| (s.joints[j].motor_angle, s.joints[j].load_angle);
            let finite = |v: f64| v.is_finite().then_some(v);
            let torque = last_command.map_or(0.0, |c| c.torque_ref[j]);
            let d_hat = last_command
                .and_then(|c| finite(c.diag[j][DIAG_D_HAT]))
                .unwrap_or(0.0);
            self.dob[j].prime(prev.map(angles), angles(last), torque, d_hat);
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
            let d_hat = self.dob[j].step(js.motor_angle, js.load_angle, ctx);
            let (torque, w_ref) = self.law[j].step(d_hat, js.motor_angle, ctx);
            self.dob[j].applied(torque);
            out.torque_ref[j] = torque;
            out.diag[j][DIAG_D_HAT] = d_hat;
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
        for (j, (dob, law)) in self.dob.iter_mut().zip(&mut self.law).enumerate() {
            dob.retune(p.observer, p.nominal, p.q_cutoff_hz.get(j), t);
            law.retune(p.k_p.get(j), p.j_model.get(j), p.d_model.get(j), t);
        }
    }
}

backdrive_sdk::export_controller!(ImpedanceDob);
