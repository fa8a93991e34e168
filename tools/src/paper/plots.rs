//! Figures with plotters: stacked panels of time series, written as SVG, and as PNG rendered
//! from that very SVG with resvg, so the two cannot differ (plotters' own bitmap backend drew
//! wide lines past the plot area and broke thin ones into dots).
//!
//! Text is laid out with the bundled DejaVu Sans (`assets/`, Bitstream Vera licence) through
//! plotters' pure-Rust `ab_glyph` renderer and rendered with the same font by resvg, so
//! plotting needs no system font libraries.

use anyhow::{Context, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the bundled font once.
pub fn init_fonts() -> anyhow::Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("bundled font DejaVuSans.ttf could not be loaded"))
    }
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Colour.
    pub color: RGBColor,
    /// Dashed (references, limits) or solid.
    pub dashed: bool,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

/// One panel: a title, a y-axis label with units, its series.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Panel caption, e.g. "(a) ω_L responses".
    pub title: String,
    /// y-axis label with unit.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
}

/// Colours of methods, in order (Tableau 10, readable on white).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn bounds(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &panel.series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if x0 > x1 {
        return ((0.0, 1.0), (-1.0, 1.0));
    }
    ((x0, nice_end(x0, x1)), y_range(y0, y1))
}

/// The x axis ends on the first round value at or after the last sample (a trace of 0.5 s
/// sampled at 10 kHz ends at 0.4999 s; its axis ends at 0.5).
fn nice_end(x0: f64, x1: f64) -> f64 {
    let span = (x1 - x0).max(1e-12);
    let step = 10f64.powf(span.log10().floor()) / 20.0;
    let end = (x1 / step - 1e-9).ceil() * step;
    end.max(x1).max(x0 + 1e-12)
}

/// A y range with a 6 % margin; a constant signal gets a symmetric range around its value
/// (±1 around zero) instead of a 1e-12-wide one whose ticks all read "0.0".
fn y_range(y0: f64, y1: f64) -> (f64, f64) {
    let scale = y0.abs().max(y1.abs());
    if y1 - y0 <= 1e-9 * scale.max(1e-300) || scale == 0.0 {
        let half = if scale == 0.0 { 1.0 } else { 0.1 * scale };
        let c = 0.5 * (y0 + y1);
        return (c - half, c + half);
    }
    let pad = (y1 - y0) * 0.06;
    (y0 - pad, y1 + pad)
}

/// The power of ten `k` a panel spanning [y0, y1] is drawn in, and 10^k: 0 and 1 unless the
/// span is below 1e-3 (then the largest magnitude's decade).
fn panel_unit(y0: f64, y1: f64) -> (i32, f64) {
    let scale = y0.abs().max(y1.abs());
    if y1 - y0 >= 1e-3 || scale == 0.0 || !scale.is_finite() {
        return (0, 1.0);
    }
    let k = scale.log10().floor() as i32;
    (k, 10f64.powi(k))
}

