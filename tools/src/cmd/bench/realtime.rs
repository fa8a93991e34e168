//! Figure 2, `realtime`: the scheduler with the [`super::loop_driver`] in real-time mode at
//! 1 kHz and 10 kHz against a bare loop in this process with the same timer strategy as the
//! driver (sleep to 50 µs before the deadline, then spin; a 1 ns timer slack with the RT
//! options; the bare loop sleeps in `clock_nanosleep`, as the driver does on a CPU of its
//! own — sharing one, in the 1 kHz rows with the RT options, the driver blocks on a periodic
//! timerfd instead, `clock::Ticker`): lateness against the ideal grid and missed deadlines,
//! the two in alternating short runs pooled per row ([`measure_row`]). Each rate idle and under the
//! [`Hogs`], with and without the RT options (bare loop: SCHED_FIFO on its thread; bench:
//! the config's `realtime` section). Plus the proposed controller on the plant simulator at
//! 1 kHz under the hog with the RT options: does it stay inside the backlash?
//!
//! Goals: `ratio_p99` ≤ 1.1 idle; under the hog with RT options ≤ 0.1 % missed at 1 kHz and
//! the proposed controller inside the backlash.

use super::dist::{Dist, Goal, Ratios};
use super::hog::Hogs;
use super::{Ctx, loop_driver};
use crate::launch::Driver;
use anyhow::Context as _;
use backdrive_core::clock::{now_ns, sleep_until};
use backdrive_core::config::ProcessRt;
use backdrive_core::realtime;
use backdrive_core::stats::{Histogram, HistogramCounts};
use serde::Serialize;
use serde_json::{Value, json};

/// The RT options the "with" rows ask for (through the generic overrides).
pub fn rt_on_overrides() -> Vec<String> {
    [
        "realtime.scheduler.priority=79",
        "realtime.scheduler.lock_memory=true",
        "realtime.scheduler.timer_slack_ns=1",
        "realtime.scheduler.idle_poll=true",
        "realtime.driver.priority=80",
        "realtime.driver.lock_memory=true",
        "realtime.driver.timer_slack_ns=1",
        "realtime.driver.idle_poll=true",
    ]
    .map(String::from)
    .to_vec()
}

/// The "without" rows: nothing asked for, as `RealtimeConfig::off()` (in real time the
/// section's auto values would otherwise ask for SCHED_FIFO, `mlockall` and a 1 ns slack).
/// Up to 2 kHz the two loops still share the highest CPU, as without the right to SCHED_FIFO
/// (`realtime::apply_for`); the bare loop is placed so too.
pub fn rt_off_overrides() -> Vec<String> {
    [
        "realtime.scheduler.priority=0",
        "realtime.scheduler.lock_memory=false",
        "realtime.scheduler.cpus=[]",
        "realtime.scheduler.timer_slack_ns=0",
        "realtime.scheduler.idle_poll=false",
        "realtime.driver.priority=0",
        "realtime.driver.lock_memory=false",
        "realtime.driver.cpus=[]",
        "realtime.driver.timer_slack_ns=0",
        "realtime.driver.idle_poll=false",
    ]
    .map(String::from)
    .to_vec()
}

/// Priority of the bare loop's thread with RT options.
const BARE_PRIORITY: u8 = 80;

