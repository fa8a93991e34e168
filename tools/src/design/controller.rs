//! The controllers' arithmetic as linear discrete state space, step for step as the plug-ins
//! run it (`plugins/pd_torsional`, `plugins/impedance_dob`, `plugins/impedance_force` and the
//! SDK blocks they use): backward differences over the period, the first-order low-pass
//! y[k] = a·y[k−1] + (1 − a)·u[k], the model impedance ω[k] = a·ω[k−1] + b·d̂[k], and the
//! observer's T_M*[k−1]. The filter coefficients come from the SDK blocks themselves.
//!
//! A controller is ξ[k+1] = A ξ[k] + B y[k], u[k] = C ξ[k] + D y[k] with y = [θ_M, θ_L]. It is
//! written as rows over [ξ; y] ("what each quantity is, in terms of the stored states and the
//! new sample"), which keeps each plug-in's `step` readable line by line below.

use backdrive_core::abi::StepContext;
use backdrive_core::blocks::{LowPass, ModelImpedance, NominalPlant, ObserverModel};
use nalgebra::{DMatrix, RowDVector};

/// A linear discrete controller with inputs [θ_M, θ_L] and output T_M*.
#[derive(Debug, Clone)]
pub struct DiscreteController {
    /// State update from the states.
    pub a: DMatrix<f64>,
    /// State update from the sample [θ_M, θ_L].
    pub b: DMatrix<f64>,
    /// Output from the states.
    pub c: DMatrix<f64>,
    /// Output from the sample (direct feed-through).
    pub d: DMatrix<f64>,
    /// States that hold a motor angle (shift with θ_M).
    pub motor_angles: Vec<usize>,
    /// States that hold a load angle (shift with θ_L).
    pub load_angles: Vec<usize>,
}

/// Rows over [ξ; θ_M; θ_L] for a controller with `n` states.
struct Rows {
    n: usize,
}

impl Rows {
    fn state(&self, i: usize) -> RowDVector<f64> {
        let mut r = RowDVector::zeros(self.n + 2);
        r[i] = 1.0;
        r
    }
    fn theta_m(&self) -> RowDVector<f64> {
        self.state(self.n)
    }
    fn theta_l(&self) -> RowDVector<f64> {
        self.state(self.n + 1)
    }
    /// Assembles the matrices from the next-state rows (in state order) and the output row.
    fn build(&self, next: &[RowDVector<f64>], out: &RowDVector<f64>) -> DiscreteController {
        let n = self.n;
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 2);
        for (i, r) in next.iter().enumerate() {
            a.row_mut(i).copy_from(&r.columns(0, n));
            b.row_mut(i).copy_from(&r.columns(n, 2));
        }
        DiscreteController {
            a,
            b,
            c: DMatrix::from_row_slice(1, n, &out.as_slice()[..n]),
            d: DMatrix::from_row_slice(1, 2, &out.as_slice()[n..]),
            motor_angles: Vec::new(),
            load_angles: Vec::new(),
        }
    }
}

/// The pole of the SDK's low-pass at the nominal period.
fn lowpass_pole(cutoff_hz: f64, period_s: f64) -> f64 {
    LowPass::new(cutoff_hz, period_s).pole()
}

/// (a, b) of the SDK's model impedance, read off two steps of the block itself.
fn impedance_coefficients(j: f64, d: f64, period_s: f64) -> (f64, f64) {
    let ctx = StepContext::nominal(period_s);
    let mut m = ModelImpedance::new(j, d, period_s);
    m.set_output(1.0);
    let a = m.step(0.0, &ctx);
    m.set_output(0.0);
    (a, m.step(1.0, &ctx))
}

/// `pd_torsional`: Δθ = θ_M − θ_L, rate = LPF(BD(Δθ)), T_M* = −K'Δθ − K_d·rate.
/// States: Δθ[k−1], the filter output.
pub fn pd_torsional(k_p: f64, k_d: f64, cutoff_hz: f64, t: f64) -> DiscreteController {
    let r = Rows { n: 2 };
    let a = lowpass_pole(cutoff_hz, t);
    let dtheta = r.theta_m() - r.theta_l();
    let diff = (&dtheta - r.state(0)) / t;
    let rate = r.state(1) * a + diff * (1.0 - a);
    let u = &dtheta * -k_p - &rate * k_d;
    r.build(&[dtheta, rate], &u)
}

/// `impedance_force`'s feedback path: T_M* = K_p(ω_L* − BD(θ_M)). ω_L* is driven by the
/// force sensor, an input from outside the loop, so it does not enter the loop's poles.
/// State: θ_M[k−1].
pub fn impedance_force(k_p: f64, t: f64) -> DiscreteController {
    let r = Rows { n: 1 };
    let w_m = (r.theta_m() - r.state(0)) / t;
    let u = &w_m * -k_p;
    let mut c = r.build(&[r.theta_m()], &u);
    c.motor_angles = vec![0];
    c
}

