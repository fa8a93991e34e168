//! Figure 6, `swap`: 100 controller swaps and 100 `set`s, built and sent exactly as `backdrive
//! switch`/`set` do ([`crate::control_cli`]), on a running real-time loop (the paper's
//! scenario at 1 kHz on the plant simulator, RT options when available): missed deadlines in
//! that run, what of them the changes caused (change windows against quiet windows, see
//! [`Attribution`]; once more without the RT options), and the worst compute time of a change
//! cycle against the worst ordinary cycle of the same run. Goals: 0 missed, ratio ≤ 1.2.

use super::Ctx;
use super::dist::{Dist, Goal, ratio};
use crate::control_cli::{set_request, switch_request};
use crate::launch::Driver;
use anyhow::bail;
use backdrive_core::control::{Answer, ControlClient, Request};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// The RT options the run asked for.
    pub rt_options: Vec<String>,
    /// Swaps requested / applied by the scheduler.
    pub swaps_requested: u32,
    /// Swaps the scheduler applied.
    pub swaps: u64,
    /// `set`s requested.
    pub sets_requested: u32,
    /// Parameter changes the scheduler applied.
    pub sets: u64,
    /// Requests refused.
    pub refused: u64,
    /// Cycles of the run.
    pub cycles: u64,
    /// Missed deadlines of the whole run (changes and host stalls alike: an upper bound of
    /// what the changes caused).
    pub missed_deadlines: u64,
    /// Hypervisor steal of all CPUs during the run [ms] (10 ms ticks): time the VM's CPUs did
    /// not run at all, a cause of misses no priority can prevent.
    pub steal_ms: f64,
    /// Compute time of the change cycles [µs].
    pub change_compute_us: Dist,
    /// Compute time of the ordinary cycles [µs].
    pub compute_us: Dist,
    /// Worst change cycle over worst ordinary cycle.
    pub ratio_max: f64,
    /// Median change cycle over median ordinary cycle.
    pub ratio_p50: f64,
    /// Request-to-active latency, mean / max [cycles].
    pub change_latency_cycles: (f64, u64),
    /// `missed_deadlines <= 0`.
    pub goal_missed: Goal,
    /// `attribution.missed_caused_by_changes <= 0`: no misses beyond the machine's own rate.
    pub goal_missed_caused: Goal,
    /// Change windows against quiet windows, this run (RT options as asked).
    pub attribution: Attribution,
    /// The same in a second run without the RT options.
    pub attribution_without_rt: Attribution,
    /// `ratio_max <= 1.2`.
    pub goal_ratio: Goal,
}

const SWAPS: u32 = 100;

