//! Reading traces back and computing the comparison metrics of Section IV.
//!
//! ```
//! use backdrive_tools::analysis::{Trace, Metrics};
//! let csv = "t,dtheta,omega_l,omega_model,shaft_torque,d_l,d_hat\n0,0,0,0,0,0,NaN\n0.1,0.007,1,1.1,0.1,0.02,NaN\n";
//! let tr = Trace::parse(csv, "inline").unwrap();
//! let m = Metrics::of(&tr, 0.006);
//! assert_eq!(m.impacts, 1);
//! assert!(!m.within_backlash);
//! ```

use anyhow::{Context, anyhow, bail};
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

/// Per-method metrics of the paper's comparison.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// max |Δθ| [rad].
    pub max_abs_dtheta: f64,
    /// max |Δθ| < ε.
    pub within_backlash: bool,
    /// Time with |Δθ| > ε [s].
    pub time_in_contact_s: f64,
    /// Entries into contact.
    pub impacts: u32,
    /// RMS of ω_L − ω_model [rad/s].
    pub omega_l_rms_error: f64,
    /// max |ω_L − ω_model| [rad/s].
    pub omega_l_max_error: f64,
    /// max |T_s| [Nm].
    pub peak_shaft_torque: f64,
    /// RMS of d̂_L − d_L where the method has an estimate [Nm].
    pub d_hat_rms_error: Option<f64>,
}

impl Metrics {
    /// Computes the metrics of `t` for backlash half-width `eps`.
    pub fn of(t: &Trace, eps: f64) -> Self {
        let z: Vec<f64> = Vec::new();
        let get = |n: &str| t.col(n).unwrap_or(&z);
        let (time, dth, wl, wm) = (get("t"), get("dtheta"), get("omega_l"), get("omega_model"));
        let (ts, dl, dh) = (get("shaft_torque"), get("d_l"), get("d_hat"));
        let dt = if time.len() > 1 {
            time[1] - time[0]
        } else {
            0.0
        };
        let mut m = Metrics {
            max_abs_dtheta: 0.0,
            within_backlash: true,
            time_in_contact_s: 0.0,
            impacts: 0,
            omega_l_rms_error: 0.0,
            omega_l_max_error: 0.0,
            peak_shaft_torque: 0.0,
            d_hat_rms_error: None,
        };
        let mut in_contact = false;
        for &d in dth {
            m.max_abs_dtheta = m.max_abs_dtheta.max(d.abs());
            let c = d.abs() > eps;
            if c {
                m.time_in_contact_s += dt;
                if !in_contact {
                    m.impacts += 1;
                }
            }
            in_contact = c;
        }
        m.within_backlash = m.max_abs_dtheta < eps;
        let mut sq = 0.0;
        for (a, b) in wl.iter().zip(wm) {
            let e = a - b;
            sq += e * e;
            m.omega_l_max_error = m.omega_l_max_error.max(e.abs());
        }
        if !wl.is_empty() {
            m.omega_l_rms_error = (sq / wl.len() as f64).sqrt();
        }
        m.peak_shaft_torque = ts.iter().fold(0.0, |a, &b| a.max(b.abs()));
        let pairs: Vec<f64> = dh
            .iter()
            .zip(dl)
            .filter(|(h, _)| h.is_finite())
            .map(|(h, d)| (h - d) * (h - d))
            .collect();
        if !pairs.is_empty() {
            m.d_hat_rms_error = Some((pairs.iter().sum::<f64>() / pairs.len() as f64).sqrt());
        }
        m
    }
}