/// One condition's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// `idle` or `hog` (one busy process per core).
    pub load: &'static str,
    /// The RT options were asked for.
    pub rt_options: bool,
    /// Loop cycles, all slices.
    pub cycles: u64,
    /// Bare-loop and loop runs each, alternating (see `measure_row`).
    pub slices: usize,
    /// Bare loop's lateness [µs].
    pub bare_lateness_us: Dist,
    /// Bare loop's misses (woke more than a period late).
    pub bare_missed: u64,
    /// `bare_missed` of each slice, in order.
    pub bare_missed_per_slice: Vec<u64>,
    /// `bare_missed` in % of its wake-ups: the machine's floor for `loop_missed_pct` (no loop
    /// on this machine can be expected to miss less than a bare timer loop).
    pub bare_missed_pct: f64,
    /// The bare loop's thread got SCHED_FIFO.
    pub bare_fifo: bool,
    /// The bare loop held the idle-poll request (RT rows; a refusal, e.g. without root, shows
    /// here as `false`, as the loop's processes report theirs in `rt_used`).
    pub bare_idle_poll: bool,
    /// Hypervisor steal of all CPUs during the bare loop's run [ms] (10 ms ticks).
    pub bare_steal_ms: f64,
    /// The same during the loop's run (process start included) [ms].
    pub loop_steal_ms: f64,
    /// Loop's lateness at the scheduler [µs].
    pub loop_lateness_us: Dist,
    /// The loop's driver's own tick lateness in the same runs [µs], at the same moments as the
    /// loop: the bare loop's timer strategy, but for the 1 kHz rows with the RT options, where
    /// the driver shares the scheduler's CPU and blocks on a periodic timerfd.
    pub driver_tick_lateness_us: Dist,
    /// Loop lateness p99 over its driver's tick lateness p99: what the scheduler's side adds
    /// (the transport, its wait, its own wake-ups) on top of the driver's timer, measured at
    /// the same moments — unlike `ratio_p99`, not moved by when a host stall came.
    pub ratio_p99_loop_to_driver: f64,
    /// Loop lateness p99 minus the bare loop's [µs]: what crossing two processes adds, in
    /// time. Where the bare p99 is below ~5 µs, `ratio_p99` ≤ 1.1 is out of reach of any
    /// two-process loop (the transport's one-way latency alone is ~0.5 µs), so this is the
    /// number to compare across machines (BENCHMARKS.md). Negative where a host stall hit the
    /// bare loop's slices harder than the loop's (seen under the hog without RT options).
    pub excess_p99_us: f64,
    /// Loop's missed deadlines (command after the next period began, or a skipped sample).
    pub loop_missed: u64,
    /// `loop_missed` of each slice, in order.
    pub loop_missed_per_slice: Vec<u64>,
    /// `loop_missed` in % of the cycles.
    pub loop_missed_pct: f64,
    /// `loop_missed_pct` over `bare_missed_pct` (both floored at 0.001 %): 1 when the loop
    /// misses no more than the machine's floor.
    pub ratio_missed_loop_to_bare: f64,
    /// Loop over bare loop, per lateness quantile.
    #[serde(flatten)]
    pub ratios: Ratios,
}

/// The proposed controller with the plant under the hog and the RT options, at 1 kHz.
#[derive(Debug, Clone, Serialize)]
pub struct Proposed {
    /// Cycles run.
    pub cycles: u64,
    /// Missed deadlines.
    pub missed: u64,
    /// In % of the cycles.
    pub missed_pct: f64,
    /// Largest |Δθ| [mrad].
    pub max_abs_dtheta_mrad: f64,
    /// Backlash half-width ε [mrad].
    pub backlash_eps_mrad: f64,
    /// Stayed inside the backlash.
    pub within_backlash: bool,
    /// Max |Δθ| over ε.
    pub ratio_dtheta_to_eps: f64,
    /// Commands the plant did not get in time (it held the last one).
    pub plant_commands_missed: u64,
    /// The plant's own ticks behind their wall-clock deadlines [µs]: a host stall shows here
    /// as the maximum, whatever the loop did.
    pub plant_tick_lateness_us: Dist,
    /// The sample's lateness at the scheduler [µs].
    pub loop_lateness_us: Dist,
}

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Seconds of the bare loop, and of the loop, per row (in `slices` runs each).
    pub run_s: f64,
    /// The driver of the loop runs.
    pub driver: &'static str,
    /// The overrides the "with RT options" rows add (empty when the config has no `realtime`
    /// section; see `rt_options_error`).
    pub rt_on: Vec<String>,
    /// The overrides of the "without RT options" rows.
    pub rt_off: Vec<String>,
    /// Why the RT options could not be asked for, if they could not.
    pub rt_options_error: Option<String>,
    /// One row per rate × load × options.
    pub rows: Vec<Row>,
    /// The proposed controller under the hog (with RT options when available).
    pub proposed_under_hog: Proposed,
    /// Idle rows: `ratio_p99 <= 1.1`.
    pub goal_idle_ratio_p99: Goal,
    /// 1 kHz under the hog with RT options: `loop_missed_pct <= 0.1`.
    pub goal_hog_missed_pct: Goal,
    /// The bare loop's `bare_missed_pct` in the row `goal_hog_missed_pct` reads: the
    /// machine's own floor under the same load and options.
    pub hog_1k_bare_missed_pct: f64,
    /// Whether that floor is at or below the goal's 0.1 %: when it is not, no loop can meet
    /// the goal on this machine, and the goal is the machine's, not the loop's.
    pub goal_hog_above_floor: bool,
    /// The proposed controller stays inside the backlash under the hog.
    pub goal_within_backlash: Goal,
    /// What the runs' processes reported about their RT options (scheduler and driver).
    #[serde(skip)]
    pub rt_used: Value,
}

