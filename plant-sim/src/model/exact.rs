//! The exact integrator: on each side of the dead zone the plant is linear, so its motion over
//! any interval is a matrix exponential, taken at start-up.
//!
//! The augmented state z = [x, sin φ(t), cos φ(t), T_M*, r_held, 1] (φ(t) = 2π f t + φ₀ of the
//! sine part, r_held the step and constant parts) obeys ż = M_s z on side s of the dead zone,
//! with M_s read off `Model::rhs` column by column, so both integrators share one set of
//! equations. Over a time τ, z(τ) = exp(M_s τ) z(0) exactly: the sine as the solution of its
//! own oscillator, the held parts and the dead zone's offset as constants. The exponentials
//! are taken on a balanced M_s (power-of-two diagonal scaling), which keeps their small
//! entries (θ̇ = ω next to K/J_M ≈ 1e5) accurate to rounding.
//!
//! Per control period T with n substeps h = T / n, each side keeps, computed once:
//! * exp(M_s T) (its top rows), which advances a whole period in one product;
//! * the rows e_Δᵀ exp(M_s j h), j = 1..n−1, which give Δθ at the substep ends (12 products
//!   each), to check that the period stays on one side;
//! * exp(M_s h 2⁻ᵇ), b = 0..=[`TICK_BITS`], which advance any whole number of ticks
//!   (h 2⁻³², ≈ 2e-15 s at 10 µs) and bisect a crossing to one tick.
//!
//! A period that stays on its side, checked at every substep end, takes the one product. Else
//! (and in a period with a step edge) it is advanced substep by substep; a substep that ends on
//! another side is bisected to the tick where Δθ crosses ±ε, and the rest of the period goes on
//! from there with the new side's dynamics. As with any sampled check, an excursion that enters
//! and leaves contact within one substep (a graze shorter than `plant.max_substep_s`) is not
//! seen; `stability` keeps the substep short against the plant's fastest mode.
//!
//! Real-time path: [`Integrator::advance`] allocates nothing, takes no lock and makes no
//! syscall (fixed-size matrices; the tables are built in [`Integrator::new`]).

use super::{Integrator, Model, State, TH_L, TH_M};
use nalgebra::{SMatrix, SVector};
use std::f64::consts::PI;

const N: usize = 12;
type Aug = SVector<f64, N>;
type Mat = SMatrix<f64, N, N>;
const S: usize = 7;
const C: usize = 8;
const U: usize = 9;
const HELD: usize = 10;
const ONE: usize = 11;

/// A substep is 2^TICK_BITS ticks, the unit crossings and step edges are located to.
pub const TICK_BITS: u32 = 32;
const SUB: u64 = 1 << TICK_BITS;

/// Crossings located per period before the rest of it only switches sides at substep ends (a
/// guard against a state chattering on the edge of the dead zone).
const MAX_CROSSINGS: u32 = 16;

/// One side of the dead zone: its propagators (see the module doc).
#[derive(Debug, Clone)]
struct Side {
    period: SMatrix<f64, 7, N>,
    /// The check rows by component: `checks[i * m + j]` is component i of the row of substep
    /// end j + 1 (m = n − 1), so Δθ at every substep end is 12 contiguous multiply-adds.
    checks: Vec<f64>,
    /// `ladder[b]` advances 2^b ticks; `ladder[TICK_BITS]` one substep.
    ladder: Vec<Mat>,
}

/// Exact integration of the piecewise-linear plant (see the module doc).
#[derive(Debug, Clone)]
pub struct Exact {
    /// Free, contact with Δθ > ε, contact with Δθ < −ε.
    sides: [Side; 3],
    /// Δθ at the substep ends of the period being checked (n − 1 of them).
    scratch: Vec<f64>,
    eps: f64,
    period: f64,
    substeps: u32,
    /// ω [rad/s], amplitude and phase of the sine part (zeros without one).
    sine: (f64, f64, f64),
    /// The edges of the step part [s].
    edges: [f64; 2],
}

impl Exact {
    /// The side's index: 0 free, 1 contact with Δθ > ε, 2 with Δθ < −ε. Without a dead zone
    /// (ε = 0) the shaft is linear everywhere: always side 1.
    #[inline]
    fn side_of(&self, dtheta: f64) -> usize {
        if self.eps == 0.0 || dtheta > self.eps {
            1
        } else if dtheta < -self.eps {
            2
        } else {
            0
        }
    }

    #[inline]
    fn side_of_z(&self, z: &Aug) -> usize {
        self.side_of(z[TH_M] - z[TH_L])
    }

