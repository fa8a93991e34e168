//! Closed loops of the linearised plant and a controller, their poles and whether they decay.
//!
//! The loop never measures absolute position (the PD sees Δθ, the velocity loops see
//! differences of angles), so shifting every angle by the same amount is a motion that
//! neither grows nor decays: an eigenvalue at exactly z = 1 (s = 0) that no gain moves. In the
//! free case the velocity loops do not see θ_L at all, and the motor's and the load's angles
//! shift independently. Those directions are removed before the poles are judged
//! ([`deflate`]); what is left are the loop's own poles.

use super::controller::DiscreteController;
use super::discretize::zoh;
use super::plant::{N, PlantParams, Side, TH_L, TH_M};
use nalgebra::{Complex, DMatrix, DVector};

/// A closed loop's matrix and what kind of time it runs in.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    /// x[k+1] = M x[k] (discrete) or ẋ = M x (continuous), shifts removed.
    pub m: DMatrix<f64>,
    /// Sampled (eigenvalues judged against the unit circle) or continuous (the left half-plane).
    pub discrete: bool,
}

/// Discrete plant (Φ, Γ for [T_M*, d_L]) of `side` at `period_s`.
pub fn discrete_plant(p: &PlantParams, side: Side, period_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (a, b) = p.continuous(side);
    zoh(&a, &b, period_s)
}

/// The sampled loop: plant with ZOH at `period_s`, controller `c`, d_L = 0.
pub fn discrete_loop(
    p: &PlantParams,
    side: Side,
    period_s: f64,
    c: &DiscreteController,
) -> ClosedLoop {
    let (phi, gamma) = discrete_plant(p, side, period_s);
    let full = closed_matrix(&phi, &gamma.column(0).into_owned(), c);
    ClosedLoop {
        m: deflate(&full, &shifts(c), 1.0),
        discrete: true,
    }
}

/// The full closed-loop matrix [[Φ + Γ D C_y, Γ C], [B C_y, A]] over [x; ξ].
pub fn closed_matrix(
    phi: &DMatrix<f64>,
    gamma: &DVector<f64>,
    c: &DiscreteController,
) -> DMatrix<f64> {
    let cy = PlantParams::outputs();
    let nc = c.a.nrows();
    let mut m = DMatrix::zeros(N + nc, N + nc);
    m.view_mut((0, 0), (N, N))
        .copy_from(&(phi + gamma * (&c.d * &cy)));
    m.view_mut((0, N), (N, nc)).copy_from(&(gamma * &c.c));
    m.view_mut((N, 0), (nc, N)).copy_from(&(&c.b * &cy));
    m.view_mut((N, N), (nc, nc)).copy_from(&c.a);
    m
}

/// The continuous loop with P only on the torsional angle, T_M* = K'(θ_L − θ_M) (Fig. 8).
pub fn continuous_p_loop(p: &PlantParams, side: Side, k_p: f64) -> ClosedLoop {
    let (a, b) = p.continuous(side);
    let mut m = a;
    m[(super::plant::T_M, TH_M)] -= b[(super::plant::T_M, 0)] * k_p;
    m[(super::plant::T_M, TH_L)] += b[(super::plant::T_M, 0)] * k_p;
    let no_states = DiscreteController {
        a: DMatrix::zeros(0, 0),
        b: DMatrix::zeros(0, 2),
        c: DMatrix::zeros(1, 0),
        d: DMatrix::from_row_slice(1, 2, &[-k_p, k_p]),
        motor_angles: Vec::new(),
        load_angles: Vec::new(),
    };
    ClosedLoop {
        m: deflate(&m, &shifts(&no_states), 0.0),
        discrete: false,
    }
}

/// Candidate shift directions of a loop with controller `c`: (motor, load), each with its
/// pivot (the plant angle it moves).
fn shifts(c: &DiscreteController) -> [(DVector<f64>, usize); 2] {
    let n = N + c.a.nrows();
    let mut motor = DVector::zeros(n);
    let mut load = DVector::zeros(n);
    motor[TH_M] = 1.0;
    load[TH_L] = 1.0;
    for &i in &c.motor_angles {
        motor[N + i] = 1.0;
    }
    for &i in &c.load_angles {
        load[N + i] = 1.0;
    }
    [(motor, TH_M), (load, TH_L)]
}

