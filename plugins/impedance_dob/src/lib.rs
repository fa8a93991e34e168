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

use backdrive_core::abi::{
    Controller, CreateInfo, parse_params, require_non_negative, require_positive,
};
use backdrive_core::blocks::{DisturbanceObserver, ImpedanceLaw, NominalPlant, ObserverModel};
use backdrive_core::sample::{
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
    #[serde(default = "backdrive_core::blocks::table1_j_l")]
    pub j_model: f64,
    /// Model impedance viscosity [Nms/rad].
    #[serde(default = "backdrive_core::blocks::table1_d_l")]
    pub d_model: f64,
    /// Nominal plant of the observer.
    #[serde(default)]
    pub nominal: NominalPlant,
}

impl Params {
    fn parse(json: &str) -> Result<Self, String> {
        let p: Params = parse_params(json)?;
        require_non_negative("k_p", p.k_p)?;
        require_positive("q_cutoff_hz", p.q_cutoff_hz)?;
        require_positive("j_model", p.j_model)?;
        require_non_negative("d_model", p.d_model)?;
        require_positive("nominal.j_m", p.nominal.j_m)?;
        require_positive("nominal.j_l", p.nominal.j_l)?;
        require_non_negative("nominal.d_m", p.nominal.d_m)?;
        require_non_negative("nominal.d_l", p.nominal.d_l)?;
        Ok(p)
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

    fn parse_params(params_json: &str) -> Result<Params, String> {
        Params::parse(params_json)
    }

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

    fn process(&mut self, input: &SensorSample, out: &mut ActuatorCommand) -> Result<(), String> {
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            let js = &input.joints[j];
            let d_hat = self.dob[j].step(js.motor_angle, js.load_angle);
            let (torque, w_ref) = self.law[j].step(d_hat, js.motor_angle);
            self.dob[j].applied(torque);
            out.torque_ref[j] = torque;
            out.diag[j][DIAG_D_HAT] = d_hat;
            out.diag[j][DIAG_OMEGA_L_REF] = w_ref;
        }
        Ok(())
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
        let (p, t) = (self.p, self.period);
        for (dob, law) in self.dob.iter_mut().zip(&mut self.law) {
            dob.retune(p.observer, p.nominal, p.q_cutoff_hz, t);
            law.retune(p.k_p, p.j_model, p.d_model, t);
        }
    }

    fn reset(&mut self) {
        *self = Self::with(self.p, self.period);
    }
}

backdrive_core::export_controller!(ImpedanceDob);
