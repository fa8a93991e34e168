//! The scheduler summary of a run that had several scheduler processes (the launcher replaced
//! a dead one): one summary over all of them, and the list of processes.
//!
//! Counters are sums (cycles, missed deadlines, stale samples, faults, swaps, ...); a process
//! killed before it could write its summary contributes the cycles last seen on `progress`
//! and nothing else (its other counters died with it; [`SchedulerPart::summary_written`] says
//! so). Latency summaries: counts add, min/max are exact, the mean is weighted by count, and
//! each percentile is the largest of the processes' (an upper bound of the whole run's, which
//! lies between the smallest and the largest of them) — except the lateness and the cycle
//! time, pooled exactly from the histogram counts each process reports. Controller, final state and real-time
//! options are the last process's; incidents are all of them, by cycle.

use super::results::read_json;
use super::supervise::SchedulerRun;
use backdrive_core::incident::merge;
use backdrive_core::stats::{Histogram, HistogramCounts, LatencySummary, SchedulerSummary};

/// One scheduler process of the run, in order.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SchedulerPart {
    /// Cycles it completed (from its summary, else as last seen on `progress`).
    pub cycles: u64,
    /// The last run cycle it completed, if known.
    pub last_cycle: Option<u64>,
    /// It wrote its summary (a SIGKILLed one cannot).
    pub summary_written: bool,
    /// How it ended when it failed (`killed by SIGKILL`); none for the one that finished.
    pub ended: Option<String>,
}

/// The merged summary and the list, from the runs' summary files; the last process (the one
/// that finished the run) must have written one.
pub(super) fn merge_schedulers(
    runs: &[SchedulerRun],
) -> anyhow::Result<(SchedulerSummary, Vec<SchedulerPart>)> {
    let (last, earlier) = runs
        .split_last()
        .ok_or_else(|| anyhow::anyhow!("no scheduler ran"))?;
    let mut total: SchedulerSummary = read_json(&last.summary)?;
    let last_cycles = total.cycles;
    let mut parts = Vec::with_capacity(runs.len());
    let mut incidents = Vec::new();
    for run in earlier {
        let summary = read_json::<SchedulerSummary>(&run.summary).ok();
        parts.push(SchedulerPart {
            cycles: summary.as_ref().map_or(run.cycles_seen, |s| s.cycles),
            last_cycle: run.last_cycle,
            summary_written: summary.is_some(),
            ended: run.ended.clone(),
        });
        match summary {
            Some(s) => {
                incidents.push(s.incidents.clone());
                add(&mut total, &s);
            }
            None => total.cycles += run.cycles_seen,
        }
    }
    parts.push(SchedulerPart {
        cycles: last_cycles,
        last_cycle: None,
        summary_written: true,
        ended: None,
    });
    incidents.push(std::mem::take(&mut total.incidents));
    total.incidents = merge(incidents);
    Ok((total, parts))
}

