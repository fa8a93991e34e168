//! The linearised plant as the loop sees it: the two-inertia bench on one side of the dead
//! zone (free: K = 0, or in contact: K from the plant) with the current loop as a first-order
//! lag, in continuous state space.
//!
//! State x = [θ_M, ω_M, θ_L, ω_L, T_M], inputs [T_M*, d_L], outputs [θ_M, θ_L] — the same
//! equations the simulator integrates (`backdrive_plant_sim::model`), without the dead zone.

use super::DesignError;
use nalgebra::DMatrix;
use serde::Serialize;

/// Index of θ_M in the plant state.
pub const TH_M: usize = 0;
/// Index of ω_M.
pub const W_M: usize = 1;
/// Index of θ_L.
pub const TH_L: usize = 2;
/// Index of ω_L.
pub const W_L: usize = 3;
/// Index of T_M (the current loop's output).
pub const T_M: usize = 4;
/// Plant states.
pub const N: usize = 5;

/// Plant parameters of a two-inertia bench (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlantParams {
    /// Motor-side inertia J_M [kg m²].
    pub j_m: f64,
    /// Motor-side viscosity D_M [Nms/rad].
    pub d_m: f64,
    /// Shaft stiffness K [Nm/rad].
    pub k: f64,
    /// Load-side inertia J_L [kg m²].
    pub j_l: f64,
    /// Load-side viscosity D_L [Nms/rad].
    pub d_l: f64,
    /// Bandwidth of the current loop (first-order lag) [Hz].
    pub current_loop_hz: f64,
}

/// Which side of the backlash the linear model describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// Inside the backlash: no shaft torque (K = 0).
    Free,
    /// In contact: the shaft with the plant's K (the dead zone removed, as in Figs 8 and 9).
    Contact,
}

impl Side {
    /// Both sides, free first.
    pub const BOTH: [Side; 2] = [Side::Free, Side::Contact];

    /// Lower-case name for output.
    pub fn name(self) -> &'static str {
        match self {
            Side::Free => "free",
            Side::Contact => "contact",
        }
    }
}

impl PlantParams {
    /// The paper's Table I bench with its 1 kHz current loop.
    pub fn table1() -> Self {
        use backdrive_plant_sim::table1 as t;
        Self {
            j_m: t::J_M,
            d_m: t::D_M,
            k: t::K,
            j_l: t::J_L,
            d_l: t::D_L,
            current_loop_hz: 1000.0,
        }
    }

    /// Checks that every parameter is finite and in range; errors name the parameter.
    pub fn validate(&self, origin: &str) -> Result<(), DesignError> {
        let fields = [
            ("j_m", self.j_m, true),
            ("j_l", self.j_l, true),
            ("current_loop_hz", self.current_loop_hz, true),
            ("d_m", self.d_m, false),
            ("d_l", self.d_l, false),
            ("k", self.k, false),
        ];
        for (name, v, positive) in fields {
            let ok = v.is_finite() && if positive { v > 0.0 } else { v >= 0.0 };
            if !ok {
                let need = if positive { "> 0" } else { "≥ 0" };
                return Err(DesignError::Plant(format!(
                    "{origin}: `{name}` = {v} must be finite and {need}"
                )));
            }
        }
        Ok(())
    }

    /// Time constant of the current loop τ_c = 1/(2π f_c) [s].
    pub fn tau_c(&self) -> f64 {
        1.0 / (2.0 * std::f64::consts::PI * self.current_loop_hz)
    }

    /// Continuous dynamics on `side`: ẋ = A x + B [T_M*, d_L].
    pub fn continuous(&self, side: Side) -> (DMatrix<f64>, DMatrix<f64>) {
        let k = match side {
            Side::Free => 0.0,
            Side::Contact => self.k,
        };
        let mut a = DMatrix::zeros(N, N);
        a[(TH_M, W_M)] = 1.0;
        a[(W_M, TH_M)] = -k / self.j_m;
        a[(W_M, TH_L)] = k / self.j_m;
        a[(W_M, W_M)] = -self.d_m / self.j_m;
        a[(W_M, T_M)] = 1.0 / self.j_m;
        a[(TH_L, W_L)] = 1.0;
        a[(W_L, TH_M)] = k / self.j_l;
        a[(W_L, TH_L)] = -k / self.j_l;
        a[(W_L, W_L)] = -self.d_l / self.j_l;
        a[(T_M, T_M)] = -1.0 / self.tau_c();
        let mut b = DMatrix::zeros(N, 2);
        b[(T_M, 0)] = 1.0 / self.tau_c();
        b[(W_L, 1)] = 1.0 / self.j_l;
        (a, b)
    }

    /// Output matrix: the two encoders [θ_M, θ_L].
    pub fn outputs() -> DMatrix<f64> {
        let mut c = DMatrix::zeros(2, N);
        c[(0, TH_M)] = 1.0;
        c[(1, TH_L)] = 1.0;
        c
    }

    /// Resonance √(K(1/J_M + 1/J_L))/2π and antiresonance √(K/J_L)/2π [Hz].
    pub fn resonances_hz(&self) -> (f64, f64) {
        let tau = 2.0 * std::f64::consts::PI;
        (
            (self.k * (1.0 / self.j_m + 1.0 / self.j_l)).sqrt() / tau,
            (self.k / self.j_l).sqrt() / tau,
        )
    }
}
