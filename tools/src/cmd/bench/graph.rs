//! Figure 8, `graph`: the cost of a controller graph per base cycle, in process through the
//! scheduler's own per-cycle graph logic ([`Graph`], as the criterion `cycle_logic` bench
//! does for the cycle logic). Graphs of 1, 3 and 10 tasks of the `damper` plug-in (each a
//! real step through the ABI) against that one controller stepped alone, in interleaved
//! batches; goal: each extra task ≤ 50 ns. Then the worst base-cycle time of a 10-task graph
//! with 9 tasks at a tenth of the rate, all due on one phase or spread over nine, split by
//! whether a slow task was due in that cycle.

use super::Ctx;
use super::dist::{Dist, Goal};
use backdrive_core::abi::CreateInfo;
use backdrive_core::clock::now_ns;
use backdrive_core::config::{TaskSlots, TorqueSource};
use backdrive_core::loader::ControllerInstance;
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_core::scheduler::{Graph, PluginCache, Step, Task};
use serde::Serialize;
use std::fmt::Write;
use std::hint::black_box;

/// One graph size.
#[derive(Debug, Clone, Serialize)]
pub struct SizeRow {
    /// Tasks in the graph.
    pub tasks: usize,
    /// The graph [ns per cycle], over batches.
    pub graph_ns: Dist,
    /// The single controller alone [ns per cycle], same batches.
    pub single_ns: Dist,
    /// (median graph − median single) / (tasks − 1) [ns]; for 1 task: the graph's own cost.
    pub per_extra_task_ns: f64,
    /// `per_extra_task_ns <= 50` (for 1 task: the wrapper ≤ 50 ns).
    pub goal: Goal,
}

/// Per-cycle times of the multi-rate graph [ns].
#[derive(Debug, Clone, Serialize)]
pub struct RateRow {
    /// How the slow tasks are placed.
    pub layout: &'static str,
    /// Cycles on which a slow task was due.
    pub slow_due_ns: Dist,
    /// Cycles on which none was.
    pub no_slow_ns: Dist,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// The plug-in every task runs.
    pub plugin: &'static str,
    /// Cycles per batch.
    pub batch: usize,
    /// Graphs of 1, 3 and 10 tasks.
    pub sizes: Vec<SizeRow>,
    /// 1 fast + 9 slow (`every: 10`) tasks.
    pub multirate: Vec<RateRow>,
}

const PLUGIN: &str = "damper";

