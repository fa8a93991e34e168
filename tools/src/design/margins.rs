//! Stability margins of a sampled loop, broken at the torque command: the loop gain
//! L(z) = −K(z)·G(z) on the unit circle z = e^{jωT}, G the plant from T_M* to [θ_M, θ_L]
//! (with ZOH) and K the controller, so the loop closes where 1 + L = 0.
//!
//! Phase margin at |L| = 1, gain margin at ∠L = −180° (the factor on the whole controller,
//! up and down), modulus margin min |1 + L| (the distance of the Nyquist curve to −1). The
//! sweep runs from 0.01 Hz to the Nyquist frequency; crossings are refined by bisection.

use super::closed_loop::discrete_plant;
use super::controller::DiscreteController;
use super::plant::{PlantParams, Side};
use nalgebra::{Complex, DMatrix};
use serde::Serialize;

/// The margins of one loop; `None` where the curve has no such crossing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Margins {
    /// 180° − |∠L| at the lowest of the |L| = 1 crossings with the least margin [deg].
    pub phase_margin_deg: Option<f64>,
    /// Where it is measured [Hz].
    pub phase_margin_hz: Option<f64>,
    /// Factor by which the controller may grow before the loop is unstable [dB].
    pub gain_margin_db: Option<f64>,
    /// Where [Hz].
    pub gain_margin_hz: Option<f64>,
    /// Factor by which it may shrink (a negative number of dB), if the curve crosses −180°
    /// with |L| > 1 [dB].
    pub lower_gain_margin_db: Option<f64>,
    /// min |1 + L| (1 is ideal, 0.5 is a common design floor).
    pub modulus_margin: f64,
    /// Where [Hz].
    pub modulus_margin_hz: f64,
}

/// The loop gain L(e^{jωT}) of plant `side` with controller `c`.
pub struct LoopGain {
    phi: DMatrix<Complex<f64>>,
    gamma: DMatrix<Complex<f64>>,
    c: DiscreteController,
    period_s: f64,
}

fn complex(m: &DMatrix<f64>) -> DMatrix<Complex<f64>> {
    m.map(|v| Complex::new(v, 0.0))
}

/// (zI − A)⁻¹ B for complex z.
fn resolvent(
    a: &DMatrix<Complex<f64>>,
    b: &DMatrix<Complex<f64>>,
    z: Complex<f64>,
) -> DMatrix<Complex<f64>> {
    let n = a.nrows();
    let m = DMatrix::<Complex<f64>>::identity(n, n) * z - a;
    m.lu()
        .solve(b)
        .unwrap_or_else(|| DMatrix::from_element(n, b.ncols(), Complex::new(f64::INFINITY, 0.0)))
}

impl LoopGain {
    /// The loop of `side` at `period_s` under `c`.
    pub fn new(p: &PlantParams, side: Side, period_s: f64, c: &DiscreteController) -> Self {
        let (phi, gamma) = discrete_plant(p, side, period_s);
        Self {
            phi: complex(&phi),
            gamma: complex(&gamma.columns(0, 1).into_owned()),
            c: c.clone(),
            period_s,
        }
    }

    /// L at frequency `hz`.
    pub fn at(&self, hz: f64) -> Complex<f64> {
        let w = 2.0 * std::f64::consts::PI * hz * self.period_s;
        let z = Complex::new(w.cos(), w.sin());
        let g = complex(&PlantParams::outputs()) * resolvent(&self.phi, &self.gamma, z);
        let k = if self.c.a.nrows() == 0 {
            complex(&self.c.d)
        } else {
            complex(&self.c.c) * resolvent(&complex(&self.c.a), &complex(&self.c.b), z)
                + complex(&self.c.d)
        };
        -(k * g)[(0, 0)]
    }

