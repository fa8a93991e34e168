//! `backdrive bench`: each claim of the project measured against a baseline taken in the same
//! invocation, printed as a table and written to `bench.json` and `bench.md`.
//!
//! One file per figure: [`transport`] (loop vs raw iceoryx2, per wait strategy, baseline in
//! [`raw`]), [`realtime`] (lateness and misses against a bare timer loop, idle and under the
//! [`hog`], with and without the RT options), [`plugin`] (a step through the ABI vs the same
//! controller linked statically), [`plant`] (integration cost per period), [`scenario`] (the
//! paper's scenario end to end), [`swap`] (swaps and `set`s on a running real-time loop) and
//! [`machine`]. [`dist`] is the distribution/ratio shape they share, [`report`] writes the
//! files. Numbers are printed, never asserted: a benchmark is not a test.

pub mod dist;
pub mod graph;
pub mod hog;
pub mod machine;
pub mod plant;
pub mod plugin;
pub mod raw;
pub mod realtime;
pub mod report;
pub mod scenario;
pub mod swap;
pub mod transport;

pub use hog::hog;
pub use raw::{Qos, pong};

use crate::launch::{Driver, LaunchOptions, RunResult, launch, stop_flag};
use backdrive_core::config::{Experiment, Override};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// Default output folder of `backdrive bench` (relative to the working directory).
pub const DEFAULT_OUT: &str = "bench-out";

/// The driver of the middleware-only figures: the pass-through driver (each command echoed
/// into the next sample, no physics), so the loop's cost is the middleware's alone.
pub fn loop_driver() -> (Driver, &'static str) {
    (Driver::PassThrough, "passthrough")
}

/// What every figure's measurement gets: the scenario, the plug-in directories, the size of
/// the run and the stop flag (Ctrl-C).
pub struct Ctx {
    /// The paper's scenario (`configs/paper/proposed.ron`, embedded, or `--scenario`).
    pub base: Experiment,
    /// Where the scheduler finds plug-ins.
    pub plugin_dirs: Vec<PathBuf>,
    /// `--quick`: short runs (the whole bench within a minute).
    pub quick: bool,
    /// Set by SIGINT/SIGTERM.
    pub stop: std::sync::Arc<AtomicBool>,
    runs: std::sync::atomic::AtomicU32,
}

impl Ctx {
    /// `quick` or `full` depending on the mode.
    pub fn pick<T>(&self, quick: T, full: T) -> T {
        if self.quick { quick } else { full }
    }

    /// The base scenario with `overrides` (`field.path=value`) applied.
    pub fn experiment(&self, overrides: &[String]) -> anyhow::Result<Experiment> {
        let o: Vec<Override> = overrides
            .iter()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()?;
        Ok(backdrive_plant_sim::with_overrides(&self.base, &o)?)
    }

    /// Runs `exp` to completion with `driver` as a fresh instance.
    pub fn launch(&self, exp: &Experiment, driver: Driver) -> anyhow::Result<RunResult> {
        self.launch_as(exp, driver, &self.instance(), &self.stop)
    }

    /// A fresh instance name for one run.
    pub fn instance(&self) -> String {
        let n = self.runs.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        format!("bench{}-{n}", std::process::id())
    }

    /// Runs `exp` with `driver` as `instance`; `stop` ends it early.
    pub fn launch_as(
        &self,
        exp: &Experiment,
        driver: Driver,
        instance: &str,
        stop: &AtomicBool,
    ) -> anyhow::Result<RunResult> {
        let opts = LaunchOptions {
            plugin_dirs: self.plugin_dirs.clone(),
            driver,
            ..Default::default()
        };
        launch(exp, instance, &opts, stop)
    }
}

/// Everything one invocation measured.
#[derive(Debug, Serialize)]
pub struct Bench {
    /// `backdrive` version.
    pub version: &'static str,
    /// `--quick` was given.
    pub quick: bool,
    /// The scenario measured (a file, or the embedded paper scenario).
    pub scenario_config: String,
    /// The driver of the middleware-only figures.
    pub loop_driver: &'static str,
    /// Figure 1.
    pub loop_vs_transport: transport::Figure,
    /// Figure 2.
    pub realtime: realtime::Figure,
    /// Figure 3.
    pub plugin_overhead_ns: plugin::Figure,
    /// Figure 4.
    pub plant_ns_per_period: plant::Figure,
    /// Figure 5.
    pub scenario: scenario::Figure,
    /// Figure 6.
    pub swap: swap::Figure,
    /// Figure 7.
    pub machine: machine::Machine,
    /// Figure 8.
    pub graph: graph::Figure,
    /// Wall time of the whole bench [s].
    pub bench_wall_s: f64,
}

/// Runs every figure, prints the table and writes `bench.json` and `bench.md` into `out`.
pub fn run(quick: bool, out: &Path, scenario: Option<&Path>) -> anyhow::Result<()> {
    let t = std::time::Instant::now();
    let (base, label, config_dir) = scenario::load(scenario)?;
    let ctx = Ctx {
        plugin_dirs: backdrive_core::config::plugin_search_dirs(&base, config_dir.as_deref()),
        base,
        quick,
        stop: stop_flag(),
        runs: std::sync::atomic::AtomicU32::new(0),
    };
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create output folder {}: {e}", out.display()))?;
    let step = |name: &str| eprintln!("backdrive bench: {name}…");
    let mut machine = machine::probe();
    step("plugin_overhead_ns");
    let plugin_overhead_ns = plugin::measure(&ctx)?;
    step("graph");
    let graph_fig = graph::measure(&ctx)?;
    step("plant_ns_per_period");
    let plant_ns_per_period = plant::measure(&ctx)?;
    step("loop_vs_transport");
    let loop_vs_transport = transport::measure(&ctx)?;
    step("scenario");
    let scenario_fig = scenario::measure(&ctx)?;
    step("realtime (idle, then under a CPU hog)");
    let realtime = realtime::measure(&ctx)?;
    step("swap");
    let swap = swap::measure(&ctx, &realtime.rt_on, &realtime.rt_off)?;
    machine.rt_used = match &realtime.rt_options_error {
        None => realtime.rt_used.clone(),
        Some(e) => serde_json::json!({ "not_asked_for": e }),
    };
    let bench = Bench {
        version: env!("CARGO_PKG_VERSION"),
        quick,
        scenario_config: label,
        loop_driver: loop_driver().1,
        loop_vs_transport,
        realtime,
        plugin_overhead_ns,
        plant_ns_per_period,
        scenario: scenario_fig,
        swap,
        machine,
        graph: graph_fig,
        bench_wall_s: t.elapsed().as_secs_f64(),
    };
    let md = report::markdown(&bench);
    print!("{md}");
    report::write(&bench, &md, out)?;
    println!(
        "wrote {} and {}",
        out.join("bench.json").display(),
        out.join("bench.md").display()
    );
    Ok(())
}