/// Adds the counters and latencies of an earlier process `s` to `t` (the last one's).
fn add(t: &mut SchedulerSummary, s: &SchedulerSummary) {
    let changes = |x: &SchedulerSummary| (x.swaps + x.param_changes) as f64;
    let (wt, ws) = (changes(t), changes(s));
    if wt + ws > 0.0 {
        t.change_latency_cycles_mean =
            (t.change_latency_cycles_mean * wt + s.change_latency_cycles_mean * ws) / (wt + ws);
    }
    t.change_latency_cycles_max = t.change_latency_cycles_max.max(s.change_latency_cycles_max);
    for (a, b) in [
        (&mut t.cycles, s.cycles),
        (&mut t.missed_deadlines, s.missed_deadlines),
        (&mut t.swaps, s.swaps),
        (&mut t.param_changes, s.param_changes),
        (&mut t.refused_changes, s.refused_changes),
        (&mut t.recorder_waits, s.recorder_waits),
        (&mut t.stale_samples, s.stale_samples),
        (&mut t.faults, s.faults),
    ] {
        *a += b;
    }
    let sum = |a: Option<u64>, b: Option<u64>| match (a, b) {
        (None, None) => None,
        (a, b) => Some(a.unwrap_or(0) + b.unwrap_or(0)),
    };
    t.rt_allocations = sum(t.rt_allocations, s.rt_allocations);
    t.rt_pooled_allocations = sum(t.rt_pooled_allocations, s.rt_pooled_allocations);
    t.recorder_lost |= s.recorder_lost;
    t.wall_s += s.wall_s;
    let earlier_fault = match (&t.first_fault, &s.first_fault) {
        (Some(a), Some(b)) => b.0 < a.0,
        (None, Some(_)) => true,
        _ => false,
    };
    if earlier_fault {
        t.first_fault = s.first_fault.clone();
    }
    for (a, b) in [
        (&mut t.compute, &s.compute),
        (&mut t.change_compute, &s.change_compute),
    ] {
        *a = latency(a, b);
    }
    let (lateness, cycle_time) = (
        (&s.lateness, &s.lateness_counts),
        (&s.cycle_time, &s.cycle_time_counts),
    );
    pool(
        (&mut t.lateness, &mut t.lateness_counts),
        lateness,
        "lateness",
    );
    pool(
        (&mut t.cycle_time, &mut t.cycle_time_counts),
        cycle_time,
        "cycle time",
    );
}

/// Adds the earlier process's `s` (a summary and its counts) to `t`: exactly where both
/// reported their counts, else as an upper bound ([`latency`]). A scheduler that never got
/// to a cycle (it died before its first) reports nothing and adds nothing.
fn pool(
    t: (&mut LatencySummary, &mut Option<HistogramCounts>),
    s: (&LatencySummary, &Option<HistogramCounts>),
    what: &str,
) {
    let ((t_sum, t_counts), (s_sum, s_counts)) = (t, s);
    if s_sum.count == 0 {
        return;
    }
    if t_sum.count == 0 {
        *t_sum = s_sum.clone();
        *t_counts = s_counts.clone();
        return;
    }
    let pooled = match (&*t_counts, s_counts) {
        (Some(a), Some(b)) => Histogram::from_counts(a)
            .and_then(|mut h| h.merge(b).map(|()| h))
            .map_err(|e| tracing::warn!("{what} pooled as an upper bound: {e}"))
            .ok(),
        _ => None,
    };
    match pooled {
        Some(h) => {
            *t_sum = h.summary();
            *t_counts = Some(h.counts());
        }
        None => {
            *t_sum = latency(t_sum, s_sum);
            *t_counts = None;
        }
    }
}