/// Connects to `instance` once its scheduler answers `status` (or the run ended).
fn connect(instance: &str, ended: &AtomicBool) -> anyhow::Result<ControlClient> {
    let t = Instant::now();
    loop {
        if let Ok(c) = ControlClient::connect(instance)
            && c.call(&Request::Status, Duration::from_secs(2)).is_ok()
        {
            return Ok(c);
        }
        if ended.load(Ordering::Relaxed) || t.elapsed() > Duration::from_secs(30) {
            bail!("the swap run's scheduler never answered on instance `{instance}`");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Misses inside the change windows against the quiet windows between them, in one run: a
/// change window runs from just before a swap is sent to just after its `set` is answered, and
/// is followed by a quiet window as long, in which nothing is sent. Both are read off the
/// scheduler's `status` (cycles done, missed deadlines) at each boundary, so the two kinds of
/// window interleave on the same loop, machine and moment: what the quiet windows miss is the
/// machine's own rate (host stalls), and the change windows' excess is what the changes cause.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Attribution {
    /// The run asked for the RT options.
    pub with_rt_options: bool,
    /// The overrides of this run.
    pub rt_options: Vec<String>,
    /// Cycles inside change windows.
    pub change_window_cycles: u64,
    /// Missed deadlines inside change windows.
    pub change_window_missed: u64,
    /// Cycles inside quiet windows.
    pub quiet_window_cycles: u64,
    /// Missed deadlines inside quiet windows.
    pub quiet_window_missed: u64,
    /// Missed deadlines per 1000 cycles inside change windows.
    pub missed_per_1000_change: f64,
    /// Missed deadlines per 1000 cycles inside quiet windows (the machine's own rate).
    pub missed_per_1000_quiet: f64,
    /// Miss rate of the change windows over that of the quiet windows (1: changes add
    /// nothing; both rates are floored at 0.001 per 1000 cycles).
    pub ratio_missed_change_to_quiet: f64,
    /// Misses of the change windows beyond the quiet windows' rate (at least 0): the missed
    /// deadlines the changes account for.
    pub missed_caused_by_changes: f64,
}

impl Attribution {
    fn finish(mut self) -> Self {
        let per_1000 = |m: u64, c: u64| {
            if c == 0 {
                0.0
            } else {
                m as f64 * 1e3 / c as f64
            }
        };
        self.missed_per_1000_change =
            per_1000(self.change_window_missed, self.change_window_cycles);
        self.missed_per_1000_quiet = per_1000(self.quiet_window_missed, self.quiet_window_cycles);
        let floor = |r: f64| r.max(1e-3);
        self.ratio_missed_change_to_quiet =
            floor(self.missed_per_1000_change) / floor(self.missed_per_1000_quiet);
        let expected = self.missed_per_1000_quiet * self.change_window_cycles as f64 / 1e3;
        self.missed_caused_by_changes = (self.change_window_missed as f64 - expected).max(0.0);
        self
    }
}

/// Cycles done and deadlines missed so far, from the scheduler's `status`.
fn counters(c: &ControlClient) -> anyhow::Result<(u64, u64)> {
    match c.call(&Request::Status, Duration::from_secs(10))? {
        Answer::Status(st) => Ok((st.cycles, st.missed_deadlines)),
        other => bail!("the scheduler answered `status` with {other:?}"),
    }
}

/// Alternates `damper` and `pd_torsional`, each followed by a `set` of its own gain, with a
/// quiet window after each pair; returns the windows' counts.
fn drive(instance: &str, ended: &AtomicBool, stop: &AtomicBool) -> anyhow::Result<Attribution> {
    let c = connect(instance, ended)?;
    let mut a = Attribution::default();
    for i in 0..SWAPS {
        let (switch, set) = if i % 2 == 0 {
            (
                switch_request(Some("damper".into()), Some("(b: 0.005)".into()), None)?,
                set_request(&[format!("b={}", 0.004 + 1e-5 * f64::from(i))])?,
            )
        } else {
            (
                switch_request(
                    Some("pd_torsional".into()),
                    Some("(k_p: 31.2, k_d: 0.243, derivative_cutoff_hz: 1000.0)".into()),
                    None,
                )?,
                set_request(&[format!("k_p={}", 30.0 + 0.01 * f64::from(i))])?,
            )
        };
        let (t, (c0, m0)) = (Instant::now(), counters(&c)?);
        for req in [switch, set] {
            if stop.load(Ordering::Relaxed) || ended.load(Ordering::Relaxed) {
                bail!("the swap run ended before all requests were sent");
            }
            c.call(&req, Duration::from_secs(10))?;
        }
        let (c1, m1) = counters(&c)?;
        std::thread::sleep(t.elapsed());
        let (c2, m2) = counters(&c)?;
        a.change_window_cycles += c1 - c0;
        a.change_window_missed += m1 - m0;
        a.quiet_window_cycles += c2 - c1;
        a.quiet_window_missed += m2 - m1;
    }
    Ok(a.finish())
}

/// The figure: a run with the RT options `rt` (the table), then one without (`rt_off`),
/// each with its change/quiet attribution.
pub fn measure(ctx: &Ctx, rt: &[String], rt_off: &[String]) -> anyhow::Result<Figure> {
    let t0 = super::machine::cpu_times();
    let (r, attribution) = run(ctx, rt, !rt.is_empty())?;
    let steal_ms = super::machine::steal_since(t0);
    let (_, attribution_without_rt) = run(ctx, rt_off, false)?;
    let s = &r.scheduler;
    let change = Dist::from_summary(&s.change_compute, 1.0);
    let ordinary = Dist::from_summary(&s.compute, 1.0);
    let ratio_max = ratio(change.max, ordinary.max);
    Ok(Figure {
        rate_hz: RATE_HZ,
        rt_options: rt.to_vec(),
        swaps_requested: SWAPS,
        swaps: s.swaps,
        sets_requested: SWAPS,
        sets: s.param_changes,
        refused: s.refused_changes,
        cycles: s.cycles,
        missed_deadlines: s.missed_deadlines,
        steal_ms,
        ratio_p50: ratio(change.p50, ordinary.p50),
        change_latency_cycles: (s.change_latency_cycles_mean, s.change_latency_cycles_max),
        goal_missed: Goal::at_most("missed_deadlines", s.missed_deadlines as f64, 0.0),
        goal_missed_caused: Goal::at_most(
            "attribution.missed_caused_by_changes",
            attribution.missed_caused_by_changes,
            0.0,
        ),
        goal_ratio: Goal::at_most("ratio_max", ratio_max, 1.2),
        change_compute_us: change,
        compute_us: ordinary,
        ratio_max,
        attribution,
        attribution_without_rt,
    })
}

const RATE_HZ: f64 = 1000.0;

/// Runs the loop with the RT options `rt`, drives it from a second thread, then stops it.
fn run(
    ctx: &Ctx,
    rt: &[String],
    with_rt: bool,
) -> anyhow::Result<(crate::launch::RunResult, Attribution)> {
    let mut o = vec![
        "mode=Realtime".to_string(),
        format!("rate_hz={RATE_HZ}"),
        "duration_s=120".to_string(),
    ];
    o.extend_from_slice(rt);
    let exp = ctx.experiment(&o)?;
    let instance = ctx.instance();
    let (end_run, ended) = (AtomicBool::new(false), AtomicBool::new(false));
    let (run, sent) = std::thread::scope(|s| {
        let h = s.spawn(|| {
            let r = ctx.launch_as(&exp, Driver::PlantSim, &instance, &end_run);
            ended.store(true, Ordering::Relaxed);
            r
        });
        let sent = drive(&instance, &ended, &ctx.stop);
        // A short tail of ordinary cycles after the last change, then stop the run.
        std::thread::sleep(Duration::from_millis(200));
        end_run.store(true, Ordering::Relaxed);
        (h.join().expect("swap run thread"), sent)
    });
    let r = run?;
    let mut a = sent?;
    if ctx.stop.load(Ordering::Relaxed) {
        return Err(crate::launch::Interrupted("measuring swaps").into());
    }
    a.rt_options = rt.to_vec();
    a.with_rt_options = with_rt;
    Ok((r, a))
}
