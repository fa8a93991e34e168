//! `backdrive export`: a recording as the per-cycle trace CSV of `run --trace`, always with
//! the observer columns `d_hat,omega_l_ref` (`NaN` where the controller has none), as
//! `run --out` writes it: the columns do not depend on the data. A multi-axis recording gives
//! the multi-axis trace (axis j's columns suffixed `_j`, axis 0's unsuffixed). `--signals
//! <csv>` also writes a controller graph's named signals, one column per signal (and joint).
//! The trace never depends on the graph: a chained controller's is that of its single one.

use crate::recording::{Recording, trace_rows};
use anyhow::{Context, bail};
use std::path::Path;

/// Runs `backdrive export`; with `signals`, also writes a controller graph's recorded signals
/// there ([`crate::recording::signals::write_csv`]). Returns 3 if the file was truncated (the
/// complete part is exported), else 0.
pub fn export(path: &Path, csv: &Path, signals: Option<&Path>) -> anyhow::Result<i32> {
    let r = Recording::read(path)?;
    if let (Some(e), true) = (&r.error, r.truth.is_empty()) {
        bail!(
            "{} is truncated or damaged before its first complete chunk, nothing to export ({e})",
            path.display()
        );
    }
    let (joints, rows) = trace_rows(&r)?;
    backdrive_plant_sim::write_trace_axes(csv, &rows, joints, true)
        .with_context(|| format!("cannot write {}", csv.display()))?;
    eprintln!("wrote {} rows to {}", rows.len() / joints, csv.display());
    if let Some(out) = signals {
        let period_s = r.experiment()?.period_s();
        crate::recording::signals::write_csv(out, &r.signal_layout, &r.signals, joints, period_s)
            .with_context(|| format!("signals of {}", path.display()))?;
        eprintln!("wrote {} rows to {}", r.signals.len(), out.display());
    }
    if let Some(e) = &r.error {
        eprintln!(
            "warning: {} is truncated; exported what was complete ({e})",
            path.display()
        );
        return Ok(crate::exit::RECORDING_INCOMPLETE);
    }
    Ok(0)
}
