//! `backdrive export`: a recording as the per-cycle trace CSV of `run --trace`, always with
//! the observer columns `d_hat,omega_l_ref` (`NaN` where the controller has none), as
//! `run --out` writes it: the columns do not depend on the data. A multi-axis recording gives
//! the multi-axis trace (axis j's columns suffixed `_j`, axis 0's unsuffixed).

use crate::recording::{Recording, trace_rows};
use anyhow::{Context, bail};
use std::path::Path;

/// Runs `backdrive export`; returns 3 if the file was truncated (the complete part is
/// exported), else 0.
pub fn export(path: &Path, csv: &Path) -> anyhow::Result<i32> {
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
    if let Some(e) = &r.error {
        eprintln!(
            "warning: {} is truncated; exported what was complete ({e})",
            path.display()
        );
        return Ok(crate::exit::RECORDING_INCOMPLETE);
    }
    Ok(0)
}
