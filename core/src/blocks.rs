//! Discrete-time building blocks shared by every controller plug-in.
//!
//! One implementation each, unit-tested against the analytic response, so that two plug-ins
//! that both "low-pass at 1 kHz" really do the same thing.
//!
//! ```
//! use backdrive_core::blocks::LowPass;
//! let mut f = LowPass::new(1000.0, 1e-4);
//! let y = f.step(1.0);
//! assert!(y > 0.0 && y < 1.0);
//! ```

/// First-order low-pass 1/(τs + 1), discretised exactly for a piecewise-constant input:
/// y[k] = a·y[k−1] + (1 − a)·u[k], a = e^(−T/τ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    a: f64,
    y: f64,
}

impl LowPass {
    /// A filter with cutoff `cutoff_hz` sampled every `period_s`; `cutoff_hz = ∞` passes through.
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        let a = if cutoff_hz.is_infinite() {
            0.0
        } else {
            (-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp()
        };
        Self { a, y: 0.0 }
    }

    /// Feeds one input and returns the new output.
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        self.y = self.a * self.y + (1.0 - self.a) * u;
        self.y
    }

    /// Current output.
    pub fn output(&self) -> f64 {
        self.y
    }

    /// Sets the state, e.g. for a bumpless start.
    pub fn set_output(&mut self, y: f64) {
        self.y = y;
    }

    /// The pole `a`.
    pub fn pole(&self) -> f64 {
        self.a
    }

    /// Changes the cutoff, keeping the output (no bump).
    pub fn retune(&mut self, cutoff_hz: f64, period_s: f64) {
        let y = self.y;
        *self = Self::new(cutoff_hz, period_s);
        self.y = y;
    }
}

/// Backward difference (x[k] − x[k−1]) / T; the first call returns 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackwardDiff {
    inv_t: f64,
    prev: Option<f64>,
}

impl BackwardDiff {
    /// A differentiator for samples every `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            inv_t: 1.0 / period_s,
            prev: None,
        }
    }

    /// Feeds one sample and returns the difference quotient.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let d = match self.prev {
            Some(p) => (x - p) * self.inv_t,
            None => 0.0,
        };
        self.prev = Some(x);
        d
    }

    /// Primes the previous sample so the next step continues without a spike.
    pub fn prime(&mut self, x: f64) {
        self.prev = Some(x);
    }

    /// Forgets the previous sample.
    pub fn reset(&mut self) {
        self.prev = None;
    }
}

/// The model impedance 1/(J s + D) as a velocity reference generator, discretised exactly for
/// an input held over the coming period (zero-order hold): `step(u)` returns the model's
/// velocity one period after `u` was applied, ω[k+1] = a·ω[k] + (1 − a)/D · u[k],
/// a = e^(−D T / J). With D = 0 it is the integrator ω[k+1] = ω[k] + T/J · u[k].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelImpedance {
    a: f64,
    b: f64,
    y: f64,
}

impl ModelImpedance {
    /// Impedance with inertia `j` [kg m²] and viscosity `d` [Nms/rad], sampled every `period_s`.
    pub fn new(j: f64, d: f64, period_s: f64) -> Self {
        let (a, b) = if d > 0.0 {
            let a = (-d * period_s / j).exp();
            (a, (1.0 - a) / d)
        } else {
            (1.0, period_s / j)
        };
        Self { a, b, y: 0.0 }
    }

    /// Feeds the torque `u` [Nm] held over the next period; returns the velocity [rad/s].
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        self.y = self.a * self.y + self.b * u;
        self.y
    }

    /// Current output.
    pub fn output(&self) -> f64 {
        self.y
    }

    /// Sets the state (bumpless start).
    pub fn set_output(&mut self, y: f64) {
        self.y = y;
    }

    /// Changes the impedance, keeping the current velocity.
    pub fn retune(&mut self, j: f64, d: f64, period_s: f64) {
        let y = self.y;
        *self = Self::new(j, d, period_s);
        self.y = y;
    }
}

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
            j_m: 1.03e-3,
            d_m: 8.00e-3,
            j_l: 0.870e-3,
            d_l: 1.71e-3,
        }
    }
}

