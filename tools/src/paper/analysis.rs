//! Reading traces back for the comparison metrics of Section IV, computed by the simulator's
//! one [`Metrics`] implementation (the same numbers `backdrive run` reports).
//!
//! ```
//! use backdrive_tools::analysis::{Trace, Metrics};
//! let csv = "t,dtheta,omega_l,omega_model,shaft_torque,d_l,d_hat\n0,0,0,0,0,0,NaN\n0.1,0.007,1,1.1,0.1,0.02,NaN\n";
//! let tr = Trace::parse(csv, "inline").unwrap();
//! let m = Metrics::of(tr.points(), 0.006);
//! assert_eq!(m.impacts, 1);
//! assert!(!m.within_backlash);
//! ```

use anyhow::{Context, anyhow, bail};
pub use backdrive_plant_sim::metrics::{Metrics, Point};
use std::path::Path;

/// A trace CSV as named columns.
#[derive(Debug, Clone)]
pub struct Trace {
    names: Vec<String>,
    cols: Vec<Vec<f64>>,
}

impl Trace {
    /// Reads a trace file.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read trace {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses trace text; `name` appears in errors.
    pub fn parse(text: &str, name: &str) -> anyhow::Result<Self> {
        let mut lines = text.lines();
        let header = lines.next().ok_or_else(|| anyhow!("{name}: empty trace"))?;
        let names: Vec<String> = header.split(',').map(str::to_string).collect();
        let mut cols = vec![Vec::new(); names.len()];
        for (i, l) in lines.enumerate() {
            let fields: Vec<&str> = l.split(',').collect();
            if fields.len() != names.len() {
                bail!(
                    "{name}:{}: {} fields, header has {}",
                    i + 2,
                    fields.len(),
                    names.len()
                );
            }
            for (c, f) in fields.iter().enumerate() {
                cols[c]
                    .push(f.parse::<f64>().with_context(|| {
                        format!("{name}:{}: column {}: `{f}`", i + 2, names[c])
                    })?);
            }
        }
        Ok(Self { names, cols })
    }

    /// A column by name.
    pub fn col(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.cols[i].as_slice())
    }

    /// A column that must exist.
    pub fn need(&self, name: &str) -> anyhow::Result<&[f64]> {
        self.col(name)
            .ok_or_else(|| anyhow!("trace has no column `{name}`"))
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.cols.first().map_or(0, Vec::len)
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Trace {
    /// The axis a column belongs to in a multi-axis trace (`theta_m_2` → 2; `t` and axis 0's
    /// unsuffixed columns → 0), and its name without the suffix.
    fn axis_of(name: &str) -> (usize, &str) {
        name.rsplit_once('_')
            .and_then(|(base, j)| Some((j.parse().ok()?, base)))
            .unwrap_or((0, name))
    }

    /// Number of axes: 1 plus the largest column suffix (see `plant-sim`'s `trace_header`).
    pub fn axis_count(&self) -> usize {
        1 + self
            .names
            .iter()
            .map(|n| Self::axis_of(n).0)
            .max()
            .unwrap_or(0)
    }

    /// Axis `j`'s columns as a one-axis trace (`t` and its columns, unsuffixed).
    pub fn axis(&self, j: usize) -> Trace {
        let (names, cols) = self
            .names
            .iter()
            .zip(&self.cols)
            .filter_map(|(n, c)| {
                let (axis, base) = Self::axis_of(n);
                (n == "t" || axis == j).then(|| (base.to_string(), c.clone()))
            })
            .unzip();
        Trace { names, cols }
    }

    /// The rows as the metrics read them (NaN for a column the trace lacks).
    pub fn points(&self) -> impl Iterator<Item = Point> + '_ {
        let col = |n: &str| self.col(n);
        let (t, dtheta, omega_l) = (col("t"), col("dtheta"), col("omega_l"));
        let (omega_model, shaft_torque) = (col("omega_model"), col("shaft_torque"));
        let (d_l, d_hat) = (col("d_l"), col("d_hat"));
        let at =
            |c: Option<&[f64]>, i: usize| c.and_then(|c| c.get(i).copied()).unwrap_or(f64::NAN);
        (0..self.len()).map(move |i| Point {
            t: at(t, i),
            dtheta: at(dtheta, i),
            omega_l: at(omega_l, i),
            omega_model: at(omega_model, i),
            shaft_torque: at(shaft_torque, i),
            d_l: at(d_l, i),
            d_hat: at(d_hat, i),
        })
    }
}
