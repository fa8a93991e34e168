//! The gain rule of the proposed method (Section III.B of the paper), made explicit.
//!
//! K': with the load free inside the backlash and the motor following it through the PD, a
//! force F on the load accelerates it toward ω_L = F/D_L; the motor keeps up only if the
//! virtual spring supplies what its own inertia and friction need, K'|Δθ| ≈ J_M a_L + D_M ω_L,
//! which rises from J_M F/J_L (at the start, a_L = F/J_L) to D_M F/D_L (at rest velocity).
//! So |Δθ| ≤ F·max(J_M/J_L, D_M/D_L)/K', and K' = m·F·max(J_M/J_L, D_M/D_L)/ε keeps it
//! within ε/m. K_d: the free-motor mode J_M s² + (D_M + K_d)s + K' gets damping ratio ζ,
//! K_d = 2ζ√(K'J_M) − D_M. On the paper's numbers (F = 0.02 Nm, ε = 6 mrad, Table I,
//! m = 2, ζ = 0.7) this gives K' = 31.19 and K_d = 0.2429 against its 31.2 and 0.243.

use super::DesignError;
use super::closed_loop::{closed_matrix, discrete_plant};
use super::controller::pd_torsional;
use super::plant::{N, PlantParams, Side, TH_L, TH_M};
use nalgebra::DVector;
use serde::Serialize;

/// Margin m and damping ratio ζ of the rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RuleSettings {
    /// |Δθ| under the largest force stays within ε/m.
    pub margin: f64,
    /// Damping ratio of the free-motor mode.
    pub zeta: f64,
}

impl Default for RuleSettings {
    fn default() -> Self {
        Self {
            margin: 2.0,
            zeta: 0.7,
        }
    }
}

/// The designed gains and how they were found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Gains {
    /// K' [Nm/rad].
    pub k_p: f64,
    /// K_d [Nms/rad].
    pub k_d: f64,
    /// The rule in words and numbers.
    pub rule: String,
    /// Quasi-static bound F·max(J_M/J_L, D_M/D_L)/K' on |Δθ| [rad].
    pub dtheta_bound_rad: f64,
}

/// Applies the rule; errors name the argument that makes it impossible.
pub fn design(
    p: &PlantParams,
    max_force: f64,
    eps: f64,
    s: RuleSettings,
) -> Result<Gains, DesignError> {
    let bad = |name: &str, v: f64, why: &str| DesignError::Argument(format!("{name} = {v}: {why}"));
    if !(max_force.is_finite() && max_force > 0.0) {
        return Err(bad(
            "--max-force",
            max_force,
            "must be a positive force [Nm]",
        ));
    }
    if !(eps.is_finite() && eps > 0.0) {
        return Err(bad(
            "--eps",
            eps,
            "must be a positive backlash half-width [rad] (with no backlash there is nothing to stay inside)",
        ));
    }
    if !(s.margin.is_finite() && s.margin >= 1.0) {
        return Err(bad("--margin", s.margin, "must be ≥ 1"));
    }
    if !(s.zeta.is_finite() && s.zeta > 0.0) {
        return Err(bad("--zeta", s.zeta, "must be a positive damping ratio"));
    }
    let ratio = if p.d_l > 0.0 {
        (p.j_m / p.j_l).max(p.d_m / p.d_l)
    } else if p.d_m == 0.0 {
        p.j_m / p.j_l
    } else {
        return Err(DesignError::Plant(format!(
            "d_l = 0 with d_m = {}: under a constant force the free load speeds up without \
             bound and so does the friction the spring must supply; no K' keeps Δθ bounded",
            p.d_m
        )));
    };
    let k_p = s.margin * max_force * ratio / eps;
    let k_d = (2.0 * s.zeta * (k_p * p.j_m).sqrt() - p.d_m).max(0.0);
    let which = if p.d_l > 0.0 && p.d_m / p.d_l >= p.j_m / p.j_l {
        "D_M/D_L"
    } else {
        "J_M/J_L"
    };
    let rule = format!(
        "K' = m·F·max(J_M/J_L, D_M/D_L)/ε = {m}·{max_force}·{ratio:.4} ({which})/{eps} = {k_p:.4} Nm/rad \
         (the load free inside the backlash, the motor following it: K'|Δθ| ≈ J_M a_L + D_M ω_L \
         ≤ F·max(J_M/J_L, D_M/D_L), kept within ε/m); K_d = 2ζ√(K'J_M) − D_M = {k_d:.4} Nms/rad \
         (damping ratio ζ = {zeta} of the free-motor mode J_M s² + (D_M + K_d)s + K')",
        m = s.margin,
        zeta = s.zeta,
    );
    Ok(Gains {
        k_p,
        k_d,
        rule,
        dtheta_bound_rad: max_force * ratio / k_p,
    })
}

