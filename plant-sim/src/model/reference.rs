//! The reference integrator: fixed-step RK4, the simulator's integrator before [`super::Exact`]
//! replaced it, kept to check the exact one against (convergence tests) and to compare costs
//! (`benches/plant.rs`). Its numbers are those of the earlier simulator, bit for bit.
//!
//! Each control period is split into `substeps` equal RK4 steps. The step and constant parts of
//! r(t) are held over each substep at their midpoint value, so a step edge that falls on a
//! substep boundary (as the paper's 0.05 s and 0.25 s do at 1 and 10 kHz) is integrated without
//! smearing; a sine part is evaluated at every RK4 stage. A substep that changes dead-zone side
//! is split at the crossing, located by regula falsi (Illinois) on Δθ, so both pieces are smooth.
//!
//! ```
//! use backdrive_plant_sim::model::{Plant, Rk4};
//! use backdrive_plant_sim::config::{PlantConfig, DisturbanceConfig};
//! let c = PlantConfig::default();
//! let mut p = Plant::<Rk4>::with_integrator(&c, &DisturbanceConfig::default(), 1e-4);
//! p.set_command(0.01);
//! p.advance();
//! assert!(p.omega_m() > 0.0);
//! ```

use super::{Integrator, Model, State, TH_L, TH_M};

/// Fixed-step RK4 with the dead-zone crossings located (see the module doc).
#[derive(Debug, Clone)]
pub struct Rk4 {
    substeps: u32,
    period: f64,
}

impl Integrator for Rk4 {
    fn new(_model: &Model, period: f64, substeps: u32) -> Self {
        Self { substeps, period }
    }

    fn advance(&mut self, m: &Model, x: &mut State, u: f64, t0: f64) {
        let h = self.period / self.substeps as f64;
        for j in 0..self.substeps {
            let t = t0 + j as f64 * h;
            let held = m.raw_held(t + 0.5 * h);
            *x = substep(m, x, u, held, t, h);
        }
    }
}

fn deriv(m: &Model, x: &State, u: f64, held: f64, t: f64) -> State {
    let dtheta = x[TH_M] - x[TH_L];
    m.rhs(m.side(dtheta), x, u, held + m.raw_sine(t), 1.0)
}

fn rk4(m: &Model, x: &State, u: f64, held: f64, t: f64, h: f64) -> State {
    let k1 = deriv(m, x, u, held, t);
    let k2 = deriv(m, &(x + k1 * (0.5 * h)), u, held, t + 0.5 * h);
    let k3 = deriv(m, &(x + k2 * (0.5 * h)), u, held, t + 0.5 * h);
    let k4 = deriv(m, &(x + k3 * h), u, held, t + h);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

fn side_of(m: &Model, x: &State) -> i8 {
    m.side(x[TH_M] - x[TH_L])
}

/// One RK4 substep of length `h` from `t`, split at a dead-zone crossing: the dead zone makes
/// the right-hand side non-smooth where |Δθ| = ε (impacts), which would cut RK4 to low order.
fn substep(m: &Model, x0: &State, u: f64, held: f64, t: f64, h: f64) -> State {
    let eps = m.c.backlash_eps;
    let mut x = *x0;
    let (mut tt, mut rest) = (t, h);
    for split in 0..3 {
        let x1 = rk4(m, &x, u, held, tt, rest);
        let (r0, r1) = (side_of(m, &x), side_of(m, &x1));
        if r0 == r1 || eps == 0.0 || split == 2 {
            return x1;
        }
        // The boundary crossed first: leaving contact crosses r0's edge, entering crosses r1's.
        let b = if r0 != 0 {
            r0 as f64 * eps
        } else {
            r1 as f64 * eps
        };
        let g = |y: &State| y[TH_M] - y[TH_L] - b;
        let (mut lo, mut hi) = (0.0, 1.0);
        let (mut glo, mut ghi) = (g(&x), g(&x1));
        // The state at `hi`, just past the crossing: continuing from there keeps the clock and
        // the state together and the rest of the substep smooth.
        let mut x_hi = x1;
        let mut side = 0i8;
        for _ in 0..12 {
            let s = (lo * ghi - hi * glo) / (ghi - glo);
            let xs = rk4(m, &x, u, held, tt, s * rest);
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
            return x1;
        }
        x = x_hi;
        tt += hi * rest;
        rest -= hi * rest;
    }
    x
}
