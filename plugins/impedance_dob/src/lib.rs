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
//! study modelling error).

use backdrive_sdk::abi::{
    Controller, CreateInfo, StepContext, Validate, require_non_negative, require_positive,
};
use backdrive_sdk::blocks::{DisturbanceObserver, ImpedanceLaw, NominalPlant, ObserverModel};
use backdrive_sdk::sample::{
    ActuatorCommand, DIAG_D_HAT, DIAG_OMEGA_L_REF, MAX_JOINTS, SensorSample,
};

/// Parameters of the DOB impedance controller.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Velocity P gain K_p [Nms/rad].
    pub k_p: f64,
    /// Observer model.
    pub observer: ObserverModel,
    /// Cutoff of Q [Hz].
    pub q_cutoff_hz: f64,
    /// Model impedance inertia [kg m²].
    #[serde(default = "backdrive_sdk::blocks::table1_j_l")]
    pub j_model: f64,
    /// Model impedance viscosity [Nms/rad].
    #[serde(default = "backdrive_sdk::blocks::table1_d_l")]
    pub d_model: f64,
    /// Nominal plant of the observer.
    #[serde(default)]
    pub nominal: NominalPlant,
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        require_non_negative("k_p", self.k_p)?;
        require_positive("q_cutoff_hz", self.q_cutoff_hz)?;
        require_positive("j_model", self.j_model)?;
        require_non_negative("d_model", self.d_model)?;
        self.nominal.validate("nominal")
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
            dob: [DisturbanceObserver::new(p.observer, p.nominal, p.q_cutoff_hz, period);
                MAX_JOINTS],
            law: [ImpedanceLaw::new(p.k_p, p.j_model, p.d_model, period); MAX_JOINTS],
        }
    }
}

impl Controller for ImpedanceDob {
    const NAME: &'static str = "impedance_dob";
    type Params = Params;

    fn new(params: Params, info: &CreateInfo) -> Result<Self, String> {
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
        for (dob, law) in self.dob.iter_mut().zip(&mut self.law) {
            dob.retune(p.observer, p.nominal, p.q_cutoff_hz, t);
            law.retune(p.k_p, p.j_model, p.d_model, t);
        }
    }
}

backdrive_sdk::export_controller!(ImpedanceDob);
