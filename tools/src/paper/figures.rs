//! The paper's Section IV figures from the traces of a comparison: Fig. 14 (load-side
//! velocity), Fig. 15 (torsional angle), Fig. 16 (joint and load-side torque) and, when a
//! disturbance-observer controller is among the methods, Fig. 12 (its force estimate).

use super::analysis::Trace;
use super::plots::{PALETTE, Panel, Series, figure};
use super::{Method, labels, references};
use plotters::style::RGBColor;
use std::path::Path;

fn series(
    name: &str,
    color: RGBColor,
    dashed: bool,
    t: &[f64],
    y: impl Iterator<Item = f64>,
) -> Series {
    Series {
        name: name.to_string(),
        color,
        dashed,
        points: t.iter().copied().zip(y).collect(),
    }
}

fn panel(title: &str, y_label: &str) -> Panel {
    Panel {
        title: title.into(),
        y_label: y_label.into(),
        series: Vec::new(),
    }
}

/// The colour of method `i`.
fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

const BLACK: RGBColor = RGBColor(0, 0, 0);
const GREY: RGBColor = RGBColor(120, 120, 120);

/// Writes the figures of `methods` (with their traces) into `out`; returns the figure names.
pub fn write_figures(
    out: &Path,
    methods: &[Method],
    traces: &[Trace],
) -> anyhow::Result<Vec<String>> {
    let mut written = Vec::new();
    fig14(out, methods, traces)?;
    written.push("fig14".to_string());
    fig15(out, methods, traces)?;
    written.push("fig15".to_string());
    fig16(out, methods, traces)?;
    written.push("fig16".to_string());
    if fig12(out, methods, traces)? {
        written.push("fig12".to_string());
    }
    Ok(written)
}

/// Fig. 14: ω_L and its error from the model response (each method's own model response
/// where they differ, as the axes of a multi-axis run do).
fn fig14(out: &Path, methods: &[Method], traces: &[Trace]) -> anyhow::Result<()> {
    let mut a = panel("(a) ω_L responses", "ω_L [rad/s]");
    let mut b = panel(
        "(b) ω_L errors from the model response",
        "ω_L − ω_model [rad/s]",
    );
    for (i, (m, tr)) in labels(methods).iter().zip(traces).enumerate() {
        let t = tr.need("t")?;
        let (wl, wm) = (tr.need("omega_l")?, tr.need("omega_model")?);
        a.series
            .push(series(m, color(i), false, t, wl.iter().copied()));
        b.series.push(series(
            m,
            color(i),
            false,
            t,
            wl.iter().zip(wm).map(|(x, y)| x - y),
        ));
    }
    let model = references::columns(methods, color, traces, "omega_model")?;
    a.series
        .extend(references::dashed("Model 1/(J_L s + D_L)", BLACK, &model));
    figure(
        &out.join("fig14"),
        "Fig. 14 — load-side velocity",
        "time [s]",
        &own_scale(vec![a, b]),
    )
}

/// Fig. 15: Δθ with the backlash limits (each method's own ε where they differ).
fn fig15(out: &Path, methods: &[Method], traces: &[Trace]) -> anyhow::Result<()> {
    let mut p = panel("Δθ responses (dashed: ±ε)", "Δθ = θ_M − θ_L [mrad]");
    for (i, (m, tr)) in labels(methods).iter().zip(traces).enumerate() {
        p.series.push(series(
            m,
            color(i),
            false,
            tr.need("t")?,
            tr.need("dtheta")?.iter().map(|x| x * 1e3),
        ));
    }
    for (name, sign) in [("+ε", 1.0), ("−ε", -1.0)] {
        let eps = references::eps(methods, color, traces, sign)?;
        p.series.extend(references::dashed(name, GREY, &eps));
    }
    figure(
        &out.join("fig15"),
        "Fig. 15 — torsional angle",
        "time [s]",
        &own_scale(vec![p]),
    )
}

/// Fig. 16: shaft torque and load-side torque T_L = T_s + d_L (each method's own d_L where
/// they differ).
fn fig16(out: &Path, methods: &[Method], traces: &[Trace]) -> anyhow::Result<()> {
    let mut a = panel("(a) joint torque T_s", "T_s [Nm]");
    let mut b = panel("(b) load-side torque T_L = T_s + d_L", "T_L [Nm]");
    for (i, (m, tr)) in labels(methods).iter().zip(traces).enumerate() {
        let t = tr.need("t")?;
        let (ts, dl) = (tr.need("shaft_torque")?, tr.need("d_l")?);
        a.series
            .push(series(m, color(i), false, t, ts.iter().copied()));
        b.series.push(series(
            m,
            color(i),
            false,
            t,
            ts.iter().zip(dl).map(|(x, y)| x + y),
        ));
    }
    let loads = references::columns(methods, color, traces, "d_l")?;
    b.series.extend(references::dashed("d_L", BLACK, &loads));
    figure(
        &out.join("fig16"),
        "Fig. 16 — joint and load-side torque",
        "time [s]",
        &own_scale(vec![a, b]),
    )
}