/// The bare loop for `seconds` at `rate_hz`: lateness histogram, misses, FIFO granted, idle
/// polling held.
fn bare_loop(rate_hz: f64, seconds: f64, fifo: bool) -> (Histogram, u64, bool, bool) {
    std::thread::scope(|s| {
        s.spawn(|| {
            // The same set-up the loop's processes get (core's realtime::apply), minus the
            // memory locking: with the RT options FIFO, a 1 ns timer slack and idle CPUs
            // polling, without them none (Linux's default 50 µs slack, as the loop's
            // "without" rows have). The idle-poll request is held for this loop only (the
            // processes hold theirs until they exit), so no later row inherits it.
            let rt = ProcessRt {
                priority: Some(if fifo { BARE_PRIORITY } else { 0 }),
                timer_slack_ns: Some(if fifo { 1 } else { 0 }),
                ..Default::default()
            };
            let idle_poll = fifo.then(realtime::IdlePoll::hold).and_then(Result::ok);
            let got = fifo && realtime::apply(&rt, "bare loop").applied.priority == BARE_PRIORITY;
            let period = (1e9 / rate_hz).round() as u64;
            if !fifo && period >= realtime::APART_BELOW_PERIOD_NS {
                // Where the loop's processes share the highest CPU at normal priority
                // (`realtime::apply_for`): at FIFO `apply` has pinned it there already.
                realtime::place_shared();
            }
            let n = (seconds * rate_hz) as u64;
            let mut h = Histogram::new();
            let mut missed = 0;
            let t0 = now_ns();
            for k in 1..=n {
                let deadline = t0 + k * period;
                sleep_until(deadline, realtime::CLOCK_SPIN_NS);
                let late = now_ns() - deadline;
                h.record(late);
                missed += u64::from(late > period);
            }
            (h, missed, got, idle_poll.is_some())
        })
        .join()
        .expect("bare loop thread")
    })
}

/// The experiment of one loop run, or why the RT options cannot be asked for.
fn loop_experiment(
    ctx: &Ctx,
    rate_hz: f64,
    seconds: f64,
    rt: &[String],
    plugin: &[&str],
) -> anyhow::Result<backdrive_core::config::Experiment> {
    let mut o = vec![
        "mode=Realtime".to_string(),
        format!("rate_hz={rate_hz}"),
        format!("duration_s={seconds}"),
    ];
    o.extend(plugin.iter().map(|s| s.to_string()));
    o.extend_from_slice(rt);
    ctx.experiment(&o)
}

const NONE: [&str; 2] = ["controller.plugin=none", "controller.params=()"];

/// Measures every condition, idle first, then under the hog.
pub fn measure(ctx: &Ctx) -> anyhow::Result<Figure> {
    let seconds = ctx.pick(1.0, 5.0);
    // Can the options be asked for at all (does the config know the section)?
    let (rt_on, rt_off, rt_options_error) =
        match loop_experiment(ctx, 1000.0, seconds, &rt_on_overrides(), &NONE) {
            Ok(_) => (rt_on_overrides(), rt_off_overrides(), None),
            Err(e) => (Vec::new(), Vec::new(), Some(format!("{e:#}"))),
        };
    let options: Vec<bool> = if rt_options_error.is_none() {
        vec![false, true]
    } else {
        vec![false]
    };
    let mut rows = Vec::new();
    let mut rt_used = json!({});
    for load in ["idle", "hog"] {
        let _hogs = (load == "hog").then(Hogs::start).transpose()?;
        for rate_hz in [1000.0, 10_000.0] {
            for &rt in &options {
                let c = Condition {
                    rate_hz,
                    load,
                    rt,
                    seconds,
                    slices: ctx.pick(2, SLICES),
                };
                let (row, used) = measure_row(ctx, &c, if rt { &rt_on } else { &rt_off })?;
                if rt {
                    rt_used = used;
                }
                rows.push(row);
            }
        }
        if load == "hog" {
            let proposed = proposed_under_hog(ctx, ctx.pick(2.0, 10.0), &rt_on)?;
            return Ok(finish(
                seconds,
                (rt_on, rt_off),
                rt_options_error,
                rows,
                proposed,
                rt_used,
            ));
        }
    }
    unreachable!("the hog pass returns")
}

