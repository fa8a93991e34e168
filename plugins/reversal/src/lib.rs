//! `reversal`: motor-side velocity control whose reference reverses direction repeatedly —
//! the excitation of the paper's backlash identification (Yamada & Fujimoto, Section II.B).
//!
//! T_M* = K_p(ω* − ω_M) + K_i∫(ω* − ω_M)dt, with ω_M the backward difference of the motor
//! encoder. The reference ω* is +`speed` on [0, `half_period_s`), then changes sign every
//! `half_period_s` until it has reversed `reversals` times; it stays in its last direction for
//! one more half period and is zero after that (the run may end earlier). At each reversal the
//! motor decelerates faster than the load's friction can slow the load, so the load separates
//! from the motor side, crosses the backlash and is hit again by the motor coming the other way:
//! `backdrive backlash-id` reads the width from the two encoders.
//!
//! Only the motor encoder is used, so the loop does not know about the backlash. A stiff velocity
//! loop also damps the impact (the motor yields like a damper of about K_p), which keeps the load
//! from rattling across the gap after it is hit.
//!
//! Parameters (RON in the experiment, all required):
//! `(speed: 0.2, half_period_s: 0.25, reversals: 8, k_p: 0.3, k_i: 3.0)` — ω* [rad/s],
//! half period [s], number of reversals, K_p [Nms/rad], K_i [Nm/rad]. Every joint follows the
//! same reference; `k_p` and `k_i` are each one number for every joint or a list of one per
//! joint.
//! Diagnostics: `DIAG_AUX0` = ω* [rad/s], `DIAG_AUX1` = the measured ω_M [rad/s].
//! The crate depends on `backdrive-sdk` and `serde` only.

use backdrive_sdk::abi::{
    Controller, CreateInfo, StepContext, Validate, require_non_negative, require_positive,
};
use backdrive_sdk::blocks::BackwardDiff;
use backdrive_sdk::per_joint::PerJoint;
use backdrive_sdk::sample::{ActuatorCommand, DIAG_AUX0, DIAG_AUX1, MAX_JOINTS, SensorSample};

/// Parameters of the reversing velocity loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Magnitude of the motor velocity reference ω* [rad/s].
    pub speed: f64,
    /// Time between reversals [s].
    pub half_period_s: f64,
    /// Number of direction changes.
    pub reversals: u32,
    /// Proportional gain K_p [Nms/rad], per joint.
    pub k_p: PerJoint,
    /// Integral gain K_i [Nm/rad], per joint.
    pub k_i: PerJoint,
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        require_positive("speed", self.speed)?;
        require_positive("half_period_s", self.half_period_s)?;
        self.k_p.each("k_p", require_positive)?;
        self.k_i.each("k_i", require_non_negative)?;
        if self.reversals == 0 {
            return Err("`reversals` must be at least 1, got 0".into());
        }
        Ok(())
    }
}

impl Params {
    /// The velocity reference ω* at plant time `t` [s]: +speed, −speed, … for `reversals`
    /// direction changes, the last direction for one more half period, then zero.
    pub fn reference(&self, t: f64) -> f64 {
        if t < 0.0 {
            return 0.0;
        }
        let segment = (t / self.half_period_s).floor();
        if segment > f64::from(self.reversals) {
            0.0
        } else if segment % 2.0 == 0.0 {
            self.speed
        } else {
            -self.speed
        }
    }

    /// Plant time of the `i`-th reversal (1-based) [s].
    pub fn reversal_time(&self, i: u32) -> f64 {
        f64::from(i) * self.half_period_s
    }

    /// Plant time at which the reference becomes zero [s]: the run needs at least this long.
    pub fn end_time(&self) -> f64 {
        self.reversal_time(self.reversals + 1)
    }
}

/// The controller: per joint a differentiator of the motor angle and the PI's integral.
pub struct Reversal {
    p: Params,
    vel: [BackwardDiff; MAX_JOINTS],
    integral: [f64; MAX_JOINTS],
}

impl Controller for Reversal {
    const NAME: &'static str = "reversal";
    type Params = Params;