fn task(
    cache: &mut PluginCache,
    every: u32,
    phase: u32,
) -> anyhow::Result<Task<ControllerInstance>> {
    let (plugin, _) = cache.load(PLUGIN)?;
    let info = CreateInfo {
        period_s: 1e-4 * every as f64,
        joint_count: 1,
        reserved: 0,
    };
    let mut c = plugin.create(&info, r#"{"b": 0.005}"#)?;
    c.set_every(every.into());
    c.start(&[], None)?;
    Ok(Task::new(c, TaskSlots::default(), every, phase))
}

fn graph(
    cache: &mut PluginCache,
    rates: &[(u32, u32)],
) -> anyhow::Result<Graph<ControllerInstance>> {
    let tasks = rates
        .iter()
        .map(|&(e, p)| task(cache, e, p))
        .collect::<Result<_, _>>()?;
    let order: Vec<usize> = (0..rates.len()).collect();
    Ok(Graph::new(tasks, &order, TorqueSource::Task(0)))
}

fn sample(k: u64) -> SensorSample {
    let mut s = SensorSample {
        cycle: k,
        joint_count: 1,
        ..Default::default()
    };
    s.joints[0].motor_angle = 1e-6 * (k % 1000) as f64;
    s
}

/// Mean ns per cycle of `batch` cycles of `step`, from cycle `k0`.
fn batch_ns(
    k0: u64,
    batch: usize,
    mut step: impl FnMut(&SensorSample, &mut ActuatorCommand),
) -> f64 {
    let mut out = ActuatorCommand::default();
    let t = now_ns();
    for k in k0..k0 + batch as u64 {
        step(black_box(&sample(k)), &mut out);
    }
    black_box(&out);
    (now_ns() - t) as f64 / batch as f64
}

/// Measures the figure (a few seconds, in this process).
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let mut cache = PluginCache::new(&ctx.plugin_dirs);
    let batch = 1000;
    let batches = ctx.pick(300, 3000);
    let mut single = task(&mut cache, 1, 0)?.ctrl;
    let mut sizes = Vec::new();
    for n in [1usize, 3, 10] {
        let mut g = graph(&mut cache, &vec![(1, 0); n])?;
        let (mut gv, mut sv) = (Vec::new(), Vec::new());
        for b in 0..batches {
            let k0 = (b * batch) as u64;
            sv.push(batch_ns(k0, batch, |s, o| {
                let _ = single.step(s, o);
            }));
            gv.push(batch_ns(k0, batch, |s, o| {
                let _ = g.step(s, o);
            }));
        }
        let (graph_ns, single_ns) = (Dist::from_values(&mut gv), Dist::from_values(&mut sv));
        let extra = (graph_ns.p50 - single_ns.p50) / (n.max(2) - 1) as f64;
        sizes.push(SizeRow {
            tasks: n,
            graph_ns,
            single_ns,
            per_extra_task_ns: extra,
            goal: Goal::at_most("per_extra_task_ns", extra, 50.0),
        });
    }
    let cycles = batch * batches;
    let one_phase: Vec<(u32, u32)> = std::iter::once((1, 0))
        .chain((0..9).map(|_| (10, 0)))
        .collect();
    let spread: Vec<(u32, u32)> = std::iter::once((1, 0))
        .chain((0..9).map(|p| (10, p + 1)))
        .collect();
    let mut multirate = Vec::new();
    for (layout, rates) in [
        ("9 slow tasks on phase 0", one_phase),
        ("9 slow tasks on phases 1..9", spread),
    ] {
        let mut g = graph(&mut cache, &rates)?;
        let (mut due, mut none) = (Vec::new(), Vec::new());
        let mut out = ActuatorCommand::default();
        for k in 0..cycles as u64 {
            let s = sample(k);
            let t = now_ns();
            let _ = g.step(black_box(&s), &mut out);
            let dt = (now_ns() - t) as f64;
            let slow = rates[1..].iter().any(|&(e, p)| k % e as u64 == p as u64);
            if slow { due.push(dt) } else { none.push(dt) }
        }
        multirate.push(RateRow {
            layout,
            slow_due_ns: Dist::from_values(&mut due),
            no_slow_ns: Dist::from_values(&mut none),
        });
    }
    Ok(Figure {
        plugin: PLUGIN,
        batch,
        sizes,
        multirate,
    })
}

/// The figure's section of `bench.md`.
pub fn markdown(s: &mut String, f: &Figure) {
    let _ = writeln!(
        s,
        "## 8. graph\n\nA controller graph of `{}` tasks per base cycle, in process through the scheduler's graph logic, \
         against the one controller stepped alone (ns per cycle, batches of {}).\n\n\
         | tasks | graph ns | single ns | per extra task ns | goal ≤ 50 ns |\n|---|---|---|---|---|",
        f.plugin, f.batch
    );
    for r in &f.sizes {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {} |",
            r.tasks,
            r.graph_ns.show(1),
            r.single_ns.show(1),
            r.per_extra_task_ns,
            r.goal.word()
        );
    }
    let _ = writeln!(
        s,
        "\n1 task every cycle + 9 at a tenth of the rate, ns per base cycle (single cycles, clock included).\n\n\
         | layout | cycles with slow tasks due | cycles without |\n|---|---|---|"
    );
    for r in &f.multirate {
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            r.layout,
            r.slow_due_ns.show(0),
            r.no_slow_ns.show(0)
        );
    }
    s.push('\n');
}
