//! The velocity-based impedance law every impedance plug-in shares.

use super::filters::{BackwardDiff, ModelImpedance};
use crate::abi::{StepContext, Validate, require_non_negative, require_positive};
use crate::per_joint::{PerJoint, table1_d_l_all, table1_j_l_all};
use crate::sample::{ActuatorCommand, DIAG_OMEGA_L_REF, SensorSample};

/// Velocity-based impedance control: ω_L* = d / (J_model s + D_model), then velocity P control
/// of the motor side, T_M* = K_p (ω_L* − ω_M), ω_M by backward difference of the motor encoder.
/// Used by every impedance plug-in, whatever measures or estimates d.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedanceLaw {
    /// Velocity P gain K_p [Nms/rad].
    pub k_p: f64,
    model: ModelImpedance,
    vel_m: BackwardDiff,
}

impl ImpedanceLaw {
    /// A law with gain `k_p` and model impedance `j_model`, `d_model`.
    pub fn new(k_p: f64, j_model: f64, d_model: f64, period_s: f64) -> Self {
        Self {
            k_p,
            model: ModelImpedance::new(j_model, d_model, period_s),
            vel_m: BackwardDiff::new(period_s),
        }
    }

    /// Returns (T_M*, ω_L*) for external torque `d` and the motor encoder angle, both the
    /// model and ω_M stepping by the actual interval in `ctx`.
    #[inline]
    pub fn step(&mut self, d: f64, motor_angle: f64, ctx: &StepContext) -> (f64, f64) {
        let w_ref = self.model.step(d, ctx);
        let w_m = self.vel_m.step(motor_angle, ctx);
        (self.k_p * (w_ref - w_m), w_ref)
    }

    /// Changes gain and model impedance, keeping the states.
    pub fn retune(&mut self, k_p: f64, j_model: f64, d_model: f64, period_s: f64) {
        self.k_p = k_p;
        self.model.retune(j_model, d_model, period_s);
    }

    /// Bumpless start of joint `j` from the recent samples (oldest first, non-empty) and the
    /// last command: the model continues from the last ω_L* if there was one, else from the
    /// load's velocity, so the velocity loop starts near zero error.
    pub fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
        j: usize,
        period_s: f64,
    ) {
        let Some(last) = history.last() else { return };
        let w_ref = last_command
            .map(|c| c.diag[j][DIAG_OMEGA_L_REF])
            .filter(|v| v.is_finite())
            .or_else(|| {
                (history.len() >= 2).then(|| {
                    let prev = &history[history.len() - 2];
                    (last.joints[j].load_angle - prev.joints[j].load_angle) / period_s
                })
            })
            .unwrap_or(0.0);
        self.prime(last.joints[j].motor_angle, w_ref);
    }

    /// Bumpless start: continue from the motor angle and a velocity reference.
    pub fn prime(&mut self, motor_angle: f64, omega_ref: f64) {
        self.vel_m.prime(motor_angle);
        self.model.set_output(omega_ref);
    }
}

/// The parameters of an impedance law on every joint, `(k_p: 3.0, j_model, d_model)`, each one
/// number for all joints or a list of one per joint; the model defaults to Table I's load.
/// What `impedance_force` and the graph task `impedance_law` take as a whole.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpedanceParams {
    /// Velocity P gain K_p [Nms/rad].
    pub k_p: PerJoint,
    /// Model impedance inertia [kg m²].
    #[serde(default = "table1_j_l_all")]
    pub j_model: PerJoint,
    /// Model impedance viscosity [Nms/rad].
    #[serde(default = "table1_d_l_all")]
    pub d_model: PerJoint,
}

impl Validate for ImpedanceParams {
    fn validate(&self) -> Result<(), String> {
        self.k_p.each("k_p", require_non_negative)?;
        self.j_model.each("j_model", require_positive)?;
        self.d_model.each("d_model", require_non_negative)
    }
}

impl ImpedanceParams {
    /// Lists must give one value per joint of a bench of `joints`.
    pub fn check_joints(&self, joints: u32) -> Result<(), String> {
        self.k_p.check_len("k_p", joints)?;
        self.j_model.check_len("j_model", joints)?;
        self.d_model.check_len("d_model", joints)
    }

    /// Joint j's law at period `t`.
    pub fn law(&self, j: usize, t: f64) -> ImpedanceLaw {
        ImpedanceLaw::new(self.k_p.get(j), self.j_model.get(j), self.d_model.get(j), t)
    }
}
