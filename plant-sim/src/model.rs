//! The two-inertia plant with backlash, integrated with fixed-step RK4.
//!
//! State x = [θ_M, ω_M, θ_L, ω_L, T_M, d_f, ω_model]:
//!
//! ```text
//! Δθ = θ_M − θ_L,   T_s = K·dz_ε(Δθ)
//! J_M ω̇_M = T_M − D_M ω_M − T_s
//! J_L ω̇_L = T_s + d_L − D_L ω_L
//! τ_c Ṫ_M = T_M* − T_M                    (current loop, first-order lag)
//! τ_d ḋ_f = r(t) − d_f,  d_L = d_f        (d_L profile through its low-pass)
//! J_L ω̇_model = d_L − D_L ω_model         (reference: the load alone)
//! ```
//!
//! Each control period is split into `ceil(T / max_substep)` equal RK4 substeps. The step and
//! constant parts of r(t) are held over each substep at their midpoint value, so a step edge
//! that falls on a substep boundary (as the paper's 0.05 s and 0.25 s do at 1 and 10 kHz) is
//! integrated without smearing; a sine part is evaluated at every RK4 stage.
//!
//! ```
//! use backdrive_plant_sim::model::Plant;
//! use backdrive_plant_sim::config::{PlantConfig, DisturbanceConfig};
//! let mut p = Plant::new(&PlantConfig::default(), &DisturbanceConfig::default(), 1e-4);
//! p.set_command(0.01);
//! p.advance();
//! assert!(p.omega_m() > 0.0);
//! ```

use crate::config::{DisturbanceConfig, PlantConfig};
use nalgebra::SVector;
use std::f64::consts::PI;

type State = SVector<f64, 7>;
const TH_M: usize = 0;
const W_M: usize = 1;
const TH_L: usize = 2;
const W_L: usize = 3;
const T_M: usize = 4;
const D_F: usize = 5;
const W_MOD: usize = 6;

/// Dead zone of half-width `eps`: zero inside, shifted identity outside.
#[inline]
pub fn dead_zone(x: f64, eps: f64) -> f64 {
    if x > eps {
        x - eps
    } else if x < -eps {
        x + eps
    } else {
        0.0
    }
}

/// The simulated plant.
#[derive(Debug, Clone)]
pub struct Plant {
    c: PlantConfig,
    d: DisturbanceConfig,
    x: State,
    u: f64,
    period: f64,
    substeps: u32,
    periods_done: u64,
    tau_c: f64,
    tau_d: Option<f64>,
}

impl Plant {
    /// A plant at rest in the middle of the dead zone, stepped every `period` seconds.
    pub fn new(c: &PlantConfig, d: &DisturbanceConfig, period: f64) -> Self {
        // At most `MAX_SUBSTEPS` once validated (see `stability`).
        let substeps = crate::stability::substep_count(period, c.max_substep_s) as u32;
        Self {
            c: c.clone(),
            d: d.clone(),
            x: State::zeros(),
            u: 0.0,
            period,
            substeps,
            periods_done: 0,
            tau_c: 1.0 / (2.0 * PI * c.current_loop_hz),
            tau_d: d.lowpass_hz.map(|f| 1.0 / (2.0 * PI * f)),
        }
    }

    /// RK4 substeps per control period.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Holds the torque reference T_M* until the next call.
    pub fn set_command(&mut self, torque_ref: f64) {
        self.u = torque_ref;
    }

    /// The held parts (step, constant) of the raw profile at `t`.
    fn raw_held(&self, t: f64) -> f64 {
        let mut r = self.d.constant;
        if let Some(s) = &self.d.step
            && t >= s.start_s
            && t < s.end_s
        {
            r += s.amplitude;
        }
        r
    }

    fn raw_sine(&self, t: f64) -> f64 {
        self.d.sine.as_ref().map_or(0.0, |s| {
            s.amplitude * (2.0 * PI * s.frequency_hz * t + s.phase_rad).sin()
        })
    }

    fn d_l_of(&self, x: &State, raw: f64) -> f64 {
        if self.tau_d.is_some() { x[D_F] } else { raw }
    }

    fn deriv(&self, x: &State, held: f64, t: f64) -> State {
        let c = &self.c;
        let raw = held + self.raw_sine(t);
        let ts = c.k * dead_zone(x[TH_M] - x[TH_L], c.backlash_eps);
        let dl = self.d_l_of(x, raw);
        let mut dx = State::zeros();
        dx[TH_M] = x[W_M];
        dx[W_M] = (x[T_M] - c.d_m * x[W_M] - ts) / c.j_m;
        dx[TH_L] = x[W_L];
        dx[W_L] = (ts + dl - c.d_l * x[W_L]) / c.j_l;
        dx[T_M] = (self.u - x[T_M]) / self.tau_c;
        dx[D_F] = match self.tau_d {
            Some(tau) => (raw - x[D_F]) / tau,
            None => 0.0,
        };
        dx[W_MOD] = (dl - c.d_l * x[W_MOD]) / c.j_l;
        dx
    }