/// Table I load-side inertia J_L, the default model impedance inertia [kg m²].
pub fn table1_j_l() -> f64 {
    NominalPlant::default().j_l
}

/// Table I load-side viscosity D_L, the default model impedance viscosity [Nms/rad].
pub fn table1_d_l() -> f64 {
    NominalPlant::default().d_l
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
}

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

    /// Returns (T_M*, ω_L*) for external torque `d` and the motor encoder angle.
    #[inline]
    pub fn step(&mut self, d: f64, motor_angle: f64) -> (f64, f64) {
        let w_ref = self.model.step(d);
        let w_m = self.vel_m.step(motor_angle);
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
        history: &[crate::sample::SensorSample],
        last_command: Option<&crate::sample::ActuatorCommand>,
        j: usize,
        period_s: f64,
    ) {
        let Some(last) = history.last() else { return };
        let w_ref = last_command
            .map(|c| c.diag[j][crate::sample::DIAG_OMEGA_L_REF])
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
        }
    }

    /// Feeds the encoder angles of this sample; returns d̂_L [Nm]. Call [`Self::applied`]
    /// with the torque command sent afterwards.
    #[inline]
    pub fn step(&mut self, motor_angle: f64, load_angle: f64) -> f64 {
        let w_m = self.vel_m.step(motor_angle);
        let w_l = self.vel_l.step(load_angle);
        let a_m = self.acc_m.step(w_m);
        let a_l = self.acc_l.step(w_l);
        let n = &self.n;
        let raw = match self.model {
            ObserverModel::TwoInertia => {
                n.j_l * a_l + n.d_l * w_l + n.j_m * a_m + n.d_m * w_m - self.last_torque
            }
            ObserverModel::Rigid => {
                (n.j_m + n.j_l) * a_m + (n.d_m + n.d_l) * w_m - self.last_torque
            }
        };
        self.q.step(raw)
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
            self.vel_m.prime(pm);
            self.vel_l.prime(pl);
            self.acc_m.prime(self.vel_m.step(last.0));
            self.acc_l.prime(self.vel_l.step(last.1));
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

    #[test]
    fn lowpass_step_response_matches_continuous_solution() {
        let (fc, t) = (30.0, 1e-4);
        let tau = 1.0 / (2.0 * std::f64::consts::PI * fc);
        let mut f = LowPass::new(fc, t);
        for k in 1..=2000 {
            let y = f.step(1.0);
            // A constant input is exactly piecewise constant, so the samples are exact.
            assert_relative_eq!(y, 1.0 - (-(k as f64) * t / tau).exp(), epsilon = 1e-12);
        }
    }

    #[test]
    fn model_impedance_matches_continuous_solution() {
        let (j, d, t) = (0.87e-3, 1.71e-3, 1e-4);
        let u = 0.02;
        let mut m = ModelImpedance::new(j, d, t);
        for k in 1..=5000 {
            let y = m.step(u);
            let tk = k as f64 * t;
            assert_relative_eq!(y, u / d * (1.0 - (-tk * d / j).exp()), max_relative = 1e-10);
        }
        let mut pure = ModelImpedance::new(j, 0.0, t);
        for k in 1..=10 {
            assert_relative_eq!(pure.step(u), u / j * k as f64 * t, max_relative = 1e-12);
        }
    }

    /// Exact samples of a linear two-inertia plant (no backlash) under a constant disturbance
    /// and a known torque; the observer must converge to that disturbance.
    fn linear_two_inertia(d_l: f64, steps: usize) -> (Vec<(f64, f64)>, Vec<f64>) {
        let n = NominalPlant::default();
        let k = 99.0;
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
        for (k, (&(tm_angle, tl_angle), &tq)) in angles.iter().zip(&torques).enumerate() {
            let a = two.step(tm_angle, tl_angle);
            let b = rigid.step(tm_angle, tl_angle);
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

    #[test]
    fn backward_diff_of_ramp_is_slope() {
        let mut d = BackwardDiff::new(1e-3);
        assert_eq!(d.step(0.0), 0.0);
        for k in 1..10 {
            assert_relative_eq!(d.step(2.5 * k as f64 * 1e-3), 2.5, epsilon = 1e-9);
        }
    }
}