/// Slices each side of a full run's row is cut into (see [`measure_row`]).
const SLICES: usize = 5;

/// One row's condition.
struct Condition {
    rate_hz: f64,
    load: &'static str,
    rt: bool,
    seconds: f64,
    slices: usize,
}

/// One row: `c.slices` bare-loop runs and as many loop runs of `c.seconds / c.slices` each,
/// alternating (bare first in even slices, the loop first in odd ones), pooled. This VM's
/// host stalls come in bursts that last seconds; measured one after the other, the bare loop
/// and the loop met different bursts, and the row's ratios said more about the moment than
/// about the loop. The loop's lateness pools exactly (the scheduler reports its histogram's
/// counts). Returns the row and the RT options the loop's processes reported.
fn measure_row(ctx: &Ctx, c: &Condition, rt: &[String]) -> anyhow::Result<(Row, Value)> {
    let slice_s = c.seconds / c.slices as f64;
    let (mut bare_h, mut loop_h, mut tick_h) =
        (Histogram::new(), Histogram::new(), Histogram::new());
    let (mut bare_missed, mut loop_missed, mut cycles) = (Vec::new(), Vec::new(), 0);
    let (mut bare_steal_ms, mut loop_steal_ms, mut bare_fifo) = (0.0, 0.0, true);
    let mut bare_idle_poll = c.rt;
    let mut used = json!({});
    for i in 0..c.slices {
        for bare_turn in [i % 2 == 0, i % 2 == 1] {
            let t0 = super::machine::cpu_times();
            if bare_turn {
                let (h, missed, fifo, idle_poll) = bare_loop(c.rate_hz, slice_s, c.rt);
                bare_steal_ms += super::machine::steal_since(t0);
                bare_h
                    .merge(&h.counts())
                    .context("pooling the bare loop's lateness")?;
                bare_missed.push(missed);
                bare_fifo &= fifo;
                bare_idle_poll &= idle_poll;
                continue;
            }
            let exp = loop_experiment(ctx, c.rate_hz, slice_s, rt, &NONE)?;
            let r = ctx.launch(&exp, loop_driver().0)?;
            loop_steal_ms += super::machine::steal_since(t0);
            let counts = r.scheduler.lateness_counts.as_ref();
            pool(&mut loop_h, counts, "the scheduler's lateness")?;
            let ticks = r.driver_report.as_ref();
            let ticks = ticks.and_then(|d| d.tick_lateness_counts.as_ref());
            pool(&mut tick_h, ticks, "the driver's tick lateness")?;
            loop_missed.push(r.scheduler.missed_deadlines);
            cycles += r.scheduler.cycles;
            used = reported_rt(&r);
        }
    }
    let bare_summary = bare_h.summary();
    let bare = Dist::from_summary(&bare_summary, 1.0);
    let lp = Dist::from_summary(&loop_h.summary(), 1.0);
    let ticks = Dist::from_summary(&tick_h.summary(), 1.0);
    let cycles = cycles.max(1);
    let (bm, lm) = (
        bare_missed.iter().sum::<u64>(),
        loop_missed.iter().sum::<u64>(),
    );
    let bare_missed_pct = 100.0 * bm as f64 / bare_summary.count.max(1) as f64;
    let loop_missed_pct = 100.0 * lm as f64 / cycles as f64;
    let row = Row {
        rate_hz: c.rate_hz,
        load: c.load,
        rt_options: c.rt,
        cycles,
        slices: c.slices,
        ratios: Ratios::of(&lp, &bare),
        bare_lateness_us: bare,
        bare_missed: bm,
        bare_missed_per_slice: bare_missed,
        bare_missed_pct,
        bare_fifo,
        bare_idle_poll,
        bare_steal_ms,
        loop_steal_ms,
        loop_lateness_us: lp,
        driver_tick_lateness_us: ticks,
        ratio_p99_loop_to_driver: super::dist::ratio(lp.p99, ticks.p99),
        excess_p99_us: lp.p99 - bare.p99,
        loop_missed: lm,
        loop_missed_per_slice: loop_missed,
        loop_missed_pct,
        ratio_missed_loop_to_bare: loop_missed_pct.max(1e-3) / bare_missed_pct.max(1e-3),
    };
    Ok((row, used))
}

