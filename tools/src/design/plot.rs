//! Root-locus figures (PNG and SVG): one panel per side of the backlash, every pole of every
//! gain as a dot coloured from light (small K') to dark (large K'), the designed gain's poles
//! as crosses and the stability limit's as rings.

use super::locus::LocusPoint;
use crate::paper::plots::{canvas, write_svg_png};
use anyhow::anyhow;
use nalgebra::Complex;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One panel of a root-locus figure.
pub struct LocusPanel {
    /// Caption.
    pub title: String,
    /// The locus.
    pub points: Vec<LocusPoint>,
    /// Poles at the designed gain.
    pub designed: Vec<Complex<f64>>,
    /// Poles at the stability limit, if any.
    pub limit: Option<Vec<Complex<f64>>>,
    /// Poles farther than this from the origin are left out of the picture [rad/s].
    pub radius: f64,
}

/// The box around every pole within the panel's radius, with the imaginary axis in it.
fn window(p: &LocusPanel) -> ((f64, f64), (f64, f64)) {
    let all = p.points.iter().flat_map(|l| l.poles.iter());
    let near = all.filter(|s| s.norm() <= p.radius && s.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for s in near {
        x0 = x0.min(s.re);
        x1 = x1.max(s.re);
        y0 = y0.min(s.im);
        y1 = y1.max(s.im);
    }
    let (px, py) = ((x1 - x0).max(1.0) * 0.08, (y1 - y0).max(1.0) * 0.08);
    ((x0 - px, x1 + px), (y0 - py, y1 + py))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    panels: &[LocusPanel],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plotting failed: {e:?}");
    let root = canvas(root, title, 22)?;
    let areas = root.split_evenly((1, panels.len()));
    for (area, p) in areas.iter().zip(panels) {
        let ((x0, x1), (y0, y1)) = window(p);
        let inside = |s: &Complex<f64>| s.re >= x0 && s.re <= x1 && s.im >= y0 && s.im <= y1;
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("Re s [rad/s]")
            .y_desc("Im s [rad/s]")
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, y0), (0.0, y1)],
                BLACK.stroke_width(1),
            ))
            .map_err(e)?;
        let n = p.points.len().max(2) as f64;
        for (i, lp) in p.points.iter().enumerate() {
            let f = i as f64 / (n - 1.0);
            let c = RGBColor(
                (200.0 - 170.0 * f) as u8,
                (215.0 - 120.0 * f) as u8,
                (240.0 - 60.0 * f) as u8,
            );
            let dots = lp.poles.iter().filter(|s| inside(s));
            chart
                .draw_series(dots.map(|s| Circle::new((s.re, s.im), 2, c.filled())))
                .map_err(e)?;
        }
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(
                p.designed
                    .iter()
                    .filter(|s| inside(s))
                    .map(|s| Cross::new((s.re, s.im), 7, red.stroke_width(3))),
            )
            .map_err(e)?
            .label("designed K'")
            .legend(move |(x, y)| Cross::new((x + 10, y), 6, red.stroke_width(3)));
        if let Some(lim) = &p.limit {
            let green = RGBColor(44, 160, 44);
            chart
                .draw_series(
                    lim.iter()
                        .filter(|s| inside(s))
                        .map(|s| Circle::new((s.re, s.im), 7, green.stroke_width(2))),
                )
                .map_err(e)?
                .label("stability limit")
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, green.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png`, the PNG rendered from the SVG (as the paper's
/// figures are).
pub fn locus_figure(stem: &Path, title: &str, panels: &[LocusPanel]) -> anyhow::Result<()> {
    let size = (620 * panels.len() as u32, 640);
    write_svg_png(stem, size, |area| draw(area, title, panels))
}