    /// The whole period in one product, if every substep end is on side `s`.
    fn whole_period(&mut self, z: &Aug, s: usize) -> Option<State> {
        let side = &self.sides[s];
        if self.eps > 0.0 && !self.scratch.is_empty() {
            let m = self.scratch.len();
            self.scratch.fill(0.0);
            for (i, zi) in z.iter().enumerate() {
                let g = &side.checks[i * m..(i + 1) * m];
                for (acc, gi) in self.scratch.iter_mut().zip(g) {
                    *acc += zi * gi;
                }
            }
            let (lo, hi) = self
                .scratch
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                    (lo.min(*d), hi.max(*d))
                });
            if self.side_of(lo) != s || self.side_of(hi) != s {
                return None;
            }
        }
        let x = side.period * z;
        (self.side_of(x[TH_M] - x[TH_L]) == s).then_some(x)
    }

    /// z advanced by `ticks` ≤ one substep on side `s`.
    fn ticks(&self, s: usize, z: &Aug, ticks: u64) -> Aug {
        let ladder = &self.sides[s].ladder;
        if ticks == SUB {
            return ladder[TICK_BITS as usize] * z;
        }
        let mut z = *z;
        for b in (0..TICK_BITS).rev() {
            if ticks & (1 << b) != 0 {
                z = ladder[b as usize] * z;
            }
        }
        z
    }

    /// Bisects, in power-of-two ticks, a crossing inside `step` ticks from `z_lo` (on side
    /// `s`) to `z_end` (not): returns the first tick found off side `s`, and z there.
    fn locate(&self, s: usize, z_lo: &Aug, z_end: &Aug, step: u64) -> (u64, Aug) {
        let ladder = &self.sides[s].ladder;
        let (mut lo, mut hi) = (0u64, step);
        let (mut z_lo, mut z_hi) = (*z_lo, *z_end);
        for b in (0..TICK_BITS).rev() {
            let mid = lo + (1 << b);
            if mid >= hi {
                continue;
            }
            let z = ladder[b as usize] * z_lo;
            if self.side_of_z(&z) == s {
                (lo, z_lo) = (mid, z);
            } else {
                (hi, z_hi) = (mid, z);
            }
        }
        (hi, z_hi)
    }

    /// Advances `z` by `ticks` starting on side `*s`, switching sides at each crossing.
    fn segment(&self, z: &mut Aug, s: &mut usize, ticks: u64, crossings: &mut u32) {
        let mut left = ticks;
        while left > 0 {
            let step = left.min(SUB);
            let z1 = self.ticks(*s, z, step);
            let s1 = self.side_of_z(&z1);
            if s1 == *s || *crossings >= MAX_CROSSINGS {
                (*z, *s) = (z1, s1);
                left -= step;
                continue;
            }
            let (dt, zc) = self.locate(*s, z, &z1, step);
            *crossings += 1;
            (*z, *s) = (zc, self.side_of_z(&zc));
            left -= dt;
        }
    }

    /// The tick of the period at which a step edge at `t` falls, if strictly inside it.
    fn edge_tick(&self, t: f64, t0: f64, total: u64) -> Option<u64> {
        if !(t > t0 && t < t0 + self.period) {
            return None;
        }
        let k = ((t - t0) / self.period * total as f64).round();
        (k > 0.0 && k < total as f64).then_some(k as u64)
    }
}

/// ż = M z on dead-zone side `side` (+1, −1 or 0), as the model's equations give it.
fn generator(m: &Model, side: i8, sine: (f64, f64, f64)) -> Mat {
    let (w, amp, _) = sine;
    let mut a = Mat::zeros();
    for j in 0..N {
        let z = Aug::from_fn(|i, _| if i == j { 1.0 } else { 0.0 });
        let x: State = z.fixed_rows::<7>(0).into_owned();
        let raw = z[HELD] + amp * z[S];
        let dx = m.rhs(side, &x, z[U], raw, z[ONE]);
        a.fixed_view_mut::<7, 1>(0, j).copy_from(&dx);
        a[(S, j)] = w * z[C];
        a[(C, j)] = -w * z[S];
    }
    a
}