/// Removes the invariant shift directions (eigenvalue `lambda`) from `m`: both separately if
/// each is invariant, else their sum if that is. Change of basis P (the identity with each
/// pivot column replaced by its direction), P⁻¹ M P, then the pivot rows and columns dropped:
/// those columns are λ·e_pivot, so the remaining block carries every other eigenvalue.
pub fn deflate(m: &DMatrix<f64>, cand: &[(DVector<f64>, usize); 2], lambda: f64) -> DMatrix<f64> {
    let scale = m.abs().max().max(1.0);
    let invariant = |v: &DVector<f64>| (m * v - v * lambda).amax() <= 1e-9 * scale;
    let [(vm, pm), (vl, pl)] = cand;
    let sum = vm + vl;
    let dirs: Vec<(&DVector<f64>, usize)> = if invariant(vm) && invariant(vl) {
        vec![(vm, *pm), (vl, *pl)]
    } else if invariant(&sum) {
        vec![(&sum, *pm)]
    } else {
        Vec::new()
    };
    if dirs.is_empty() {
        return m.clone();
    }
    let n = m.nrows();
    let mut p = DMatrix::identity(n, n);
    for (v, pivot) in &dirs {
        p.set_column(*pivot, v);
    }
    let Some(pinv) = p.clone().try_inverse() else {
        return m.clone();
    };
    let t = pinv * m * p;
    let keep: Vec<usize> = (0..n).filter(|i| dirs.iter().all(|d| d.1 != *i)).collect();
    DMatrix::from_fn(keep.len(), keep.len(), |r, c| t[(keep[r], keep[c])])
}

impl ClosedLoop {
    /// The loop's poles (z for a discrete loop, s for a continuous one).
    pub fn poles(&self) -> Vec<Complex<f64>> {
        self.m.complex_eigenvalues().iter().copied().collect()
    }

    /// Spectral radius (discrete) or largest real part (continuous).
    pub fn growth(&self) -> f64 {
        let poles = self.poles();
        if self.discrete {
            poles.iter().map(|z| z.norm()).fold(0.0, f64::max)
        } else {
            poles.iter().map(|s| s.re).fold(f64::MIN, f64::max)
        }
    }

    /// Whether every mode decays. A mode that only neither grows nor decays (|z| = 1 to
    /// rounding, e.g. a load with D_L = 0) counts as stable, so it cannot hide a gain limit.
    pub fn is_stable(&self) -> bool {
        let g = self.growth();
        if self.discrete {
            g < 1.0 + 1e-10
        } else {
            let scale = self.m.abs().max().max(1.0);
            g < 1e-12 * scale
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::controller;
    use approx::assert_relative_eq;

    /// With the load free, the load's own pole e^{−D_L T/J_L} is in the loop's spectrum
    /// whatever the gains, and the shift eigenvalue z = 1 is gone.
    #[test]
    fn free_loop_keeps_the_load_pole_and_drops_the_shift() {
        let p = PlantParams::table1();
        let t = 1e-4;
        let c = controller::pd_torsional(31.2, 0.243, 1000.0, t);
        let cl = discrete_loop(&p, Side::Free, t, &c);
        assert_eq!(cl.m.nrows(), N + 2 - 1);
        let poles = cl.poles();
        let load = (-p.d_l * t / p.j_l).exp();
        assert!(poles.iter().any(|z| (z - load).norm() < 1e-9), "{poles:?}");
        assert!(poles.iter().all(|z| (z - 1.0).norm() > 1e-6), "{poles:?}");
        assert!(cl.is_stable());
    }

    /// Velocity feedback in the free case: both angles shift on their own, both are removed.
    #[test]
    fn velocity_loop_free_removes_both_shifts() {
        let c = controller::impedance_force(0.5, 1e-3);
        let cl = discrete_loop(&PlantParams::table1(), Side::Free, 1e-3, &c);
        assert_eq!(cl.m.nrows(), N + 1 - 2);
        let c = controller::impedance_force(0.5, 1e-3);
        let cl = discrete_loop(&PlantParams::table1(), Side::Contact, 1e-3, &c);
        assert_eq!(cl.m.nrows(), N + 1 - 1);
    }

    /// The continuous P loop in contact keeps the two-inertia structure: at K' = 0 its poles
    /// are the plant's own (resonance pair, current-loop pole, the rigid body's D pole).
    #[test]
    fn continuous_loop_at_zero_gain_has_the_plant_poles() {
        let p = PlantParams::table1();
        let cl = continuous_p_loop(&p, Side::Contact, 0.0);
        let poles = cl.poles();
        let (res, _) = p.resonances_hz();
        let w = poles.iter().map(|s| s.im).fold(0.0, f64::max);
        assert_relative_eq!(w / (2.0 * std::f64::consts::PI), res, max_relative = 0.01);
        assert!(
            poles
                .iter()
                .any(|s| (s.re + 1.0 / p.tau_c()).abs() < 1e-6 / p.tau_c())
        );
    }
}
