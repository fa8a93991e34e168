//! What the substep `plant.max_substep_s` must resolve, checked at validation so that a plant
//! whose contacts could go unseen, or that would stall (an absurd substep count), or blow up
//! the RK4 reference (non-finite states), is refused with the reason instead.
//!
//! The exact integrator ([`crate::model::Exact`]) is exact over any interval on one side of
//! the dead zone; what the substep bounds is how often it checks the side (a contact that
//! begins and ends between two checks is not seen). The rule, for a run at control period T
//! with substep h = T / ceil(T / max_substep_s):
//!
//! 1. At most [`MAX_SUBSTEPS`] substeps per control period.
//! 2. The stiffest mode λ_max of the plant is resolved by the substep: h·λ_max ≤
//!    [`MAX_H_LAMBDA`]. λ_max is the largest of the shaft resonance ω = sqrt(K (1/J_M + 1/J_L)),
//!    the current-loop pole 2π·current_loop_hz, the disturbance low-pass pole 2π·lowpass_hz and
//!    the viscous poles D_M/J_M and D_L/J_L. A contact lasts about half a shaft oscillation,
//!    π/ω ≥ π h, and Δθ cannot turn round faster than the fastest mode lets the accelerations
//!    change, so only a graze of the dead zone's edge fits between two checks. The same bound
//!    keeps the RK4 reference ([`crate::model::Rk4`]) stable (up to h·|λ| ≈ 2.8) and accurate.
//!
//! Table I with the default 10 µs substep gives h·λ_max = 0.063 (the current loop).

use crate::config::SimConfig;
use backdrive_core::config::{ConfigError, Experiment};
use std::f64::consts::PI;

/// Most substeps per control period (the exact integrator's tables grow with them).
pub const MAX_SUBSTEPS: f64 = 10_000.0;

/// Largest h·λ_max allowed (see the module doc).
pub const MAX_H_LAMBDA: f64 = 1.0;

/// Substeps per period `period` for a substep of at most `max_substep_s` (≥ 1; a tiny
/// tolerance keeps `T / h` that is an integer up to rounding from gaining a substep).
pub fn substep_count(period: f64, max_substep_s: f64) -> f64 {
    ((period / max_substep_s) - 1e-9).ceil().max(1.0)
}

/// One mode of the plant: its rate [1/s], the fields that set it, and what it is.
pub type Mode = (f64, &'static str, &'static str);

/// The plant's fastest mode (see the module doc).
pub fn stiffest_mode(sim: &SimConfig) -> Mode {
    let p = &sim.plant;
    let lowpass = sim.disturbance.lowpass_hz.map_or(0.0, |f| 2.0 * PI * f);
    let modes: [Mode; 5] = [
        (
            (p.k * (1.0 / p.j_m + 1.0 / p.j_l)).sqrt(),
            "plant.k, plant.j_m, plant.j_l",
            "the shaft resonance sqrt(K (1/J_M + 1/J_L))",
        ),
        (
            2.0 * PI * p.current_loop_hz,
            "plant.current_loop_hz",
            "the current-loop pole",
        ),
        (
            p.d_m / p.j_m,
            "plant.d_m, plant.j_m",
            "the motor's viscous pole D_M/J_M",
        ),
        (
            p.d_l / p.j_l,
            "plant.d_l, plant.j_l",
            "the load's viscous pole D_L/J_L",
        ),
        (
            lowpass,
            "disturbance.lowpass_hz",
            "the disturbance low-pass pole",
        ),
    ];
    // A NaN mode (e.g. 0 · inf after 1/J_M overflowed) is the stiffest of all.
    modes
        .into_iter()
        .map(|(l, f, w)| (if l.is_nan() { f64::INFINITY } else { l }, f, w))
        .fold((0.0, "", ""), |best, m| if m.0 > best.0 { m } else { best })
}

impl SimConfig {
    /// Checks the rule of the module doc for `exp`'s control period on every axis; errors name
    /// `origin`, the field and its value. Run after [`SimConfig::validate`] (finite, positive
    /// values).
    pub fn check_resolution(&self, exp: &Experiment, origin: &str) -> Result<(), ConfigError> {
        self.each_axis(|one| one.check_axis_resolution(exp, origin))
    }

