//! The dashed reference lines of a figure (±ε, the model's ω, the load torque d_L): one pair
//! for the whole figure when every method shares it (a comparison of controllers on one
//! bench), else one per method in its colour — the axes of a multi-axis run each have their
//! own backlash, load torque and so model response.

use super::Method;
use super::analysis::Trace;
use super::plots::Series;
use plotters::style::RGBColor;

/// One reference per method: its times and values.
pub struct Reference<'a> {
    /// The method's short name in the legend: its name's last part (`axis2` of
    /// `three_axes/axis2`, `proposed` of `proposed`).
    pub label: &'a str,
    /// The method's colour.
    pub color: RGBColor,
    /// Times [s].
    pub t: &'a [f64],
    /// Values, one per time.
    pub y: Vec<f64>,
}

/// Relative difference (to the line's peak) below which two references are one line: the
/// simulator's model response and load torque differ between runs of one bench at the
/// rounding level (1e-13 of the peak seen), a different axis' by far more.
const SAME_LINE: f64 = 1e-9;

/// Whether two series are the same line (NaN equal to NaN: a trace column may be NaN).
fn same(a: &[f64], b: &[f64]) -> bool {
    let peak = a
        .iter()
        .chain(b)
        .filter(|x| x.is_finite())
        .fold(0.0, |m: f64, x| m.max(x.abs()));
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= SAME_LINE * peak || x == y || (x.is_nan() && y.is_nan()))
}

/// The dashed series `name` of `refs`: one in `shared` when all methods' are equal (named
/// `name`), else one per method in its colour (named `name (label)`).
pub fn dashed(name: &str, shared: RGBColor, refs: &[Reference]) -> Vec<Series> {
    let line = |name: String, color, r: &Reference| Series {
        name,
        color,
        dashed: true,
        points: r.t.iter().copied().zip(r.y.iter().copied()).collect(),
    };
    match refs.split_first() {
        None => Vec::new(),
        Some((first, rest))
            if rest
                .iter()
                .all(|r| same(&r.y, &first.y) && same(r.t, first.t)) =>
        {
            vec![line(name.to_string(), shared, first)]
        }
        Some(_) => refs
            .iter()
            .map(|r| line(format!("{name} ({})", r.label), r.color, r))
            .collect(),
    }
}

/// The legend's short name of method `m` (see [`Reference::label`]).
fn short(m: &Method) -> &str {
    m.name.rsplit('/').next().unwrap_or(&m.name)
}

/// Each method's column `col` as its reference.
pub fn columns<'a>(
    methods: &'a [Method],
    colors: impl Fn(usize) -> RGBColor,
    traces: &'a [Trace],
    col: &str,
) -> anyhow::Result<Vec<Reference<'a>>> {
    traces
        .iter()
        .zip(methods)
        .enumerate()
        .map(|(i, (tr, m))| {
            Ok(Reference {
                label: short(m),
                color: colors(i),
                t: tr.need("t")?,
                y: tr.need(col)?.to_vec(),
            })
        })
        .collect()
}

/// Each method's backlash half-width ε [mrad] times `sign`, constant over its trace.
pub fn eps<'a>(
    methods: &'a [Method],
    colors: impl Fn(usize) -> RGBColor,
    traces: &'a [Trace],
    sign: f64,
) -> anyhow::Result<Vec<Reference<'a>>> {
    methods
        .iter()
        .zip(traces)
        .enumerate()
        .map(|(i, (m, tr))| {
            let e = sign * backdrive_plant_sim::backlash_eps(&m.exp) * 1e3;
            let t = tr.need("t")?;
            Ok(Reference {
                label: short(m),
                color: colors(i),
                t,
                y: vec![e; t.len()],
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::axes::per_axis;

    const GREY: RGBColor = RGBColor(1, 2, 3);

    fn color(i: usize) -> RGBColor {
        RGBColor(i as u8, 0, 0)
    }

    /// A three-axis run (ε 6, 3, 10 mrad; the third with another load) split per axis.
    fn three_axes() -> (Vec<Method>, Vec<Trace>) {
        let text = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.002,
            axes: [(plant: (backlash_eps: 0.006)), (plant: (backlash_eps: 0.003)),
                   (plant: (backlash_eps: 0.010))],
            controller: (plugin: \"none\"))";
        let exp = backdrive_plant_sim::load_experiment_str(text, "three.ron").unwrap();
        let m = Method {
            name: "three".into(),
            config: "three.ron".into(),
            exp,
        };
        let csv = "t,dtheta,omega_model,dtheta_1,omega_model_1,dtheta_2,omega_model_2\n\
                   0,0,0.5,0,0.5,0,-0.25\n0.001,0,0.75,0,0.75,0,-0.5\n";
        let tr = Trace::parse(csv, "inline").unwrap();
        per_axis(&m, &tr).unwrap()
    }

    #[test]
    fn each_axis_gets_its_own_eps_lines() {
        let (methods, traces) = three_axes();
        let upper = dashed("+ε", GREY, &eps(&methods, color, &traces, 1.0).unwrap());
        let lower = dashed("−ε", GREY, &eps(&methods, color, &traces, -1.0).unwrap());
        assert_eq!(upper.len(), 3);
        for (j, e) in [6.0, 3.0, 10.0].into_iter().enumerate() {
            assert_eq!(upper[j].points, [(0.0, e), (0.001, e)], "axis {j}");
            assert_eq!(lower[j].points, [(0.0, -e), (0.001, -e)], "axis {j}");
            assert_eq!(upper[j].color, color(j));
            assert_eq!(upper[j].name, format!("+ε (axis{j})"));
            assert!(upper[j].dashed);
        }
    }

    #[test]
    fn a_shared_reference_is_drawn_once_and_distinct_ones_per_axis() {
        let (methods, traces) = three_axes();
        let model = dashed(
            "Model",
            GREY,
            &columns(&methods, color, &traces, "omega_model").unwrap(),
        );
        assert_eq!(model.len(), 3, "axis 2's load differs");
        assert_eq!(model[2].points, [(0.0, -0.25), (0.001, -0.5)]);
        assert_eq!(model[0].points, [(0.0, 0.5), (0.001, 0.75)]);
        // Axes 0 and 1 alone share their model response (not their ε).
        let two = &traces[..2];
        let shared = dashed(
            "Model",
            GREY,
            &columns(&methods, color, two, "omega_model").unwrap(),
        );
        assert_eq!(shared.len(), 1);
        assert_eq!((shared[0].name.as_str(), shared[0].color), ("Model", GREY));
        // Runs of one bench differ at the rounding level only: still one line.
        let mut close = traces[..2].to_vec();
        let csv = "t,omega_model\n0,0.5\n0.001,0.75000000000001\n";
        close[1] = Trace::parse(csv, "close").unwrap();
        let refs = columns(&methods, color, &close, "omega_model").unwrap();
        assert_eq!(dashed("Model", GREY, &refs).len(), 1);
        let e = dashed("+ε", GREY, &eps(&methods[..2], color, two, 1.0).unwrap());
        assert_eq!(e.len(), 2);
    }
}