    fn rk4(&self, x: &State, held: f64, t: f64, h: f64) -> State {
        let k1 = self.deriv(x, held, t);
        let k2 = self.deriv(&(x + k1 * (0.5 * h)), held, t + 0.5 * h);
        let k3 = self.deriv(&(x + k2 * (0.5 * h)), held, t + 0.5 * h);
        let k4 = self.deriv(&(x + k3 * h), held, t + h);
        x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
    }

    /// Which side of the dead zone Δθ is on: −1 contact one way, 0 free, +1 contact other way.
    fn region(&self, x: &State) -> i8 {
        let d = x[TH_M] - x[TH_L];
        let e = self.c.backlash_eps;
        if d > e {
            1
        } else if d < -e {
            -1
        } else {
            0
        }
    }

    /// Integrates one control period with the held command.
    ///
    /// The dead zone makes the right-hand side non-smooth where |Δθ| = ε (impacts), which
    /// would cut RK4 to low order there. A substep that changes side is therefore split at the
    /// crossing, located by regula falsi (Illinois) on Δθ, so both pieces are smooth.
    pub fn advance(&mut self) {
        let h = self.period / self.substeps as f64;
        let t0 = self.periods_done as f64 * self.period;
        let eps = self.c.backlash_eps;
        for j in 0..self.substeps {
            let t = t0 + j as f64 * h;
            let held = self.raw_held(t + 0.5 * h);
            let mut x = self.x;
            let (mut tt, mut rest) = (t, h);
            for split in 0..3 {
                let x1 = self.rk4(&x, held, tt, rest);
                let (r0, r1) = (self.region(&x), self.region(&x1));
                if r0 == r1 || eps == 0.0 || split == 2 {
                    x = x1;
                    break;
                }
                // The boundary crossed first: leaving contact crosses r0's edge, entering
                // crosses r1's.
                let b = if r0 != 0 {
                    r0 as f64 * eps
                } else {
                    r1 as f64 * eps
                };
                let g = |y: &State| y[TH_M] - y[TH_L] - b;
                let (mut lo, mut hi) = (0.0, 1.0);
                let (mut glo, mut ghi) = (g(&x), g(&x1));
                // The state at `hi`, just past the crossing: continuing from there keeps the
                // clock and the state together and the rest of the substep smooth.
                let mut x_hi = x1;
                let mut side = 0i8;
                for _ in 0..12 {
                    let s = (lo * ghi - hi * glo) / (ghi - glo);
                    let xs = self.rk4(&x, held, tt, s * rest);
                    let gs = g(&xs);
                    if gs.abs() < 1e-16 {
                        hi = s;
                        x_hi = xs;
                        break;
                    }
                    if (gs < 0.0) == (glo < 0.0) {
                        lo = s;
                        glo = gs;
                        if side == -1 {
                            ghi *= 0.5;
                        }
                        side = -1;
                    } else {
                        hi = s;
                        ghi = gs;
                        x_hi = xs;
                        if side == 1 {
                            glo *= 0.5;
                        }
                        side = 1;
                    }
                }
                if hi >= 1.0 - 1e-12 {
                    x = x1;
                    break;
                }
                x = x_hi;
                tt += hi * rest;
                rest -= hi * rest;
            }
            self.x = x;
        }
        self.periods_done += 1;
    }

    /// Plant time [s].
    pub fn time(&self) -> f64 {
        self.periods_done as f64 * self.period
    }
    /// θ_M [rad].
    pub fn theta_m(&self) -> f64 {
        self.x[TH_M]
    }
    /// θ_L [rad].
    pub fn theta_l(&self) -> f64 {
        self.x[TH_L]
    }
    /// ω_M [rad/s].
    pub fn omega_m(&self) -> f64 {
        self.x[W_M]
    }
    /// ω_L [rad/s].
    pub fn omega_l(&self) -> f64 {
        self.x[W_L]
    }
    /// T_M after the current loop [Nm].
    pub fn torque_motor(&self) -> f64 {
        self.x[T_M]
    }
    /// Δθ = θ_M − θ_L [rad].
    pub fn dtheta(&self) -> f64 {
        self.x[TH_M] - self.x[TH_L]
    }
    /// T_s [Nm].
    pub fn shaft_torque(&self) -> f64 {
        self.c.k * dead_zone(self.dtheta(), self.c.backlash_eps)
    }
    /// d_L at the current time [Nm] (the value acting at the start of the next substep).
    pub fn d_l(&self) -> f64 {
        let t = self.time();
        let raw = self.raw_held(t) + self.raw_sine(t);
        self.d_l_of(&self.x, raw)
    }
    /// ω of the model 1/(J_L s + D_L) driven by d_L [rad/s].
    pub fn omega_model(&self) -> f64 {
        self.x[W_MOD]
    }
}