    fn check_axis_resolution(&self, exp: &Experiment, origin: &str) -> Result<(), ConfigError> {
        let p = &self.plant;
        let period = exp.period_s();
        let n = substep_count(period, p.max_substep_s);
        if n > MAX_SUBSTEPS {
            return Err(ConfigError::invalid(
                origin,
                "plant.max_substep_s",
                format!(
                    "{:e} s splits each {period} s control period into {n:e} substeps; at most \
                     {MAX_SUBSTEPS} are allowed (max_substep_s >= {:e} s at {} Hz)",
                    p.max_substep_s,
                    period / MAX_SUBSTEPS,
                    exp.rate_hz
                ),
            ));
        }
        let h = period / n;
        let (lambda, fields, what) = stiffest_mode(self);
        if h * lambda > MAX_H_LAMBDA {
            let needed = MAX_H_LAMBDA / lambda;
            let hint = if needed >= period / MAX_SUBSTEPS {
                format!("lower plant.max_substep_s to <= {needed:e} s or change the parameters")
            } else {
                format!(
                    "that would need a substep <= {needed:e} s, more than {MAX_SUBSTEPS} per \
                     period: the parameters are not physical for this rate"
                )
            };
            return Err(ConfigError::invalid(
                origin,
                fields,
                format!(
                    "the stiffest mode, {what}, is {lambda:e} 1/s (J_M = {:e}, D_M = {:e}, \
                     K = {:e}, J_L = {:e}, D_L = {:e}, current_loop_hz = {:e}); with the \
                     substep h = {h:e} s between two dead-zone checks, h·λ = {:e} must be <= \
                     {MAX_H_LAMBDA} so that no contact starts and ends unseen between two \
                     checks: {hint}",
                    p.j_m,
                    p.d_m,
                    p.k,
                    p.j_l,
                    p.d_l,
                    p.current_loop_hz,
                    h * lambda
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exp(rate_hz: f64) -> Experiment {
        let text = format!(
            "(rate_hz: {rate_hz:?}, mode: Lockstep, duration_s: 0.1, controller: (plugin: \"none\"))"
        );
        Experiment::from_ron_str(&text, "t.ron").unwrap()
    }

    #[test]
    fn table_one_at_the_paper_rates_is_resolved() {
        let sim = SimConfig::default();
        for rate in [1000.0, 10_000.0, 100_000.0] {
            sim.check_resolution(&exp(rate), "t").unwrap();
        }
        let (lambda, fields, _) = stiffest_mode(&sim);
        assert_eq!(fields, "plant.current_loop_hz");
        approx::assert_relative_eq!(lambda, 2000.0 * PI);
    }

    #[test]
    fn substep_count_matches_the_paper_splits() {
        assert_eq!(substep_count(1e-4, 1e-5), 10.0);
        assert_eq!(substep_count(1e-3, 1e-5), 100.0);
        assert_eq!(substep_count(1e-5, 1e-4), 1.0);
    }

    #[test]
    fn a_tiny_inertia_or_a_huge_stiffness_is_refused_naming_the_field() {
        let mut sim = SimConfig::default();
        sim.plant.j_m = 1e-300;
        let err = sim
            .check_resolution(&exp(10_000.0), "t")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("plant.j_m") && err.contains("J_M = 1e-300"),
            "{err}"
        );
        let mut sim = SimConfig::default();
        sim.plant.k = 1e30;
        let err = sim
            .check_resolution(&exp(10_000.0), "t")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("K = 1e30") && err.contains("shaft resonance"),
            "{err}"
        );
        assert!(err.contains("not physical"), "{err}");
    }

    #[test]
    fn a_substep_that_would_stall_the_run_is_refused() {
        let mut sim = SimConfig::default();
        sim.plant.max_substep_s = 1e-300;
        let err = sim
            .check_resolution(&exp(10_000.0), "t")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`plant.max_substep_s`") && err.contains("1e-300"),
            "{err}"
        );
        // Just inside the limit is fine; the stiffness rule is what a coarse substep meets.
        sim.plant.max_substep_s = 1e-4 / MAX_SUBSTEPS;
        sim.check_resolution(&exp(10_000.0), "t").unwrap();
        sim.plant.max_substep_s = 1e-3;
        let err = sim
            .check_resolution(&exp(1000.0), "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains("`plant.current_loop_hz`"), "{err}");
    }
}
