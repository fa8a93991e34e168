//! Exact zero-order-hold discretisation: the command is held over the period, so
//! x[k+1] = Φ x[k] + Γ u[k] with Φ = e^{AT}, Γ = ∫₀ᵀ e^{As} ds B, both read off one matrix
//! exponential of the augmented matrix [[A, B], [0, 0]]·T.

use nalgebra::DMatrix;

/// (Φ, Γ) of ẋ = A x + B u sampled every `period_s` with u held.
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, period_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = DMatrix::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * period_s));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * period_s));
    // Scaling by a power of two first keeps the Padé step well inside its range for stiff
    // plants (‖AT‖ ≈ 100 at 1 kHz); the squarings are exact in structure.
    let norm = aug.abs().row_sum().max();
    let squarings = if norm > 0.5 {
        (norm / 0.5).log2().ceil() as u32
    } else {
        0
    };
    let mut e = (aug / f64::from(2u32.pow(squarings.min(30)))).exp();
    for _ in 0..squarings.min(30) {
        e = &e * &e;
    }
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// First-order lag 1/(τs + 1): Φ = e^{−T/τ}, Γ = 1 − e^{−T/τ}.
    #[test]
    fn first_order_lag_matches_closed_form() {
        let (tau, t) = (1.0 / (2.0 * std::f64::consts::PI * 1000.0), 1e-3);
        let a = DMatrix::from_element(1, 1, -1.0 / tau);
        let b = DMatrix::from_element(1, 1, 1.0 / tau);
        let (phi, gamma) = zoh(&a, &b, t);
        let e = (-t / tau).exp();
        assert_relative_eq!(phi[(0, 0)], e, max_relative = 1e-12);
        assert_relative_eq!(gamma[(0, 0)], 1.0 - e, max_relative = 1e-12);
    }

    /// Mass with viscous friction J ω̇ = u − D ω, θ̇ = ω:
    /// Φ = [[1, (1−a)J/D], [0, a]], Γ = [(T − (1−a)J/D)/D, (1−a)/D], a = e^{−DT/J}.
    #[test]
    fn damped_inertia_matches_closed_form() {
        let (j, d, t) = (1.03e-3, 8.0e-3, 1e-3);
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -d / j]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / j]);
        let (phi, gamma) = zoh(&a, &b, t);
        let e = (-d * t / j).exp();
        let tj = (1.0 - e) * j / d;
        assert_relative_eq!(phi[(0, 0)], 1.0, max_relative = 1e-12);
        assert_relative_eq!(phi[(0, 1)], tj, max_relative = 1e-10);
        assert_relative_eq!(phi[(1, 1)], e, max_relative = 1e-12);
        assert!(phi[(1, 0)].abs() < 1e-14);
        assert_relative_eq!(gamma[(0, 0)], (t - tj) / d, max_relative = 1e-8);
        assert_relative_eq!(gamma[(1, 0)], (1.0 - e) / d, max_relative = 1e-10);
    }

    /// An undamped oscillator ẍ = −ω²x + u: Φ is the rotation by ωT.
    #[test]
    fn oscillator_is_a_rotation() {
        let (w, t) = (2.0 * std::f64::consts::PI * 71.0, 1e-3);
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let (phi, gamma) = zoh(&a, &b, t);
        let (s, c) = (w * t).sin_cos();
        assert_relative_eq!(phi[(0, 0)], c, epsilon = 1e-12);
        assert_relative_eq!(phi[(0, 1)], s / w, epsilon = 1e-12);
        assert_relative_eq!(phi[(1, 0)], -w * s, max_relative = 1e-10);
        assert_relative_eq!(gamma[(0, 0)], (1.0 - c) / (w * w), max_relative = 1e-9);
        assert_relative_eq!(gamma[(1, 0)], s / w, max_relative = 1e-10);
    }
}