    fn new(p: Params, info: &CreateInfo) -> Result<Self, String> {
        p.k_p.check_len("k_p", info.joint_count)?;
        p.k_i.check_len("k_i", info.joint_count)?;
        Ok(Self {
            p,
            vel: [BackwardDiff::new(info.period_s); MAX_JOINTS],
            integral: [0.0; MAX_JOINTS],
        })
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        // Bumpless: continue differentiating from the last angle, and let the integral carry
        // the torque that was being applied.
        if let Some(last) = history.last() {
            for (v, j) in self.vel.iter_mut().zip(&last.joints) {
                v.prime(j.motor_angle);
            }
        }
        if let Some(c) = last_command {
            self.integral = c.torque_ref;
        }
        Ok(())
    }

    fn process(
        &mut self,
        ctx: &StepContext,
        input: &SensorSample,
        out: &mut ActuatorCommand,
    ) -> Result<(), String> {
        // Real-time path: arithmetic on fixed arrays only, nothing allocated.
        let reference = self.p.reference(input.time);
        for j in 0..(input.joint_count as usize).min(MAX_JOINTS) {
            let omega = self.vel[j].step(input.joints[j].motor_angle, ctx);
            let error = reference - omega;
            self.integral[j] += self.p.k_i.get(j) * error * ctx.interval_s;
            out.torque_ref[j] = self.p.k_p.get(j) * error + self.integral[j];
            out.diag[j][DIAG_AUX0] = reference;
            out.diag[j][DIAG_AUX1] = omega;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }
}

backdrive_sdk::export_controller!(Reversal);

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn params() -> Params {
        Reversal::parse_params(
            r#"{"speed": 0.2, "half_period_s": 0.25, "reversals": 3, "k_p": 0.3, "k_i": 3.0}"#,
        )
        .unwrap()
    }

    #[test]
    fn reference_reverses_the_given_number_of_times_then_stops() {
        let p = params();
        let at = |t: f64| p.reference(t);
        assert_eq!(
            [at(0.0), at(0.1), at(0.3), at(0.6), at(0.8), at(1.01)],
            [0.2, 0.2, -0.2, 0.2, -0.2, 0.0]
        );
        assert_relative_eq!(p.end_time(), 1.0);
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = Reversal::parse_params(
            r#"{"speed": 0.2, "half_period_s": 0.25, "reversals": 0, "k_p": 0.3, "k_i": 3.0}"#,
        )
        .unwrap_err();
        assert!(e.contains("`reversals`"), "{e}");
        let e = Reversal::parse_params(
            r#"{"speed": -1, "half_period_s": 0.25, "reversals": 2, "k_p": 0.3, "k_i": 3.0}"#,
        )
        .unwrap_err();
        assert!(e.contains("`speed`"), "{e}");
    }

    /// On a motor that turns at exactly the reference, the error is zero: the torque is the
    /// integral alone, and the proportional part answers a velocity error with K_p.
    #[test]
    fn pi_acts_on_the_backward_difference_of_the_motor_angle() {
        let (t, p) = (1e-4, params());
        let info = CreateInfo {
            period_s: t,
            joint_count: 1,
            reserved: 0,
        };
        let mut c = Reversal::new(p, &info).unwrap();
        let mut torques = Vec::new();
        for k in 0..5u64 {
            let mut s = SensorSample {
                cycle: k,
                time: k as f64 * t,
                joint_count: 1,
                ..Default::default()
            };
            // 0.1 rad/s slower than the reference.
            s.joints[0].motor_angle = 0.1 * k as f64 * t;
            let mut out = ActuatorCommand::answering(&s);
            c.process(&StepContext::nominal(t), &s, &mut out).unwrap();
            torques.push(out.torque_ref[0]);
            assert_eq!(out.diag[0][DIAG_AUX0], 0.2);
        }
        // From the second sample on the error is 0.1 rad/s: K_p·0.1 plus a growing integral.
        for k in 2..5 {
            assert_relative_eq!(torques[k] - torques[k - 1], 3.0 * 0.1 * t, epsilon = 1e-12);
        }
        assert_relative_eq!(
            torques[4],
            0.3 * 0.1 + 3.0 * (0.2 * t + 0.1 * 4.0 * t),
            epsilon = 1e-12
        );
    }
}