    /// The margins over 0.01 Hz … Nyquist.
    pub fn margins(&self) -> Margins {
        let nyq = 0.5 / self.period_s;
        let n = 6000;
        let lo: f64 = 0.01;
        let f: Vec<f64> = (0..=n)
            .map(|i| lo * (nyq / lo).powf(i as f64 / n as f64))
            .collect();
        let l: Vec<Complex<f64>> = f.iter().map(|&h| self.at(h)).collect();
        let mut pm: Option<(f64, f64)> = None;
        let mut up: Option<(f64, f64)> = None;
        let mut down: Option<f64> = None;
        let mut phase_cross = |h: f64, re: f64| {
            if re < 0.0 {
                let g = -1.0 / re;
                if g > 1.0 && up.is_none_or(|(u, _)| g < u) {
                    up = Some((g, h));
                } else if g < 1.0 && down.is_none_or(|d| g > d) {
                    down = Some(g);
                }
            }
        };
        for i in 1..=n {
            let (a, b) = (l[i - 1], l[i]);
            if (a.norm() - 1.0).signum() != (b.norm() - 1.0).signum() {
                let h = self.refine(f[i - 1], f[i], |x| x.norm() - 1.0);
                let arg = self.at(h).arg().to_degrees();
                let m = 180.0 - arg.abs();
                if pm.is_none_or(|(p, _)| m < p) {
                    pm = Some((m, h));
                }
            }
            if a.im.signum() != b.im.signum() && a.im != 0.0 {
                let h = self.refine(f[i - 1], f[i], |x| x.im);
                phase_cross(h, self.at(h).re);
            }
        }
        // At the Nyquist frequency L is real: a crossing of the negative real axis there.
        phase_cross(nyq, l[n].re);
        let (mi, _) = l
            .iter()
            .enumerate()
            .map(|(i, x)| (i, (x + 1.0).norm()))
            .fold((0, f64::MAX), |b, c| if c.1 < b.1 { c } else { b });
        let (mh, mm) = self.golden_min(f[mi.saturating_sub(1)], f[(mi + 1).min(n)]);
        let db = |g: f64| 20.0 * g.log10();
        Margins {
            phase_margin_deg: pm.map(|p| p.0),
            phase_margin_hz: pm.map(|p| p.1),
            gain_margin_db: up.map(|u| db(u.0)),
            gain_margin_hz: up.map(|u| u.1),
            lower_gain_margin_db: down.map(db),
            modulus_margin: mm,
            modulus_margin_hz: mh,
        }
    }

    /// Bisection in frequency for a sign change of `f(L)` between `a` and `b`.
    fn refine(&self, mut a: f64, mut b: f64, f: impl Fn(Complex<f64>) -> f64) -> f64 {
        let sa = f(self.at(a)).signum();
        for _ in 0..50 {
            let m = 0.5 * (a + b);
            if f(self.at(m)).signum() == sa {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    }

    /// Golden-section search of min |1 + L| on [a, b]: (frequency, value).
    fn golden_min(&self, mut a: f64, mut b: f64) -> (f64, f64) {
        let r = 0.5 * (5f64.sqrt() - 1.0);
        let g = |h: f64| (self.at(h) + 1.0).norm();
        for _ in 0..60 {
            let (c, d) = (b - r * (b - a), a + r * (b - a));
            if g(c) < g(d) {
                b = d;
            } else {
                a = c;
            }
        }
        let h = 0.5 * (a + b);
        (h, g(h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::controller::impedance_force;
    use approx::assert_relative_eq;

    /// Velocity P on a pure inertia with an ideal actuator: the gain margin is the distance
    /// to the exact limit K = 2J/T (see `limits`), 20·log10(2J/(T K)).
    #[test]
    fn gain_margin_of_velocity_loop_matches_its_limit() {
        let p = PlantParams {
            d_m: 0.0,
            k: 0.0,
            current_loop_hz: 1e7,
            ..PlantParams::table1()
        };
        let t = 1e-3;
        let kp = 0.6;
        let m = LoopGain::new(&p, Side::Free, t, &impedance_force(kp, t)).margins();
        let expect = 20.0 * (2.0 * p.j_m / (t * kp)).log10();
        assert_relative_eq!(m.gain_margin_db.unwrap(), expect, epsilon = 0.01);
        // At the phase crossover L = −1/GM, so |1 + L| there bounds the modulus margin.
        let gm = 10f64.powf(m.gain_margin_db.unwrap() / 20.0);
        assert!(m.modulus_margin > 0.0 && m.modulus_margin <= 1.0 - 1.0 / gm + 1e-9);
    }
}
