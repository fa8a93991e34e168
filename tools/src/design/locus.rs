//! Root loci like the paper's Figs 8 and 9: the loop's poles as K' varies, for P only
//! (continuous, as Fig. 8) and for the PD at the designed K_d (sampled, the plug-in's
//! arithmetic at the config's rate; each pole z shown as s = ln(z)/T so both figures share
//! the s-plane).

use super::closed_loop::{continuous_p_loop, discrete_loop};
use super::controller::pd_torsional;
use super::plant::{PlantParams, Side};
use nalgebra::Complex;

/// The poles of one loop at one gain [rad/s].
#[derive(Debug, Clone)]
pub struct LocusPoint {
    /// K' [Nm/rad].
    pub gain: f64,
    /// Poles in the s-plane.
    pub poles: Vec<Complex<f64>>,
}

/// Which loop a locus is of.
#[derive(Debug, Clone, Copy)]
pub enum LocusLoop {
    /// P only, continuous.
    P,
    /// PD with this K_d and derivative cutoff, sampled every `period_s`.
    Pd {
        /// K_d [Nms/rad].
        k_d: f64,
        /// Derivative low-pass cutoff [Hz].
        cutoff_hz: f64,
        /// Control period [s].
        period_s: f64,
    },
}

/// Poles at gain `k_p` in the s-plane.
pub fn poles_at(p: &PlantParams, side: Side, l: LocusLoop, k_p: f64) -> Vec<Complex<f64>> {
    match l {
        LocusLoop::P => continuous_p_loop(p, side, k_p).poles(),
        LocusLoop::Pd {
            k_d,
            cutoff_hz,
            period_s,
        } => discrete_loop(
            p,
            side,
            period_s,
            &pd_torsional(k_p, k_d, cutoff_hz, period_s),
        )
        .poles()
        .into_iter()
        // z = 0 (a pure delay state) has no s-plane image.
        .filter(|z| z.norm() > 1e-12)
        .map(|z| z.ln() / period_s)
        .collect(),
    }
}

/// The locus over `points` gains spaced geometrically on [`from`, `to`].
pub fn locus(
    p: &PlantParams,
    side: Side,
    l: LocusLoop,
    from: f64,
    to: f64,
    points: usize,
) -> Vec<LocusPoint> {
    (0..points)
        .map(|i| {
            let gain = from * (to / from).powf(i as f64 / (points - 1).max(1) as f64);
            LocusPoint {
                gain,
                poles: poles_at(p, side, l, gain),
            }
        })
        .collect()
}
