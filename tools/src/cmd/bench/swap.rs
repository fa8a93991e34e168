//! Figure 6, `swap`: 100 controller swaps and 100 `set`s, built and sent exactly as `backdrive
//! switch`/`set` do ([`crate::control_cli`]), on a running real-time loop (the paper's
//! scenario at 1 kHz on the plant simulator, RT options when available): missed deadlines in
//! that run, and the worst compute time of a change cycle against the worst ordinary cycle of
//! the same run. Goals: 0 missed, ratio ≤ 1.2.

use super::Ctx;
use super::dist::{Dist, Goal, ratio};
use crate::control_cli::{set_request, switch_request};
use crate::launch::Driver;
use anyhow::bail;
use backdrive_core::control::{ControlClient, Request};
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

/// Alternates `damper` and `pd_torsional`, each followed by a `set` of its own gain.
fn drive(instance: &str, ended: &AtomicBool, stop: &AtomicBool) -> anyhow::Result<()> {
    let c = connect(instance, ended)?;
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
        for req in [switch, set] {
            if stop.load(Ordering::Relaxed) || ended.load(Ordering::Relaxed) {
                bail!("the swap run ended before all requests were sent");
            }
            c.call(&req, Duration::from_secs(10))?;
        }
    }
    Ok(())
}

/// Runs the loop, drives it from a second thread, then stops it.
pub fn measure(ctx: &Ctx, rt: &[String]) -> anyhow::Result<Figure> {
    let rate_hz = 1000.0;
    let mut o = vec![
        "mode=Realtime".to_string(),
        format!("rate_hz={rate_hz}"),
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
    sent?;
    if ctx.stop.load(Ordering::Relaxed) {
        return Err(crate::launch::Interrupted("measuring swaps").into());
    }
    let s = &r.scheduler;
    let change = Dist::from_summary(&s.change_compute, 1.0);
    let ordinary = Dist::from_summary(&s.compute, 1.0);
    let ratio_max = ratio(change.max, ordinary.max);
    Ok(Figure {
        rate_hz,
        rt_options: rt.to_vec(),
        swaps_requested: SWAPS,
        swaps: s.swaps,
        sets_requested: SWAPS,
        sets: s.param_changes,
        refused: s.refused_changes,
        cycles: s.cycles,
        missed_deadlines: s.missed_deadlines,
        ratio_p50: ratio(change.p50, ordinary.p50),
        change_latency_cycles: (s.change_latency_cycles_mean, s.change_latency_cycles_max),
        goal_missed: Goal::at_most("missed_deadlines", s.missed_deadlines as f64, 0.0),
        goal_ratio: Goal::at_most("ratio_max", ratio_max, 1.2),
        change_compute_us: change,
        compute_us: ordinary,
        ratio_max,
    })
}