/// Two latency summaries as one (see the module doc for the percentiles).
fn latency(a: &LatencySummary, b: &LatencySummary) -> LatencySummary {
    if a.count == 0 || b.count == 0 {
        return if a.count == 0 { b.clone() } else { a.clone() };
    }
    let n = (a.count + b.count) as f64;
    LatencySummary {
        count: a.count + b.count,
        min_us: a.min_us.min(b.min_us),
        mean_us: (a.mean_us * a.count as f64 + b.mean_us * b.count as f64) / n,
        p50_us: a.p50_us.max(b.p50_us),
        p99_us: a.p99_us.max(b.p99_us),
        p999_us: a.p999_us.max(b.p999_us),
        max_us: a.max_us.max(b.max_us),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lat(count: u64, mean: f64, p99: f64, max: f64) -> LatencySummary {
        LatencySummary {
            count,
            min_us: mean / 2.0,
            mean_us: mean,
            p50_us: mean,
            p99_us: p99,
            p999_us: p99,
            max_us: max,
        }
    }

    #[test]
    fn latencies_combine_exactly_where_they_can_and_as_an_upper_bound_elsewhere() {
        let m = latency(&lat(100, 1.0, 3.0, 9.0), &lat(300, 2.0, 2.5, 4.0));
        assert_eq!(m.count, 400);
        approx::assert_relative_eq!(m.mean_us, 1.75);
        assert_eq!((m.min_us, m.p99_us, m.max_us), (0.5, 3.0, 9.0));
        // An empty one changes nothing.
        let e = LatencySummary::default();
        assert_eq!(latency(&e, &lat(5, 1.0, 1.0, 1.0)).count, 5);
    }

    fn histogram(values: &[u64]) -> Histogram {
        let mut h = Histogram::new();
        values.iter().for_each(|&v| h.record(v));
        h
    }

    #[test]
    fn lateness_pools_exactly_from_the_counts_and_falls_back_without_them() {
        let run = |values: &[u64]| {
            let h = histogram(values);
            SchedulerSummary {
                lateness: h.summary(),
                lateness_counts: Some(h.counts()),
                ..Default::default()
            }
        };
        // 99 values of 0.99 µs in the last process, 1 of 3 ms in the earlier one: the pooled
        // p50 is 1 µs (the upper edge of its 25 ns bucket), where taking the larger of the
        // two medians would say 3 ms.
        let (mut last, first) = (run(&[990; 99]), run(&[3_000_000]));
        add(&mut last, &first);
        assert_eq!(last.lateness.count, 100);
        approx::assert_relative_eq!(last.lateness.p50_us, 1.0);
        approx::assert_relative_eq!(last.lateness.max_us, 3000.0);
        assert_eq!(last.lateness_counts.as_ref().map(|c| c.count), Some(100));
        // Without the earlier one's counts: the upper bound, and no counts claimed.
        let (mut last, mut first) = (run(&[990; 99]), run(&[3_000_000]));
        first.lateness_counts = None;
        add(&mut last, &first);
        approx::assert_relative_eq!(last.lateness.p50_us, 3000.0);
        assert_eq!(last.lateness_counts, None);
        // A scheduler that died before its first real-time cycle (no counts) changes
        // nothing, whichever side it is on: the others still pool exactly.
        for empty_first in [true, false] {
            let (mut t, s) = if empty_first {
                (SchedulerSummary::default(), run(&[990; 99]))
            } else {
                (run(&[990; 99]), SchedulerSummary::default())
            };
            add(&mut t, &s);
            add(&mut t, &run(&[3_000_000]));
            assert_eq!(t.lateness.count, 100, "{empty_first}");
            approx::assert_relative_eq!(t.lateness.p50_us, 1.0);
            assert_eq!(t.lateness_counts.as_ref().map(|c| c.count), Some(100));
        }
    }

    #[test]
    fn cycle_time_pools_exactly_like_lateness() {
        let run = |values: &[u64]| {
            let h = histogram(values);
            SchedulerSummary {
                cycle_time: h.summary(),
                cycle_time_counts: Some(h.counts()),
                ..Default::default()
            }
        };
        let (mut last, first) = (run(&[1_990; 99]), run(&[5_000_000]));
        add(&mut last, &first);
        assert_eq!(last.cycle_time.count, 100);
        approx::assert_relative_eq!(last.cycle_time.p50_us, 2.0);
        approx::assert_relative_eq!(last.cycle_time.max_us, 5000.0);
        assert_eq!(last.cycle_time_counts.map(|c| c.count), Some(100));
        // The lateness of lockstep runs (none) stays empty.
        assert_eq!(last.lateness.count, 0);
    }

    #[test]
    fn counters_add_up_and_the_earliest_fault_is_kept() {
        let mut last = SchedulerSummary {
            cycles: 700,
            missed_deadlines: 2,
            faults: 1,
            first_fault: Some((900, "late".into())),
            rt_allocations: Some(0),
            ..Default::default()
        };
        let first = SchedulerSummary {
            cycles: 300,
            missed_deadlines: 5,
            stale_samples: 4,
            faults: 1,
            first_fault: Some((120, "nan".into())),
            rt_allocations: Some(3),
            ..Default::default()
        };
        add(&mut last, &first);
        assert_eq!(last.cycles, 1000);
        assert_eq!(last.missed_deadlines, 7);
        assert_eq!(last.stale_samples, 4);
        assert_eq!(last.faults, 2);
        assert_eq!(last.first_fault, Some((120, "nan".into())));
        assert_eq!(last.rt_allocations, Some(3));
    }
}
