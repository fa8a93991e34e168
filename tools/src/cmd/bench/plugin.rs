//! Figure 3, `plugin_overhead_ns`: each shipped controller stepped through the plug-in ABI
//! against the same controller linked statically, measured in interleaved batches by the
//! sibling binary `backdrive-bench-static` (the only executable that links the controller
//! crates; see its crate doc). Goal: ≤ 5 ns per step.

use super::Ctx;
use super::dist::{Dist, Goal, ratio};
use crate::launch::exe_dir;
use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use std::process::{Command, Stdio};

/// One controller's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Plug-in name.
    pub plugin: String,
    /// Through the ABI [ns per step], over batches.
    pub abi_ns: Dist,
    /// Linked statically [ns per step], over batches.
    pub static_ns: Dist,
    /// Median ABI step minus median static step [ns].
    pub overhead_ns: f64,
    /// Median ABI step over median static step.
    pub ratio_p50: f64,
    /// `overhead_ns <= 5`.
    pub goal: Goal,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Steps per batch (one value of a distribution is a batch's mean).
    pub batch: usize,
    /// One row per shipped controller.
    pub rows: Vec<Row>,
}

/// What `backdrive-bench-static` prints.
#[derive(Deserialize)]
struct Raw {
    batch: usize,
    rows: Vec<RawRow>,
}

#[derive(Deserialize)]
struct RawRow {
    plugin: String,
    abi_ns: Vec<f64>,
    static_ns: Vec<f64>,
}

/// Runs `backdrive-bench-static` and summarises its batches.
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let exe = exe_dir()?.join("backdrive-bench-static");
    let mut c = Command::new(&exe);
    c.arg("--batches").arg(ctx.pick(400, 4000).to_string());
    for d in &ctx.plugin_dirs {
        c.arg("--plugin-dir").arg(d);
    }
    let out = c
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("cannot run {} (build the workspace)", exe.display()))?;
    if !out.status.success() {
        bail!("{} failed: {}", exe.display(), out.status);
    }
    let raw: Raw = serde_json::from_slice(&out.stdout)
        .with_context(|| format!("{} printed no valid JSON", exe.display()))?;
    let rows = raw
        .rows
        .into_iter()
        .map(|mut r| {
            let abi_ns = Dist::from_values(&mut r.abi_ns);
            let static_ns = Dist::from_values(&mut r.static_ns);
            let overhead_ns = abi_ns.p50 - static_ns.p50;
            Row {
                plugin: r.plugin,
                ratio_p50: ratio(abi_ns.p50, static_ns.p50),
                goal: Goal::at_most("overhead_ns", overhead_ns, 5.0),
                overhead_ns,
                abi_ns,
                static_ns,
            }
        })
        .collect();
    Ok(Figure {
        batch: raw.batch,
        rows,
    })
}