/// Rounds `angle` to the nearest encoder count of a `bits`-bit encoder (per revolution).
#[inline]
pub fn quantise(angle: f64, bits: Option<u32>) -> f64 {
    match bits {
        Some(b) => {
            let q = 2.0 * PI / (1u64 << b) as f64;
            (angle / q).round() * q
        }
        None => angle,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StepProfile;
    use approx::assert_relative_eq;

    fn constant(d: f64) -> DisturbanceConfig {
        DisturbanceConfig {
            constant: d,
            lowpass_hz: None,
            ..Default::default()
        }
    }

    #[test]
    fn free_load_inside_backlash_follows_first_order_solution() {
        let c = PlantConfig {
            backlash_eps: 10.0, // wide enough that the load never reaches the motor here
            ..Default::default()
        };
        let d = 0.02;
        let mut p = Plant::new(&c, &constant(d), 1e-4);
        for k in 1..=5000 {
            p.advance();
            let t = k as f64 * 1e-4;
            let exact = d / c.d_l * (1.0 - (-t * c.d_l / c.j_l).exp());
            assert_relative_eq!(p.omega_l(), exact, max_relative = 1e-9, epsilon = 1e-12);
            assert_eq!(p.shaft_torque(), 0.0);
            assert_eq!(p.omega_m(), 0.0);
            // The model response is the same ODE, so it matches ω_L exactly while free.
            assert_relative_eq!(p.omega_model(), p.omega_l(), max_relative = 1e-12);
        }
    }

    #[test]
    fn rigid_contact_reaches_viscous_steady_state() {
        let c = PlantConfig {
            backlash_eps: 0.0,
            ..Default::default()
        };
        let torque = 0.05;
        let mut p = Plant::new(&c, &constant(0.0), 1e-3);
        p.set_command(torque);
        for _ in 0..10_000 {
            // 10 s: 50 time constants J_all/D_all, and the lightly damped shaft resonance
            // (decay ≈ 2.3 /s) has died out to ~1e-10 of its start.
            p.advance();
        }
        assert_relative_eq!(p.omega_m(), torque / (c.d_m + c.d_l), max_relative = 1e-6);
        assert_relative_eq!(p.omega_l(), torque / (c.d_m + c.d_l), max_relative = 1e-6);
        // Shaft torque then carries the load's friction: T_s = D_L ω.
        assert_relative_eq!(p.shaft_torque(), c.d_l * p.omega_l(), max_relative = 1e-5);
    }

    #[test]
    fn dead_zone_transmits_nothing_inside_and_k_times_excess_outside() {
        let c = PlantConfig::default();
        let mut p = Plant::new(&c, &constant(0.02), 1e-4);
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..3000 {
            p.advance();
            let dt = p.dtheta();
            if dt.abs() <= c.backlash_eps {
                assert_eq!(p.shaft_torque(), 0.0, "Δθ = {dt}");
                inside += 1;
            } else {
                let excess = dt - dt.signum() * c.backlash_eps;
                assert_relative_eq!(p.shaft_torque(), c.k * excess, max_relative = 1e-12);
                outside += 1;
            }
        }
        assert!(
            inside > 10 && outside > 10,
            "inside {inside}, outside {outside}"
        );
        assert_eq!(dead_zone(0.006, 0.006), 0.0);
        assert_eq!(dead_zone(-0.007, 0.006), -0.007 + 0.006);
    }

    /// The paper's uncontrolled case (impacts in the backlash are the hardest part to
    /// integrate): halving the substep changes ω_L by less than 1e-5 rad/s at every sample.
    #[test]
    fn substep_halving_converges_with_impacts() {
        let d = DisturbanceConfig {
            step: Some(StepProfile {
                amplitude: 0.02,
                start_s: 0.05,
                end_s: 0.25,
            }),
            ..Default::default()
        };
        let run = |h: f64| {
            let c = PlantConfig {
                max_substep_s: h,
                ..Default::default()
            };
            let mut p = Plant::new(&c, &d, 1e-4);
            (0..5000)
                .map(|_| {
                    p.advance();
                    p.omega_l()
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = (run(1e-5), run(0.5e-5));
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        eprintln!("substep halving with impacts: max |Δω_L| = {worst:e} rad/s");
        assert!(worst < 1e-5, "max |Δω_L| = {worst:e} rad/s");
        // ...and the scenario really has impacts.
        let peak = a.iter().cloned().fold(0.0, f64::max);
        assert!(peak > 0.1, "peak {peak}");
    }

    #[test]
    fn quantisation_rounds_to_counts() {
        let q = 2.0 * PI / (1u64 << 20) as f64;
        assert_eq!(quantise(0.4 * q, Some(20)), 0.0);
        assert_relative_eq!(quantise(2.6 * q, Some(20)), 3.0 * q);
        assert_eq!(quantise(0.123, None), 0.123);
    }
}
