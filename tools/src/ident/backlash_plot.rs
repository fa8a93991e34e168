//! One reversal of the backlash identification plotted like the paper's Fig. 6: both encoder
//! angles, and Δθ with the separation t₁, the hit t₂ and the width 2ε between them.

use super::Width;
use crate::paper::plots::{PALETTE, Panel, Series, figure};
use std::path::{Path, PathBuf};

/// Writes `<dir>/backlash.png` and `.svg` for reversal `w` from the encoder angles (sample k
/// at k·`period_s`); returns the PNG's path.
pub fn plot_reversal(
    dir: &Path,
    period_s: f64,
    theta_m: &[f64],
    theta_l: &[f64],
    w: &Width,
) -> anyhow::Result<PathBuf> {
    // The crossing and a margin of a fifth of it (at least 10 ms) either side.
    let margin = (0.2 * (w.t2_s - w.t1_s)).max(10e-3);
    let (from, to) = (w.t1_s - margin, w.t2_s + margin);
    let range = (from / period_s).floor().max(0.0) as usize
        ..((to / period_s).ceil() as usize).min(theta_m.len().min(theta_l.len()));
    let trace = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
        range
            .clone()
            .map(|k| (k as f64 * period_s, f(k) * 1e3))
            .collect()
    };
    let dtheta = trace(&|k| theta_m[k] - theta_l[k]);
    let (lo, hi) = dtheta
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &(_, y)| (a.min(y), b.max(y)));
    let line = |name: String, color, points| Series {
        name,
        color,
        dashed: true,
        points,
    };
    let vertical = |t: f64| vec![(t, lo), (t, hi)];
    let horizontal = |y: f64| vec![(from, y * 1e3), (to, y * 1e3)];
    let angles = Panel {
        title: "(a) encoder angles".into(),
        y_label: "angle [mrad]".into(),
        series: vec![
            solid("θ_M (motor encoder)", PALETTE[0], trace(&|k| theta_m[k])),
            solid("θ_L (load encoder)", PALETTE[1], trace(&|k| theta_l[k])),
        ],
    };
    let torsion = Panel {
        title: format!(
            "(b) Δθ = θ_M − θ_L: 2ε = |Δθ(t₂) − Δθ(t₁)| = {:.3} mrad",
            w.width_rad * 1e3
        ),
        y_label: "Δθ [mrad]".into(),
        series: vec![
            solid("Δθ", PALETTE[2], dtheta.clone()),
            line(
                format!("t₁ = {:.4} s", w.t1_s),
                PALETTE[3],
                vertical(w.t1_s),
            ),
            line(
                format!("t₂ = {:.4} s", w.t2_s),
                PALETTE[4],
                vertical(w.t2_s),
            ),
            line(
                format!("Δθ(t₁) = {:.3} mrad", w.dtheta_t1_rad * 1e3),
                PALETTE[3],
                horizontal(w.dtheta_t1_rad),
            ),
            line(
                format!("Δθ(t₂) = {:.3} mrad", w.dtheta_t2_rad * 1e3),
                PALETTE[4],
                horizontal(w.dtheta_t2_rad),
            ),
        ],
    };
    let stem = dir.join("backlash");
    figure(
        &stem,
        &format!(
            "Backlash identification (Fig. 6): reversal at {:.3} s",
            w.reversal_s
        ),
        "time [s]",
        &[angles, torsion],
    )?;
    Ok(stem.with_extension("png"))
}

fn solid(name: &str, color: plotters::style::RGBColor, points: Vec<(f64, f64)>) -> Series {
    Series {
        name: name.into(),
        color,
        dashed: false,
        points,
    }
}
