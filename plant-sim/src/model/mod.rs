//! The two-inertia plant with backlash, advanced one control period at a time.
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
//! r(t) is the disturbance profile: constant + step + sine (d_L = r(t) without a low-pass).
//! On each side of the dead zone (free, or in contact one way or the other) the model is
//! linear, so [`Plant`] integrates it exactly ([`exact`]): the matrix exponential of each
//! side's dynamics, taken once at start-up, advances the state; the dead-zone crossings are
//! located inside the period and the dynamics switch there. [`reference`] keeps the earlier
//! fixed-step RK4 integrator as the reference the convergence tests and the benchmark use.
//!
//! What is held over a control period: only the torque reference T_M* (zero-order hold, as a
//! drive holds its current reference between two control updates). The step's edges are
//! honoured at their own times (the period is split there) and the sine is integrated exactly,
//! so nothing of the disturbance is sampled.
//!
//! ```
//! use backdrive_plant_sim::model::Plant;
//! use backdrive_plant_sim::config::{PlantConfig, DisturbanceConfig};
//! let mut p = Plant::new(&PlantConfig::default(), &DisturbanceConfig::default(), 1e-4);
//! p.set_command(0.01);
//! p.advance();
//! assert!(p.omega_m() > 0.0);
//! ```

pub mod exact;
pub mod reference;

pub use exact::Exact;
pub use reference::Rk4;

use crate::config::{DisturbanceConfig, PlantConfig};
use nalgebra::SVector;
use std::f64::consts::PI;

/// The plant's state x (see the module doc for the order).
pub type State = SVector<f64, 7>;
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

/// The plant's equations and disturbance profile, shared by every integrator.
#[derive(Debug, Clone)]
pub struct Model {
    c: PlantConfig,
    d: DisturbanceConfig,
    tau_c: f64,
    tau_d: Option<f64>,
}

impl Model {
    fn new(c: &PlantConfig, d: &DisturbanceConfig) -> Self {
        Self {
            c: c.clone(),
            d: d.clone(),
            tau_c: 1.0 / (2.0 * PI * c.current_loop_hz),
            tau_d: d.lowpass_hz.map(|f| 1.0 / (2.0 * PI * f)),
        }
    }

    /// The piecewise-constant parts (step, constant) of the raw profile at `t`.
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

    /// Which side of the dead zone Δθ is on: +1 / −1 in contact one way or the other, 0 free.
    fn side(&self, dtheta: f64) -> i8 {
        let e = self.c.backlash_eps;
        if dtheta > e {
            1
        } else if dtheta < -e {
            -1
        } else {
            0
        }
    }

    /// ẋ on dead-zone side `side` for command `u` and raw profile value `raw`. `one` scales the
    /// dead zone's offset: 1 for the state itself, and the augmented state's constant when the
    /// exact integrator reads this off as a matrix (everything here is linear in x, u, raw and
    /// `one` on a given side).
    fn rhs(&self, side: i8, x: &State, u: f64, raw: f64, one: f64) -> State {
        let c = &self.c;
        let dtheta = x[TH_M] - x[TH_L];
        let ts = match side {
            1 => c.k * (dtheta - c.backlash_eps * one),
            -1 => c.k * (dtheta + c.backlash_eps * one),
            _ => 0.0,
        };
        let dl = self.d_l_of(x, raw);
        let mut dx = State::zeros();
        dx[TH_M] = x[W_M];
        dx[W_M] = (x[T_M] - c.d_m * x[W_M] - ts) / c.j_m;
        dx[TH_L] = x[W_L];
        dx[W_L] = (ts + dl - c.d_l * x[W_L]) / c.j_l;
        dx[T_M] = (u - x[T_M]) / self.tau_c;
        dx[D_F] = match self.tau_d {
            Some(tau) => (raw - x[D_F]) / tau,
            None => 0.0,
        };
        dx[W_MOD] = (dl - c.d_l * x[W_MOD]) / c.j_l;
        dx
    }
}

/// How a [`Plant`] gets from one control period to the next.
pub trait Integrator: Clone + std::fmt::Debug {
    /// Set up for `model` stepped every `period` s, with `substeps` ≥ 1 per period.
    fn new(model: &Model, period: f64, substeps: u32) -> Self;
    /// Advances `x` over the period starting at `t0`, with command `u` held.
    fn advance(&mut self, model: &Model, x: &mut State, u: f64, t0: f64);
}

/// The simulated plant; [`Exact`] integration unless built with [`Plant::with_integrator`].
#[derive(Debug, Clone)]
pub struct Plant<I: Integrator = Exact> {
    m: Model,
    x: State,
    u: f64,
    period: f64,
    substeps: u32,
    periods_done: u64,
    integrator: I,
}

impl Plant<Exact> {
    /// A plant at rest in the middle of the dead zone, stepped every `period` seconds, with
    /// the exact integrator. Everything it needs is computed here: `advance` allocates nothing.
    pub fn new(c: &PlantConfig, d: &DisturbanceConfig, period: f64) -> Self {
        Self::with_integrator(c, d, period)
    }
}

impl<I: Integrator> Plant<I> {
    /// As [`Plant::new`] with integrator `I` (e.g. the RK4 [`reference`]).
    pub fn with_integrator(c: &PlantConfig, d: &DisturbanceConfig, period: f64) -> Self {
        // At most `MAX_SUBSTEPS` once validated (see `stability`).
        let substeps = crate::stability::substep_count(period, c.max_substep_s) as u32;
        let m = Model::new(c, d);
        Self {
            integrator: I::new(&m, period, substeps),
            m,
            x: State::zeros(),
            u: 0.0,
            period,
            substeps,
            periods_done: 0,
        }
    }

    /// Substeps per control period: the exact integrator's dead-zone checks, the reference's
    /// RK4 steps (`plant.max_substep_s` long at most).
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Holds the torque reference T_M* until the next call.
    pub fn set_command(&mut self, torque_ref: f64) {
        self.u = torque_ref;
    }

    /// Integrates one control period with the held command.
    pub fn advance(&mut self) {
        let t0 = self.periods_done as f64 * self.period;
        self.integrator.advance(&self.m, &mut self.x, self.u, t0);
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
        self.m.c.k * dead_zone(self.dtheta(), self.m.c.backlash_eps)
    }
    /// d_L at the current time [Nm] (the value acting at the start of the next period).
    pub fn d_l(&self) -> f64 {
        let t = self.time();
        let raw = self.m.raw_held(t) + self.m.raw_sine(t);
        self.m.d_l_of(&self.x, raw)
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
mod tests;
