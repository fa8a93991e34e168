//! `pd_torsional`: the proposed method of Yamada & Fujimoto — PD control of the torsional angle.
//!
//! T_M* = K'(θ_L − θ_M) + K_d(ω_L − ω_M): a virtual spring and damper between the motor and the
//! load, so the motor follows the load inside the backlash and the load never hits it. The
//! velocities are backward differences of the encoder angles; the derivative term goes through
//! a first-order low-pass ("pseudo differential", 1 kHz in the paper).
//!
//! Parameters (RON in the experiment, all required):
//! `(k_p: 31.2, k_d: 0.243, derivative_cutoff_hz: 1000.0)` — K' [Nm/rad], K_d [Nms/rad], cutoff [Hz].
//! Each is one number for every joint or a list of one per joint ([`PerJoint`]).

use backdrive_sdk::abi::{
    Controller, CreateInfo, StepContext, Validate, require_non_negative, require_positive,
};
use backdrive_sdk::blocks::{BackwardDiff, LowPass};
use backdrive_sdk::per_joint::PerJoint;
use backdrive_sdk::sample::{ActuatorCommand, MAX_JOINTS, SensorSample};

/// Gains of the torsional PD, per joint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// K' [Nm/rad].
    pub k_p: PerJoint,
    /// K_d [Nms/rad].
    pub k_d: PerJoint,
    /// Cutoff of the derivative low-pass [Hz].
    pub derivative_cutoff_hz: PerJoint,
}

impl Validate for Params {
    fn validate(&self) -> Result<(), String> {
        self.k_p.each("k_p", require_non_negative)?;
        self.k_d.each("k_d", require_non_negative)?;
        self.derivative_cutoff_hz
            .each("derivative_cutoff_hz", require_positive)
    }
}

impl Params {
    /// Lists must give one value per joint of a bench of `joints`.
    fn check_joints(&self, joints: u32) -> Result<(), String> {
        self.k_p.check_len("k_p", joints)?;
        self.k_d.check_len("k_d", joints)?;
        self.derivative_cutoff_hz
            .check_len("derivative_cutoff_hz", joints)
    }
}

/// The controller state per joint: differentiator and derivative filter of Δθ.
pub struct PdTorsional {
    p: Params,
    period: f64,
    diff: [BackwardDiff; MAX_JOINTS],
    lpf: [LowPass; MAX_JOINTS],
}

impl PdTorsional {
    fn with(p: Params, period: f64) -> Self {
        Self {
            p,
            period,
            diff: [BackwardDiff::new(period); MAX_JOINTS],
            lpf: std::array::from_fn(|j| LowPass::new(p.derivative_cutoff_hz.get(j), period)),
        }
    }
}

impl Controller for PdTorsional {
    const NAME: &'static str = "pd_torsional";
    type Params = Params;

    fn new(params: Params, info: &CreateInfo) -> Result<Self, String> {
        params.check_joints(info.joint_count)?;
        Ok(Self::with(params, info.period_s))
    }

    fn start(
        &mut self,
        history: &[SensorSample],
        _last_command: Option<&ActuatorCommand>,
    ) -> Result<(), String> {
        // Prime the differentiator with the last Δθ and the filter with the last rate, so the
        // first step continues the motion without a derivative spike.
        let Some(last) = history.last() else {
            return Ok(());
        };
        let dtheta = |s: &SensorSample, j: usize| s.joints[j].motor_angle - s.joints[j].load_angle;
        for j in 0..(last.joint_count as usize).min(MAX_JOINTS) {
            if history.len() >= 2 {
                let prev = &history[history.len() - 2];
                self.lpf[j].set_output((dtheta(last, j) - dtheta(prev, j)) / self.period);
            } else {
                // One sample (a driver that came back, its plant restarted): no rate is known,
                // and the filter's old one belongs to the plant before the loss.
                self.lpf[j].set_output(0.0);
            }
            self.diff[j].prime(dtheta(last, j));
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
            let dtheta = js.motor_angle - js.load_angle;
            // d/dt Δθ = ω_M − ω_L from the backward difference of the encoder angles.
            let rate = self.lpf[j].step(self.diff[j].step(dtheta, ctx), ctx);
            out.torque_ref[j] = -self.p.k_p.get(j) * dtheta - self.p.k_d.get(j) * rate;
        }
        Ok(())
    }

    fn params_mut(&mut self) -> &mut Params {
        &mut self.p
    }

