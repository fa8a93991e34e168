//! The disturbance observer of the external load torque, and the nominal plant it inverts.

use super::filters::{BackwardDiff, LowPass};
use crate::abi::{StepContext, require_non_negative, require_positive};
use crate::table1;

/// Nominal plant parameters a disturbance observer is built on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct NominalPlant {
    /// J_Mn [kg m²].
    pub j_m: f64,
    /// D_Mn [Nms/rad].
    pub d_m: f64,
    /// J_Ln [kg m²].
    pub j_l: f64,
    /// D_Ln [Nms/rad].
    pub d_l: f64,
}

impl Default for NominalPlant {
    /// Table I of the paper.
    fn default() -> Self {
        Self {
            j_m: table1::J_M,
            d_m: table1::D_M,
            j_l: table1::J_L,
            d_l: table1::D_L,
        }
    }
}

impl NominalPlant {
    /// Checks inertias > 0 and viscosities >= 0; the error names the field as
    /// `<prefix>.j_m` etc.
    pub fn validate(&self, prefix: &str) -> Result<(), String> {
        let name = |f: &str| format!("{prefix}.{f}");
        require_positive(&name("j_m"), self.j_m)?;
        require_positive(&name("j_l"), self.j_l)?;
        require_non_negative(&name("d_m"), self.d_m)?;
        require_non_negative(&name("d_l"), self.d_l)
    }
}

/// Table I load-side inertia J_L, the default model impedance inertia [kg m²] (a function
/// for `#[serde(default = ...)]`).
pub fn table1_j_l() -> f64 {
    table1::J_L
}

/// Table I load-side viscosity D_L, the default model impedance viscosity [Nms/rad] (a
/// function for `#[serde(default = ...)]`).
pub fn table1_d_l() -> f64 {
    table1::D_L
}

/// Which model the disturbance observer inverts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObserverModel {
    /// Rigid body J_all = J_M + J_L, D_all = D_M + D_L; motor encoder and torque command only.
    Rigid,
    /// Two-inertia ("double DOB"): both encoders and the torque command.
    TwoInertia,
}

/// Disturbance observer for the external load torque d_L.
///
/// raw[k] = J_Ln a_L + D_Ln ω_L + J_Mn a_M + D_Mn ω_M − T_M*[k−1] (two-inertia) or
/// (J_Mn + J_Ln) a_M + (D_Mn + D_Ln) ω_M − T_M*[k−1] (rigid), with ω and a backward differences
/// of the encoder angles, and d̂_L = Q(raw), Q a first-order low-pass. The two-inertia sum is
/// exact for the plant J_M ω̇_M + J_L ω̇_L + D_M ω_M + D_L ω_L = T_M + d_L whatever the shaft does;
/// the rigid one is exact only while motor and load move together.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceObserver {
    model: ObserverModel,
    n: NominalPlant,
    vel_m: BackwardDiff,
    vel_l: BackwardDiff,
    acc_m: BackwardDiff,
    acc_l: BackwardDiff,
    q: LowPass,
    last_torque: f64,
    period_s: f64,
}

impl DisturbanceObserver {
    /// An observer with Q cutoff `q_cutoff_hz`, sampled every `period_s`.
    pub fn new(model: ObserverModel, n: NominalPlant, q_cutoff_hz: f64, period_s: f64) -> Self {
        Self {
            model,
            n,
            vel_m: BackwardDiff::new(period_s),
            vel_l: BackwardDiff::new(period_s),
            acc_m: BackwardDiff::new(period_s),
            acc_l: BackwardDiff::new(period_s),
            q: LowPass::new(q_cutoff_hz, period_s),
            last_torque: 0.0,
            period_s,
        }
    }