/// Parameters of `impedance_dob` (the plug-in's own, with its defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DobParams {
    /// Velocity gain K_p [Nms/rad].
    pub k_p: f64,
    /// Observer model.
    pub observer: ObserverModel,
    /// Cutoff of Q [Hz].
    pub q_cutoff_hz: f64,
    /// Model impedance inertia [kg m²].
    pub j_model: f64,
    /// Model impedance viscosity [Nms/rad].
    pub d_model: f64,
    /// The observer's nominal plant.
    pub nominal: NominalPlant,
}

/// `impedance_dob`: the disturbance observer (`blocks::DisturbanceObserver`), the model
/// impedance and the impedance law (`blocks::ImpedanceLaw`), in the plug-in's order.
/// States: θ_M[k−1], θ_L[k−1], ω̂_M[k−1], ω̂_L[k−1], d̂[k−1], ω_L*[k−1], T_M*[k−1]. The law's
/// own differentiator of θ_M is the same quotient as the observer's, so one state holds both.
pub fn impedance_dob(p: &DobParams, t: f64) -> DiscreteController {
    let r = Rows { n: 7 };
    let (pm, pl, wmp, wlp, q, wref, last) = (0, 1, 2, 3, 4, 5, 6);
    let w_m = (r.theta_m() - r.state(pm)) / t;
    let w_l = (r.theta_l() - r.state(pl)) / t;
    let a_m = (&w_m - r.state(wmp)) / t;
    let a_l = (&w_l - r.state(wlp)) / t;
    let n = &p.nominal;
    let raw = match p.observer {
        ObserverModel::TwoInertia => {
            &a_l * n.j_l + &w_l * n.d_l + &a_m * n.j_m + &w_m * n.d_m - r.state(last)
        }
        ObserverModel::Rigid => &a_m * (n.j_m + n.j_l) + &w_m * (n.d_m + n.d_l) - r.state(last),
    };
    let aq = lowpass_pole(p.q_cutoff_hz, t);
    let d_hat = r.state(q) * aq + raw * (1.0 - aq);
    let (am, bm) = impedance_coefficients(p.j_model, p.d_model, t);
    let w_ref = r.state(wref) * am + &d_hat * bm;
    let u = (&w_ref - &w_m) * p.k_p;
    let next = [r.theta_m(), r.theta_l(), w_m, w_l, d_hat, w_ref, u.clone()];
    let mut c = r.build(&next, &u);
    c.motor_angles = vec![pm];
    c.load_angles = vec![pl];
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Runs a controller's state space on a sample sequence.
    fn run(c: &DiscreteController, samples: &[(f64, f64)]) -> Vec<f64> {
        let mut xi = nalgebra::DVector::zeros(c.a.nrows());
        let mut out = Vec::new();
        for &(m, l) in samples {
            let y = nalgebra::DVector::from_vec(vec![m, l]);
            out.push((&c.c * &xi + &c.d * &y)[0]);
            xi = &c.a * &xi + &c.b * &y;
        }
        out
    }

    /// The PD against its definition written out by hand (after the first sample, where the
    /// plug-in's differentiator returns 0 and the state space differentiates from 0).
    #[test]
    fn pd_matches_its_difference_equation() {
        let (kp, kd, t) = (31.2, 0.243, 1e-4);
        let c = pd_torsional(kp, kd, 1000.0, t);
        let a = (-2.0 * std::f64::consts::PI * 1000.0 * t).exp();
        let samples: Vec<(f64, f64)> = (0..30)
            .map(|k| (1e-3 * (k as f64 * 0.3).sin(), 2e-4 * k as f64))
            .collect();
        let got = run(&c, &samples);
        let (mut prev, mut f) = (0.0, 0.0);
        for (k, &(m, l)) in samples.iter().enumerate() {
            let d = m - l;
            f = a * f + (1.0 - a) * (d - prev) / t;
            prev = d;
            assert_relative_eq!(got[k], -kp * d - kd * f, max_relative = 1e-12);
        }
    }

    /// A constant velocity of both sides: the DOB's estimate converges to the friction
    /// (D_M + D_L)ω (no torque applied, K_p = 0), as the SDK's own test of the block says.
    #[test]
    fn dob_estimates_friction_of_a_constant_velocity() {
        let p = DobParams {
            k_p: 0.0,
            observer: ObserverModel::TwoInertia,
            q_cutoff_hz: 30.0,
            j_model: 0.87e-3,
            d_model: 1.71e-3,
            nominal: NominalPlant::default(),
        };
        let (t, w) = (1e-4, 3.0);
        let c = impedance_dob(&p, t);
        let mut xi = nalgebra::DVector::zeros(7);
        xi[0] = -w * t;
        xi[1] = -w * t;
        xi[2] = w;
        xi[3] = w;
        for k in 0..20000 {
            let th = w * k as f64 * t;
            let y = nalgebra::DVector::from_vec(vec![th, th]);
            xi = &c.a * &xi + &c.b * &y;
        }
        let n = NominalPlant::default();
        assert_relative_eq!(xi[4], (n.d_m + n.d_l) * w, max_relative = 1e-6);
    }
}