/// Fig. 12: observer estimates against d_L, one panel per DOB method; false if there is none.
fn fig12(out: &Path, methods: &[Method], traces: &[Trace]) -> anyhow::Result<bool> {
    let mut panels = Vec::new();
    let names = labels(methods);
    let mut dobs: Vec<(usize, &Method, &Trace)> = methods
        .iter()
        .zip(traces)
        .enumerate()
        .filter(|(_, (m, _))| m.exp.controller.plugin == "impedance_dob")
        .map(|(i, (m, t))| (i, m, t))
        .collect();
    // As in the paper: (a) rigid body model, (b) two-inertia model.
    dobs.sort_by_key(|(_, m, _)| m.exp.controller.params["observer"] != "rigid");
    for (i, m, tr) in dobs {
        let observer = m.exp.controller.params["observer"]
            .as_str()
            .unwrap_or("?")
            .replace('_', "-");
        let t = tr.need("t")?;
        let letter = (b'a' + panels.len() as u8) as char;
        panels.push(Panel {
            title: format!("({letter}) {} — {observer} model based DOB", names[i]),
            y_label: "torque [Nm]".into(),
            series: vec![
                series(
                    "d_hat (estimate)",
                    color(i),
                    false,
                    t,
                    tr.need("d_hat")?.iter().copied(),
                ),
                series(
                    "d_L (true)",
                    BLACK,
                    true,
                    t,
                    tr.need("d_l")?.iter().copied(),
                ),
            ],
        });
    }
    if panels.is_empty() {
        return Ok(false);
    }
    figure(
        &out.join("fig12"),
        "Fig. 12 — force estimation by DOB",
        "time [s]",
        &panels,
    )?;
    Ok(true)
}

/// How much larger than every other method's a method's peak must be to be drawn on its own.
const OWN_SCALE_RATIO: f64 = 3.0;

/// Moves a method whose peak |y| in a panel exceeds [`OWN_SCALE_RATIO`] × every other
/// method's (the self-excited rigid-body DOB run) into a panel of its own right after it, with
/// the panel's references (dashed series), so it does not flatten the others. Needs three
/// methods or more: with two there is no "others" to compare against.
fn own_scale(panels: Vec<Panel>) -> Vec<Panel> {
    let mut out = Vec::new();
    for mut p in panels {
        let peak = |s: &Series| s.points.iter().map(|q| q.1.abs()).fold(0.0, f64::max);
        let mut peaks: Vec<(usize, f64)> = p
            .series
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.dashed)
            .map(|(i, s)| (i, peak(s)))
            .collect();
        peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
        let split = peaks.len() >= 3 && peaks[0].1 > OWN_SCALE_RATIO * peaks[1].1;
        if !split {
            out.push(p);
            continue;
        }
        let lone = p.series.remove(peaks[0].0);
        let mut own = Panel {
            title: format!("{} — {} on its own scale", p.title, lone.name),
            y_label: p.y_label.clone(),
            series: vec![lone],
        };
        own.series
            .extend(p.series.iter().filter(|s| s.dashed).cloned());
        out.push(p);
        out.push(own);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(name: &str, peak: f64, dashed: bool) -> Series {
        series(name, BLACK, dashed, &[0.0, 1.0], [0.0, peak].into_iter())
    }

    #[test]
    fn a_method_ten_times_larger_gets_its_own_panel_with_the_references() {
        let p = Panel {
            title: "(a) x".into(),
            y_label: "y".into(),
            series: vec![
                s("a", 1.0, false),
                s("big", 10.0, false),
                s("c", 2.0, false),
                s("ref", 1.0, true),
            ],
        };
        let out = own_scale(vec![p]);
        assert_eq!(out.len(), 2);
        let names = |p: &Panel| p.series.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&out[0]), ["a", "c", "ref"]);
        assert_eq!(names(&out[1]), ["big", "ref"]);
        assert!(out[1].title.contains("big"));
    }

    #[test]
    fn comparable_methods_stay_together() {
        let p = Panel {
            title: "x".into(),
            y_label: "y".into(),
            series: vec![s("a", 1.0, false), s("b", 2.9, false), s("c", 2.0, false)],
        };
        assert_eq!(own_scale(vec![p]).len(), 1);
        let two = Panel {
            title: "x".into(),
            y_label: "y".into(),
            series: vec![s("a", 1.0, false), s("b", 100.0, false)],
        };
        assert_eq!(
            own_scale(vec![two]).len(),
            1,
            "two methods: nothing to compare against"
        );
    }
}