    fn swap_params(&mut self, params: &mut Params) {
        std::mem::swap(&mut self.p, params);
        for (j, f) in self.lpf.iter_mut().enumerate() {
            f.retune(self.p.derivative_cutoff_hz.get(j), self.period);
        }
    }
}

backdrive_sdk::export_controller!(PdTorsional);

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn ctrl() -> PdTorsional {
        let info = CreateInfo {
            period_s: 1e-4,
            joint_count: 1,
            reserved: 0,
        };
        let p = PdTorsional::parse_params(
            r#"{"k_p": 31.2, "k_d": 0.243, "derivative_cutoff_hz": 1000.0}"#,
        )
        .unwrap();
        PdTorsional::new(p, &info).unwrap()
    }

    fn nominal() -> StepContext {
        StepContext::nominal(1e-4)
    }

    fn sample(theta_m: f64, theta_l: f64) -> SensorSample {
        let mut s = SensorSample {
            joint_count: 1,
            ..Default::default()
        };
        s.joints[0].motor_angle = theta_m;
        s.joints[0].load_angle = theta_l;
        s
    }

    #[test]
    fn spring_term_pulls_motor_towards_load() {
        let mut c = ctrl();
        let s = sample(0.0, 0.002);
        let mut out = ActuatorCommand::answering(&s);
        c.process(&nominal(), &s, &mut out).unwrap();
        // First step: no derivative yet, pure K'(θ_L − θ_M).
        assert_relative_eq!(out.torque_ref[0], 31.2 * 0.002, epsilon = 1e-12);
    }

    #[test]
    fn damper_term_is_filtered_backward_difference() {
        let mut c = ctrl();
        let (t, rate) = (1e-4, 0.5); // load runs ahead at 0.5 rad/s
        let a = (-2.0 * std::f64::consts::PI * 1000.0 * t).exp();
        let mut filt = 0.0;
        for k in 0..50 {
            let s = sample(0.0, rate * k as f64 * t);
            let mut out = ActuatorCommand::answering(&s);
            c.process(&nominal(), &s, &mut out).unwrap();
            let d = if k == 0 { 0.0 } else { -rate };
            filt = a * filt + (1.0 - a) * d;
            let expect = -31.2 * (-rate * k as f64 * t) - 0.243 * filt;
            assert_relative_eq!(out.torque_ref[0], expect, epsilon = 1e-12);
        }
    }

    #[test]
    fn gain_swap_keeps_filter_state() {
        let mut c = ctrl();
        let (t, rate) = (1e-4, 0.5);
        for k in 0..20 {
            let s = sample(0.0, rate * k as f64 * t);
            c.process(&nominal(), &s, &mut ActuatorCommand::answering(&s))
                .unwrap();
        }
        let filtered = c.lpf[0].output();
        let mut p = Params {
            k_p: 40.0.into(),
            k_d: 0.243.into(),
            derivative_cutoff_hz: 1000.0.into(),
        };
        c.swap_params(&mut p);
        assert_eq!(p.k_p.get(0), 31.2, "old parameters handed back");
        assert_eq!(c.lpf[0].output(), filtered);
        let s = sample(0.0, rate * 20.0 * t);
        let mut out = ActuatorCommand::answering(&s);
        c.process(&nominal(), &s, &mut out).unwrap();
        let a = (-2.0 * std::f64::consts::PI * 1000.0 * t).exp();
        let d = a * filtered + (1.0 - a) * -rate;
        assert_relative_eq!(
            out.torque_ref[0],
            40.0 * rate * 20.0 * t - 0.243 * d,
            epsilon = 1e-12
        );
    }

    /// A restarted plant starts elsewhere: the bumpless restart from its first sample gives no
    /// derivative spike across the jump and no rate left over from the old plant.
    #[test]
    fn restart_from_one_sample_gives_no_derivative_spike() {
        let mut c = ctrl();
        let (t, rate) = (1e-4, 0.5);
        for k in 0..50 {
            let s = sample(0.0, rate * k as f64 * t);
            c.process(
                &StepContext::nominal(t),
                &s,
                &mut ActuatorCommand::answering(&s),
            )
            .unwrap();
        }
        assert!(
            c.lpf[0].output().abs() > 0.1,
            "the old plant left a rate behind"
        );
        // The new plant's first sample: Δθ jumps from −2.45 mrad to +4 mrad, then holds.
        let first = sample(0.004, 0.0);
        c.start(&[first], None).unwrap();
        let mut out = ActuatorCommand::answering(&first);
        c.process(&StepContext::nominal(t), &first, &mut out)
            .unwrap();
        assert_relative_eq!(out.torque_ref[0], -31.2 * 0.004, epsilon = 1e-12);
    }

    /// Gains given as lists: each joint runs its own gains, the same arithmetic as a one-joint
    /// controller with that joint's scalars; a list of the wrong length is refused by name.
    #[test]
    fn per_joint_gains_act_on_their_own_joint() {
        let info = |n| CreateInfo {
            period_s: 1e-4,
            joint_count: n,
            reserved: 0,
        };
        let json =
            r#"{"k_p": [31.2, 20.0], "k_d": 0.243, "derivative_cutoff_hz": [1000.0, 300.0]}"#;
        let p = PdTorsional::parse_params(json).unwrap();
        let e = PdTorsional::new(p, &info(3)).err().unwrap();
        assert!(e.contains("`k_p`") && e.contains("3 joints"), "{e}");
        let mut two = PdTorsional::new(p, &info(2)).unwrap();
        let one = |k_p: f64, hz: f64| {
            let json = format!(r#"{{"k_p": {k_p}, "k_d": 0.243, "derivative_cutoff_hz": {hz}}}"#);
            PdTorsional::new(PdTorsional::parse_params(&json).unwrap(), &info(1)).unwrap()
        };
        let mut singles = [one(31.2, 1000.0), one(20.0, 300.0)];
        for k in 0..30 {
            let mut s = SensorSample {
                joint_count: 2,
                ..Default::default()
            };
            for j in 0..2 {
                s.joints[j].load_angle = (j as f64 + 1.0) * 0.3 * k as f64 * 1e-4;
            }
            let mut out = ActuatorCommand::answering(&s);
            two.process(&nominal(), &s, &mut out).unwrap();
            for (j, c) in singles.iter_mut().enumerate() {
                let alone = sample(0.0, s.joints[j].load_angle);
                let mut o = ActuatorCommand::answering(&alone);
                c.process(&nominal(), &alone, &mut o).unwrap();
                assert_eq!(out.torque_ref[j], o.torque_ref[0], "joint {j} cycle {k}");
            }
        }
        let e =
            PdTorsional::parse_params(r#"{"k_p": [1, -1], "k_d": 0.1, "derivative_cutoff_hz": 1}"#)
                .err()
                .unwrap();
        assert!(e.contains("k_p[1]"), "{e}");
    }

    #[test]
    fn bad_params_are_refused_with_the_field_name() {
        let e = PdTorsional::parse_params(r#"{"k_p": 1.0, "k_d": 0.1}"#)
            .err()
            .unwrap();
        assert!(e.contains("derivative_cutoff_hz"), "{e}");
        let e = PdTorsional::parse_params(
            r#"{"k_p": 1.0, "k_d": 0.1, "derivative_cutoff_hz": 1.0, "kq": 2}"#,
        )
        .err()
        .unwrap();
        assert!(e.contains("kq"), "{e}");
        let e =
            PdTorsional::parse_params(r#"{"k_p": -1.0, "k_d": 0.1, "derivative_cutoff_hz": 1.0}"#)
                .err()
                .unwrap();
        assert!(e.contains("k_p"), "{e}");
    }

    /// The load runs ahead at a constant rate and samples are skipped now and then: the
    /// filtered derivative follows the continuous first-order response to the constant
    /// rate −0.5 rad/s at every sample instant, with no (skipped + 1)× spike.
    #[test]
    fn derivative_term_has_no_spike_over_skipped_samples() {
        let mut c = ctrl();
        let (t, rate) = (1e-4, 0.5);
        let w = 2.0 * std::f64::consts::PI * 1000.0;
        let mut k = 0u64;
        let gaps = [0, 0, 0, 3, 0, 0, 8, 0, 1, 0, 0, 25, 0];
        for (i, skipped) in gaps.into_iter().enumerate() {
            k += if i == 0 { 0 } else { skipped + 1 };
            let s = sample(0.0, rate * k as f64 * t);
            let mut out = ActuatorCommand::answering(&s);
            c.process(&StepContext::after_skipping(t, skipped), &s, &mut out)
                .unwrap();
            // The rate input is −0.5 from the second sample (cycle 1) on, held in between.
            let since = (k as f64 - 1.0).max(0.0) * t;
            let filt = if k == 0 {
                0.0
            } else {
                -rate * (1.0 - (-w * (since + t)).exp())
            };
            let expect = 31.2 * rate * k as f64 * t - 0.243 * filt;
            assert_relative_eq!(out.torque_ref[0], expect, max_relative = 1e-9);
        }
    }
}
