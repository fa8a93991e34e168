//! The velocity-based impedance law every impedance plug-in shares.

use super::filters::{BackwardDiff, ModelImpedance};
use crate::abi::StepContext;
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