/// Peak |Δθ| of the sampled linear loop (load free, PD with the plug-in's arithmetic) under
/// a constant force `force` applied from rest, over `duration_s` [rad].
pub fn peak_dtheta(
    p: &PlantParams,
    g: &Gains,
    cutoff_hz: f64,
    period_s: f64,
    force: f64,
    duration_s: f64,
) -> f64 {
    let (phi, gamma) = discrete_plant(p, Side::Free, period_s);
    let c = pd_torsional(g.k_p, g.k_d, cutoff_hz, period_s);
    let m = closed_matrix(&phi, &gamma.column(0).into_owned(), &c);
    let mut drive = DVector::zeros(m.nrows());
    drive.rows_mut(0, N).copy_from(&(gamma.column(1) * force));
    let mut x = DVector::zeros(m.nrows());
    let mut peak: f64 = 0.0;
    for _ in 0..(duration_s / period_s).ceil() as usize {
        x = &m * &x + &drive;
        peak = peak.max((x[TH_M] - x[TH_L]).abs());
    }
    peak
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The paper's force and backlash land within 0.1 % of its gains (31.2, 0.243).
    #[test]
    fn paper_numbers_give_the_paper_gains() {
        let g = design(&PlantParams::table1(), 0.02, 6e-3, RuleSettings::default()).unwrap();
        assert_relative_eq!(g.k_p, 31.2, max_relative = 1e-3);
        assert_relative_eq!(g.k_d, 0.243, max_relative = 1e-3);
    }

    /// The linear loop's Δθ under a force held for 5 load time constants approaches the
    /// quasi-static bound from below (well damped: no overshoot beyond it) and stays inside ε/m.
    #[test]
    fn predicted_peak_is_within_the_bound() {
        let p = PlantParams::table1();
        let g = design(&p, 0.02, 6e-3, RuleSettings::default()).unwrap();
        let peak = peak_dtheta(&p, &g, 1000.0, 1e-4, 0.02, 5.0 * p.j_l / p.d_l);
        assert!(
            peak <= g.dtheta_bound_rad * 1.001,
            "{peak} vs {}",
            g.dtheta_bound_rad
        );
        assert!(
            peak > 0.95 * g.dtheta_bound_rad,
            "{peak} vs {}",
            g.dtheta_bound_rad
        );
    }

    #[test]
    fn bad_arguments_name_themselves() {
        let p = PlantParams::table1();
        let e = design(&p, -0.02, 6e-3, RuleSettings::default()).unwrap_err();
        assert!(e.to_string().contains("--max-force"), "{e}");
        let e = design(&p, 0.02, 0.0, RuleSettings::default()).unwrap_err();
        assert!(e.to_string().contains("--eps"), "{e}");
        let e = design(
            &PlantParams { d_l: 0.0, ..p },
            0.02,
            6e-3,
            RuleSettings::default(),
        );
        assert!(e.unwrap_err().to_string().contains("d_l = 0"));
    }
}