/// Adds a real-time run's reported histogram `counts` of `what` to `into`.
fn pool(into: &mut Histogram, counts: Option<&HistogramCounts>, what: &str) -> anyhow::Result<()> {
    let counts = counts.with_context(|| format!("no counts of {what} reported (realtime run)"))?;
    into.merge(counts)
        .with_context(|| format!("pooling {what}"))
}

/// The `realtime` reports of a run's scheduler and driver (null where the driver has none).
fn reported_rt(r: &crate::launch::RunResult) -> Value {
    json!({"scheduler": r.scheduler.realtime, "driver": r.driver_realtime()})
}

fn proposed_under_hog(ctx: &Ctx, seconds: f64, rt: &[String]) -> anyhow::Result<Proposed> {
    let exp = loop_experiment(ctx, 1000.0, seconds, rt, &[])?;
    let r = ctx.launch(&exp, Driver::PlantSim)?;
    let cycles = r.scheduler.cycles.max(1);
    let p = r
        .plant
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("the plant simulator reported no summary"))?;
    Ok(Proposed {
        cycles,
        missed: r.scheduler.missed_deadlines,
        missed_pct: 100.0 * r.scheduler.missed_deadlines as f64 / cycles as f64,
        max_abs_dtheta_mrad: p.max_abs_dtheta * 1e3,
        backlash_eps_mrad: p.backlash_eps * 1e3,
        within_backlash: p.within_backlash,
        ratio_dtheta_to_eps: super::dist::ratio(p.max_abs_dtheta, p.backlash_eps),
        plant_commands_missed: p.commands_missed,
        plant_tick_lateness_us: Dist::from_summary(&p.tick_lateness, 1.0),
        loop_lateness_us: Dist::from_summary(&r.scheduler.lateness, 1.0),
    })
}

fn finish(
    run_s: f64,
    (rt_on, rt_off): (Vec<String>, Vec<String>),
    rt_options_error: Option<String>,
    rows: Vec<Row>,
    proposed: Proposed,
    rt_used: Value,
) -> Figure {
    let worst_idle = rows
        .iter()
        .filter(|r| r.load == "idle")
        .map(|r| r.ratios.ratio_p99)
        .fold(0.0, f64::max);
    let hog_1k_row = rows
        .iter()
        .find(|r| r.load == "hog" && r.rate_hz == 1000.0 && r.rt_options);
    let hog_1k = hog_1k_row.map_or(f64::INFINITY, |r| r.loop_missed_pct);
    let hog_1k_floor = hog_1k_row.map_or(f64::NAN, |r| r.bare_missed_pct);
    Figure {
        run_s,
        driver: loop_driver().1,
        goal_idle_ratio_p99: Goal::at_most("worst idle ratio_p99", worst_idle, 1.1),
        goal_hog_missed_pct: Goal::at_most("1 kHz hog RT loop_missed_pct", hog_1k, 0.1),
        hog_1k_bare_missed_pct: hog_1k_floor,
        goal_hog_above_floor: hog_1k_floor <= 0.1,
        goal_within_backlash: Goal {
            goal: "proposed controller within the backlash under the hog (RT options)".into(),
            met: proposed.within_backlash && rt_options_error.is_none(),
        },
        rt_on,
        rt_off,
        rt_options_error,
        rows,
        proposed_under_hog: proposed,
        rt_used,
    }
}