    /// Feeds the encoder angles of this sample; returns d̂_L [Nm]. Call [`Self::applied`]
    /// with the torque command sent afterwards. Velocities, accelerations and Q all step by
    /// the actual interval in `ctx`.
    #[inline]
    pub fn step(&mut self, motor_angle: f64, load_angle: f64, ctx: &StepContext) -> f64 {
        let w_m = self.vel_m.step(motor_angle, ctx);
        let w_l = self.vel_l.step(load_angle, ctx);
        let a_m = self.acc_m.step(w_m, ctx);
        let a_l = self.acc_l.step(w_l, ctx);
        let n = &self.n;
        let raw = match self.model {
            ObserverModel::TwoInertia => {
                n.j_l * a_l + n.d_l * w_l + n.j_m * a_m + n.d_m * w_m - self.last_torque
            }
            ObserverModel::Rigid => {
                (n.j_m + n.j_l) * a_m + (n.d_m + n.d_l) * w_m - self.last_torque
            }
        };
        self.q.step(raw, ctx)
    }

    /// Changes model, nominal plant and Q, keeping the differentiators and the estimate.
    pub fn retune(
        &mut self,
        model: ObserverModel,
        n: NominalPlant,
        q_cutoff_hz: f64,
        period_s: f64,
    ) {
        self.model = model;
        self.n = n;
        self.period_s = period_s;
        self.q.retune(q_cutoff_hz, period_s);
    }

    /// Records the torque command T_M* that goes out this cycle (used next cycle).
    #[inline]
    pub fn applied(&mut self, torque_ref: f64) {
        self.last_torque = torque_ref;
    }

    /// The current estimate d̂_L [Nm].
    pub fn estimate(&self) -> f64 {
        self.q.output()
    }

    /// Bumpless start of joint `j` from the recent samples (oldest first; nothing to do when
    /// empty) and the last command: [`Self::prime`] from the last two samples' angles, the
    /// last torque and the last command's d̂_L diagnostic (0 when it has none).
    pub fn start(
        &mut self,
        history: &[crate::sample::SensorSample],
        last_command: Option<&crate::sample::ActuatorCommand>,
        j: usize,
    ) {
        let Some(last) = history.last() else { return };
        let prev = (history.len() >= 2).then(|| &history[history.len() - 2]);
        let angles =
            |s: &crate::sample::SensorSample| (s.joints[j].motor_angle, s.joints[j].load_angle);
        let torque = last_command.map_or(0.0, |c| c.torque_ref[j]);
        let d_hat = last_command
            .map(|c| c.diag[j][crate::sample::DIAG_D_HAT])
            .filter(|v| v.is_finite())
            .unwrap_or(0.0);
        self.prime(prev.map(angles), angles(last), torque, d_hat);
    }