/// Power-of-two diagonal scaling d (Parlett–Reinsch balancing) such that D⁻¹ A D has rows and
/// columns of comparable size. The plant's A mixes rates from 1 (θ̇ = ω) to K/J_M ≈ 1e5, and
/// the exponential of the raw matrix carries an error relative to its largest entries, ≈ 1e-11
/// relative in the small ones; exp(A τ) = D exp(D⁻¹ A D τ) D⁻¹ is exact in the scaling.
fn balancing(a: &Mat) -> Aug {
    let mut b = *a;
    let mut d = Aug::repeat(1.0);
    for _ in 0..100 {
        let mut done = true;
        for i in 0..N {
            let (mut c, mut r) = (0.0, 0.0);
            for j in (0..N).filter(|&j| j != i) {
                c += b[(j, i)].abs();
                r += b[(i, j)].abs();
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            while c * f * f < r / 2.0 {
                f *= 2.0;
            }
            while c * f * f > r * 2.0 {
                f /= 2.0;
            }
            if f != 1.0 {
                done = false;
                d[i] *= f;
                b.column_mut(i).scale_mut(f);
                b.row_mut(i).scale_mut(1.0 / f);
            }
        }
        if done {
            break;
        }
    }
    d
}

/// exp(A τ), computed on the balanced matrix (see [`balancing`]).
fn expm(a: &Mat, d: &Aug, tau: f64) -> Mat {
    let b = Mat::from_fn(|i, j| a[(i, j)] * d[j] / d[i]);
    let e = (b * tau).exp();
    Mat::from_fn(|i, j| e[(i, j)] * d[i] / d[j])
}

fn side_tables(a: &Mat, period: f64, substeps: u32) -> Side {
    let h = period / substeps as f64;
    let d = balancing(a);
    let ladder: Vec<Mat> = (0..=TICK_BITS)
        .map(|b| expm(a, &d, h * 2f64.powi(b as i32 - TICK_BITS as i32)))
        .collect();
    let step = ladder[TICK_BITS as usize];
    let mut g = SMatrix::<f64, 1, N>::zeros();
    (g[TH_M], g[TH_L]) = (1.0, -1.0);
    let rows: Vec<_> = (1..substeps)
        .map(|_| {
            g *= step;
            g
        })
        .collect();
    let checks = (0..N)
        .flat_map(|i| rows.iter().map(move |r| r[i]))
        .collect();
    Side {
        period: expm(a, &d, period).fixed_rows::<7>(0).into_owned(),
        checks,
        ladder,
    }
}

impl Integrator for Exact {
    fn new(m: &Model, period: f64, substeps: u32) -> Self {
        let sine = m.d.sine.as_ref().map_or((0.0, 0.0, 0.0), |s| {
            (2.0 * PI * s.frequency_hz, s.amplitude, s.phase_rad)
        });
        let edges =
            m.d.step
                .as_ref()
                .map_or([f64::NAN; 2], |s| [s.start_s, s.end_s]);
        let side = |s| side_tables(&generator(m, s, sine), period, substeps);
        Self {
            sides: [side(0), side(1), side(-1)],
            scratch: vec![0.0; substeps as usize - 1],
            eps: m.c.backlash_eps,
            period,
            substeps,
            sine,
            edges,
        }
    }

    fn advance(&mut self, m: &Model, x: &mut State, u: f64, t0: f64) {
        let (w, _, phase) = self.sine;
        let (sin, cos) = if self.sine.1 != 0.0 {
            (w * t0 + phase).sin_cos()
        } else {
            (0.0, 0.0)
        };
        let mut z = Aug::zeros();
        z.fixed_rows_mut::<7>(0).copy_from(x);
        (z[S], z[C], z[U], z[ONE]) = (sin, cos, u, 1.0);
        let total = self.substeps as u64 * SUB;
        let tick_s = self.period / total as f64;
        // The period's pieces between step edges, each with its held value.
        let mut cuts = [0u64, total, total, total];
        for (i, e) in self.edges.iter().enumerate() {
            if let Some(k) = self.edge_tick(*e, t0, total) {
                cuts[i + 1] = k;
            }
        }
        cuts[1..3].sort_unstable();
        let mut s = self.side_of(x[TH_M] - x[TH_L]);
        if cuts[1] == total {
            z[HELD] = m.raw_held(t0 + 0.5 * self.period);
            if let Some(x1) = self.whole_period(&z, s) {
                *x = x1;
                return;
            }
        }
        let mut crossings = 0;
        for piece in cuts.windows(2).filter(|p| p[1] > p[0]) {
            z[HELD] = m.raw_held(t0 + 0.5 * (piece[0] + piece[1]) as f64 * tick_s);
            self.segment(&mut z, &mut s, piece[1] - piece[0], &mut crossings);
        }
        *x = z.fixed_rows::<7>(0).into_owned();
    }
}
