//! Figure 5, `scenario`: end-to-end wall time of the paper's 0.5 s scenario at 10 kHz (5 000
//! lockstep cycles, two processes), process start included, and its real-time factor. The
//! scenario is embedded, so `backdrive bench` works from any working directory.

use super::Ctx;
use super::dist::{Dist, Goal, ratio};
use crate::launch::Driver;
use backdrive_core::config::Experiment;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The paper's scenario (`configs/paper/proposed.ron`), as built into the binary.
pub const PROPOSED: &str = include_str!("../../../../configs/paper/proposed.ron");

/// The wall-time figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Runs measured.
    pub runs: usize,
    /// Simulated time of one run [s].
    pub simulated_s: f64,
    /// Cycles per run.
    pub cycles: u64,
    /// Whole run including process start, as `backdrive run` takes it [ms].
    pub wall_ms: Dist,
    /// The scheduler's loop alone, first sample to last [ms].
    pub loop_wall_ms: Dist,
    /// Simulated time over the median wall time: how many times faster than real time.
    pub ratio_real_time: f64,
    /// Median wall time over the loop's median wall time: what process start adds.
    pub ratio_wall_to_loop: f64,
    /// Median wall time ≤ 30 ms.
    pub goal: Goal,
}

/// The scenario to measure: `path`, or the embedded one; with its label and the folder its
/// relative plug-in paths are resolved from.
pub fn load(path: Option<&Path>) -> anyhow::Result<(Experiment, String, Option<PathBuf>)> {
    if let Some(p) = path {
        let exp = backdrive_plant_sim::load_experiment(p)?;
        return Ok((
            exp,
            p.display().to_string(),
            p.parent().map(Path::to_path_buf),
        ));
    }
    let label = "configs/paper/proposed.ron (embedded)";
    let exp = backdrive_plant_sim::load_experiment_str(PROPOSED, label)?;
    Ok((exp, label.into(), None))
}

/// Runs the scenario as configured, a few times.
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let runs = ctx.pick(3, 10);
    let (mut wall, mut lp) = (Vec::new(), Vec::new());
    for _ in 0..runs {
        let r = ctx.launch(&ctx.base, Driver::PlantSim)?;
        wall.push(r.wall_s * 1e3);
        lp.push(r.scheduler.wall_s * 1e3);
    }
    let wall_ms = Dist::from_values(&mut wall);
    let loop_wall_ms = Dist::from_values(&mut lp);
    let simulated_s = ctx.base.duration_s;
    Ok(Figure {
        runs,
        simulated_s,
        cycles: ctx.base.cycles(),
        ratio_real_time: ratio(simulated_s * 1e3, wall_ms.p50),
        ratio_wall_to_loop: ratio(wall_ms.p50, loop_wall_ms.p50),
        goal: Goal::at_most("wall_ms.p50", wall_ms.p50, 30.0),
        wall_ms,
        loop_wall_ms,
    })
}