/// Draws the legend of `series` in the panel's right margin (outside the plot, so it never
/// covers data): a swatch per series, dashed for a dashed series, and its name.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    series: &[Series],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    const ROW: i32 = 20;
    let (w, _) = area.dim_in_pixel();
    let x = w as i32 - LEGEND_W as i32 + 8;
    let y0 = 44;
    let h = ROW * series.len() as i32 + 8;
    area.draw(&Rectangle::new(
        [(x - 6, y0 - 6), (w as i32 - 12, y0 + h - 6)],
        RGBColor(160, 160, 160).stroke_width(1),
    ))?;
    for (i, s) in series.iter().enumerate() {
        let y = y0 + ROW * i as i32 + 6;
        let style = s.color.stroke_width(3);
        let segs: &[(i32, i32)] = if s.dashed {
            &[(0, 8), (13, 21)]
        } else {
            &[(0, 24)]
        };
        for &(a, b) in segs {
            area.draw(&PathElement::new(vec![(x + a, y), (x + b, y)], style))?;
        }
        let font = ("sans-serif", 14).into_font().color(&BLACK);
        area.draw(&Text::new(
            s.name.clone(),
            (x + 32, y),
            font.pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
}

/// Room right of each plot for its legend, so the legend never covers data [px].
const LEGEND_W: u32 = 230;

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plotting failed: {e:?}");
    let root = canvas(root, title, 24)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, p) in areas.iter().zip(panels) {
        let ((x0, x1), (y0, y1)) = bounds(p);
        // A rounding-level panel (the proposed controller's ω_L error is ~1e-18 rad/s) is
        // drawn in units of 10^k: plotters' ticks need a span well above f64's epsilon.
        let (k, unit) = panel_unit(y0, y1);
        let y_label = match k {
            0 => p.y_label.clone(),
            _ => format!("{} ×1e{k}", p.y_label),
        };
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(12)
            .margin_right(LEGEND_W)
            .x_label_area_size(42)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0 / unit..y1 / unit)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(&y_label)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        for s in &p.series {
            let style = s.color.stroke_width(2);
            let pts = s
                .points
                .iter()
                .map(|&(x, y)| (x, y / unit))
                .filter(|(x, y)| x.is_finite() && y.is_finite());
            if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, style))
                    .map_err(e)?;
            } else {
                chart.draw_series(LineSeries::new(pts, style)).map_err(e)?;
            }
        }
        legend(area, &p.series).map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png`, the PNG rendered from the SVG.
pub fn figure(stem: &Path, title: &str, x_label: &str, panels: &[Panel]) -> anyhow::Result<()> {
    let size = (1100 + LEGEND_W, 360 * panels.len() as u32 + 40);
    write_svg_png(stem, size, |area| draw(area, title, x_label, panels))
}

/// A figure's white canvas under its title (in `title_px`-pixel type); what remains below the
/// title is returned for the panels.
pub fn canvas<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    title_px: u32,
) -> anyhow::Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plotting failed: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    root.titled(title, ("sans-serif", title_px)).map_err(e)
}

/// Draws the legend of `chart` at `pos` in the figures' style (for charts other than the
/// stacked time-series panels, which put theirs beside the plot).
pub fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font(("sans-serif", 14))
        .position(pos)
        .draw()
}

/// Draws a figure of `size` px with `draw` once, as SVG, and writes `<stem>.svg` and
/// `<stem>.png` (the PNG rendered from that SVG, so the two cannot differ).
pub fn write_svg_png(
    stem: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<SVGBackend<'_>, Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    init_fonts()?;
    let mut svg = String::new();
    draw(SVGBackend::with_string(&mut svg, size).into_drawing_area())?;
    let svg_path = stem.with_extension("svg");
    std::fs::write(&svg_path, &svg)
        .with_context(|| format!("cannot write {}", svg_path.display()))?;
    let png_path = stem.with_extension("png");
    let png = render_png(&svg).with_context(|| format!("rendering {}", png_path.display()))?;
    std::fs::write(&png_path, png).with_context(|| format!("cannot write {}", png_path.display()))
}

/// Renders an SVG (ours) to PNG bytes with the bundled font as "sans-serif".
pub fn render_png(svg: &str) -> anyhow::Result<Vec<u8>> {
    use resvg::{tiny_skia, usvg};
    static FONTS: std::sync::OnceLock<std::sync::Arc<usvg::fontdb::Database>> =
        std::sync::OnceLock::new();
    let fontdb = FONTS.get_or_init(|| {
        let mut db = usvg::fontdb::Database::new();
        db.load_font_data(FONT.to_vec());
        db.set_sans_serif_family("DejaVu Sans");
        std::sync::Arc::new(db)
    });
    let opt = usvg::Options {
        font_family: "DejaVu Sans".into(),
        fontdb: fontdb.clone(),
        ..Default::default()
    };
    let tree = usvg::Tree::from_str(svg, &opt).map_err(|e| anyhow!("invalid SVG: {e}"))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| anyhow!("empty figure ({}×{})", size.width(), size.height()))?;
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap
        .encode_png()
        .map_err(|e| anyhow!("PNG encoding failed: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_ends_on_a_round_value_at_or_after_the_last_sample() {
        assert!((nice_end(0.0, 0.4999) - 0.5).abs() < 1e-12);
        assert!((nice_end(0.0, 0.5) - 0.5).abs() < 1e-12);
        assert!(nice_end(0.0, 0.5001) >= 0.5001);
        assert!((nice_end(0.0, 9.99) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_constant_panel_gets_a_readable_range() {
        assert_eq!(panel_unit(-1.0, 3.0), (0, 1.0));
        let (k, unit) = panel_unit(-1.1e-19, 1.9e-18);
        assert_eq!(k, -18);
        assert!((unit - 1e-18).abs() < 1e-30);
        assert_eq!(y_range(0.0, 0.0), (-1.0, 1.0));
        let (a, b) = y_range(2.0, 2.0);
        assert!((a - 1.8).abs() < 1e-12 && (b - 2.2).abs() < 1e-12);
        let (a, b) = y_range(-1.0, 3.0);
        assert!(a < -1.0 && b > 3.0 && (b - a - 4.48).abs() < 1e-9);
    }

    #[test]
    fn png_is_the_rendered_svg() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("f");
        let p = Panel {
            title: "t".into(),
            y_label: "y".into(),
            series: vec![Series {
                name: "s".into(),
                color: PALETTE[0],
                dashed: true,
                points: (0..100).map(|i| (i as f64, (i as f64).sin())).collect(),
            }],
        };
        figure(&stem, "T", "x", &[p]).unwrap();
        let png = std::fs::read(stem.with_extension("png")).unwrap();
        let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
        assert_eq!(png, render_png(&svg).unwrap());
        assert_eq!(&png[1..4], b"PNG");
        // Text was rendered (the title, labels): more than white and the one line colour.
        let img = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
        let colours: std::collections::HashSet<_> = img
            .pixels()
            .iter()
            .map(|p| (p.red(), p.green(), p.blue()))
            .collect();
        assert!(colours.len() > 20, "{} colours", colours.len());
    }
}
