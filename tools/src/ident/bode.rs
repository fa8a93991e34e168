//! Bode plots of `freqresp --out`, like the paper's Figs 4 and 5: the measured points, the
//! fitted model (times the known lag, so both show the same path T_M* → θ), and the
//! coherence, on a log-frequency axis. SVG, and PNG rendered from it, with the bundled font
//! of [`crate::paper::plots`].

use super::freqresp::FreqResp;
use crate::paper::plots::{PALETTE, canvas, draw_legend, write_svg_png};
use anyhow::anyhow;
use nalgebra::Complex;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One panel: y label, measured points, model line (may be empty), y range.
struct Panel {
    y_label: &'static str,
    points: Vec<(f64, f64)>,
    line: Vec<(f64, f64)>,
}

/// Continuous phase in degrees along frequency.
fn unwrap_deg(g: &[Complex<f64>]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(g.len());
    for z in g {
        let mut p = z.arg().to_degrees();
        if let Some(&prev) = out.last() {
            p += 360.0 * ((prev - p) / 360.0).round();
        }
        out.push(p);
    }
    out
}

/// The magnitude, phase and coherence panels of one response.
fn panels(f: &[f64], meas: &[Complex<f64>], model: &[Complex<f64>], coh: &[f64]) -> [Panel; 3] {
    let db =
        |g: &[Complex<f64>]| -> Vec<f64> { g.iter().map(|z| 20.0 * z.norm().log10()).collect() };
    let pm = unwrap_deg(model);
    let mut pd = unwrap_deg(meas);
    // Same branch as the model at the first point.
    if let (Some(a), Some(b)) = (pm.first(), pd.first()) {
        let shift = 360.0 * ((a - b) / 360.0).round();
        pd.iter_mut().for_each(|p| *p += shift);
    }
    let zip = |y: Vec<f64>| f.iter().copied().zip(y).collect::<Vec<_>>();
    [
        Panel {
            y_label: "magnitude [dB rad/Nm]",
            points: zip(db(meas)),
            line: zip(db(model)),
        },
        Panel {
            y_label: "phase [deg]",
            points: zip(pd),
            line: zip(pm),
        },
        Panel {
            y_label: "coherence",
            points: zip(coh.to_vec()),
            line: Vec::new(),
        },
    ]
}

fn range(p: &Panel) -> (f64, f64) {
    if p.line.is_empty() {
        return (0.0, 1.05); // coherence
    }
    let ys = p
        .points
        .iter()
        .chain(&p.line)
        .map(|&(_, y)| y)
        .filter(|y| y.is_finite());
    let (lo, hi) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.06).max(1e-3);
    (lo - pad, hi + pad)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plotting failed: {e:?}");
    let root = canvas(root, title, 22)?;
    let f = panels[0].points.iter().map(|&(x, _)| x);
    let (f0, f1) = f.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    let (f0, f1) = (f0 / 1.1, f1 * 1.1);
    for (area, p) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let (y0, y1) = range(p);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d((f0..f1).log_scale(), y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("frequency [Hz]")
            .y_desc(p.y_label)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        let (cm, cf) = (PALETTE[0], PALETTE[3]);
        chart
            .draw_series(
                p.points
                    .iter()
                    .filter(|(_, y)| y.is_finite())
                    .map(|&pt| Circle::new(pt, 3, cm.filled())),
            )
            .map_err(e)?
            .label("measured")
            .legend(move |(x, y)| Circle::new((x + 12, y), 3, cm.filled()));
        if !p.line.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    p.line.iter().copied().filter(|(_, y)| y.is_finite()),
                    cf.stroke_width(2),
                ))
                .map_err(e)?
                .label("two-inertia fit")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], cf.stroke_width(3))
                });
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerLeft).map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png` (rendered from the SVG); returns both.
fn figure(stem: &Path, title: &str, panels: &[Panel]) -> anyhow::Result<Vec<PathBuf>> {
    let size = (1000, 300 * panels.len() as u32 + 40);
    write_svg_png(stem, size, |area| draw(area, title, panels))?;
    Ok(vec![stem.with_extension("png"), stem.with_extension("svg")])
}

/// Writes `freqresp_motor.{png,svg}` (Fig. 4: T_M* → θ_M) and `freqresp_load.{png,svg}`
/// (Fig. 5: T_M* → θ_L) into `out`; returns the files.
pub fn write(out: &Path, id: &FreqResp) -> anyhow::Result<Vec<PathBuf>> {
    let r = &id.response;
    // A dense line for the model, through the known lag like the measurement.
    let (lo, hi) = (
        r.freq_hz.first().copied().unwrap_or(1.0),
        r.freq_hz.last().copied().unwrap_or(1.0),
    );
    let fl: Vec<f64> = (0..400)
        .map(|i| lo * (hi / lo).powf(i as f64 / 399.0))
        .collect();
    let model: Vec<(Complex<f64>, Complex<f64>)> = fl
        .iter()
        .map(|&f| {
            let (m, l) = id.fit.model.response(f);
            let lag = id.lag.at(f);
            (m * lag, l * lag)
        })
        .collect();
    let (mm, ml): (Vec<_>, Vec<_>) = model.into_iter().unzip();
    let mut files = Vec::new();
    for (stem, title, meas, line, coh) in [
        (
            "freqresp_motor",
            "Frequency response T_M* → θ_M (cf. Fig. 4)",
            &r.g_m,
            &mm,
            &r.coh_m,
        ),
        (
            "freqresp_load",
            "Frequency response T_M* → θ_L (cf. Fig. 5)",
            &r.g_l,
            &ml,
            &r.coh_l,
        ),
    ] {
        let mut p = panels(&r.freq_hz, meas, line, coh);
        // The model line is on its own dense grid; the points stay on the measured lines.
        let dense = panels(&fl, line, line, &vec![f64::NAN; fl.len()]);
        p[0].line = dense[0].points.clone();
        p[1].line = dense[1].points.clone();
        files.extend(figure(&out.join(stem), title, &p)?);
    }
    Ok(files)
}
