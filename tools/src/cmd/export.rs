//! `backdrive export`: a recording as the per-cycle trace CSV of `run --trace`.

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
    let rows = trace_rows(&r)?;
    let extended = rows
        .iter()
        .any(|x| x.d_hat.is_finite() || x.omega_l_ref.is_finite());
    backdrive_plant_sim::write_trace(csv, &rows, extended)
        .with_context(|| format!("cannot write {}", csv.display()))?;
    eprintln!("wrote {} rows to {}", rows.len(), csv.display());
    if let Some(e) = &r.error {
        eprintln!(
            "warning: {} is truncated; exported what was complete ({e})",
            path.display()
        );
        return Ok(3);
    }
    Ok(0)
}