    /// Primes the differentiators from the last two samples' angles `(θ_M, θ_L)` (`prev` may
    /// be `None` at the start of a run) and the last command, so a start in the middle of a run
    /// has no derivative spike; the estimate starts at `d_hat`.
    pub fn prime(
        &mut self,
        prev: Option<(f64, f64)>,
        last: (f64, f64),
        last_torque: f64,
        d_hat: f64,
    ) {
        if let Some((pm, pl)) = prev {
            // The history's spacing is taken as nominal, as the start contract says nothing
            // about gaps in it.
            let ctx = StepContext::nominal(self.period_s);
            self.vel_m.prime(pm);
            self.vel_l.prime(pl);
            self.acc_m.prime(self.vel_m.step(last.0, &ctx));
            self.acc_l.prime(self.vel_l.step(last.1, &ctx));
        } else {
            self.vel_m.prime(last.0);
            self.vel_l.prime(last.1);
        }
        self.last_torque = last_torque;
        self.q.set_output(d_hat);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Exact samples of a linear two-inertia plant (no backlash) under a constant disturbance
    /// and a known torque; the observer must converge to that disturbance.
    fn linear_two_inertia(d_l: f64, steps: usize) -> (Vec<(f64, f64)>, Vec<f64>) {
        let n = NominalPlant::default();
        let k = table1::K;
        let dt = 1e-6; // fine RK4 steps, 100 per sample
        let mut x = [0.0f64; 4]; // θ_M, ω_M, θ_L, ω_L
        let (mut angles, mut torques) = (Vec::new(), Vec::new());
        let f = |x: &[f64; 4], tm: f64| {
            let ts = k * (x[0] - x[2]);
            [
                x[1],
                (tm - n.d_m * x[1] - ts) / n.j_m,
                x[3],
                (ts + d_l - n.d_l * x[3]) / n.j_l,
            ]
        };
        for s in 0..steps {
            angles.push((x[0], x[2]));
            let tm = 0.01 * (s as f64 * 1e-4 * 20.0).sin();
            torques.push(tm);
            for _ in 0..100 {
                let add = |a: &[f64; 4], b: &[f64; 4], h: f64| {
                    [
                        a[0] + h * b[0],
                        a[1] + h * b[1],
                        a[2] + h * b[2],
                        a[3] + h * b[3],
                    ]
                };
                let k1 = f(&x, tm);
                let k2 = f(&add(&x, &k1, dt / 2.0), tm);
                let k3 = f(&add(&x, &k2, dt / 2.0), tm);
                let k4 = f(&add(&x, &k3, dt), tm);
                for i in 0..4 {
                    x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
            }
        }
        (angles, torques)
    }

    #[test]
    fn two_inertia_observer_converges_to_constant_disturbance() {
        let d_l = 0.015;
        let (angles, torques) = linear_two_inertia(d_l, 4000);
        let mut two = DisturbanceObserver::new(
            ObserverModel::TwoInertia,
            NominalPlant::default(),
            30.0,
            1e-4,
        );
        let mut rigid =
            DisturbanceObserver::new(ObserverModel::Rigid, NominalPlant::default(), 30.0, 1e-4);
        let (mut e_two, mut e_rigid) = (0.0f64, 0.0f64);
        let ctx = StepContext::nominal(1e-4);
        for (k, (&(tm_angle, tl_angle), &tq)) in angles.iter().zip(&torques).enumerate() {
            let a = two.step(tm_angle, tl_angle, &ctx);
            let b = rigid.step(tm_angle, tl_angle, &ctx);
            two.applied(tq);
            rigid.applied(tq);
            if k > 2000 {
                // After 0.2 s (≈ 38 time constants of Q) the transient has gone.
                e_two = e_two.max((a - d_l).abs());
                e_rigid = e_rigid.max((b - d_l).abs());
            }
        }
        // Backward differences of a sampled ZOH input lag by half a sample; allow 1 %.
        assert!(e_two < 0.01 * d_l, "two-inertia error {e_two}");
        assert!(
            e_rigid > 3.0 * e_two,
            "rigid {e_rigid} vs two-inertia {e_two}"
        );
    }

    /// Motor and load turning together at a constant velocity with no torque: d̂_L settles
    /// at (D_M + D_L)·ω, and skipped samples must not kick it (the accelerations stay zero).
    #[test]
    fn observer_estimate_has_no_spike_over_skipped_samples() {
        let (t, w) = (1e-4, 3.0);
        let n = NominalPlant::default();
        for model in [ObserverModel::TwoInertia, ObserverModel::Rigid] {
            let mut dob = DisturbanceObserver::new(model, n, 30.0, t);
            let expect = (n.d_m + n.d_l) * w;
            let mut k = 0u64;
            dob.prime(None, (0.0, 0.0), 0.0, expect);
            let gaps = std::iter::repeat_n(0, 5).chain([3, 0, 0, 9, 0, 1, 0, 0]);
            for (i, skipped) in gaps.enumerate() {
                k += skipped + 1;
                let ctx = StepContext::after_skipping(t, skipped);
                let theta = w * k as f64 * t;
                let d_hat = dob.step(theta, theta, &ctx);
                // The first step has no velocity yet for the accelerations to start from.
                if i >= 2 {
                    assert_relative_eq!(d_hat, expect, max_relative = 1e-6);
                }
            }
        }
    }
}
