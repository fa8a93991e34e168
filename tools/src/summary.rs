//! The human-readable summary `backdrive run` prints at the end of a run.

use crate::launch::RunResult;
use backdrive_core::config::{Experiment, Mode, Override};
use backdrive_core::incident::Incident;
use backdrive_core::realtime::RtReport;
use backdrive_core::stats::SchedulerSummary;
use backdrive_plant_sim::{AxisSummary, PlantSummary};
use std::io::Write;
use std::path::Path;

/// One line of the summary; a summary that cannot be written (a closed pipe) is not an error
/// of the run.
macro_rules! out {
    ($w:expr, $($t:tt)*) => {{
        let _ = writeln!($w, $($t)*);
    }};
}

/// Writes the summary of run `r` of `config` (with `overrides`) to `w` (stdout, or stderr
/// when the trace goes to stdout).
pub fn print_summary(
    w: &mut dyn Write,
    config: &Path,
    overrides: &[Override],
    trace: Option<&Path>,
    exp: &Experiment,
    r: &RunResult,
) {
    let s = &r.scheduler;
    out!(
        w,
        "backdrive run {}  (instance {})",
        config.display(),
        r.instance
    );
    if !overrides.is_empty() {
        let o: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
        out!(w, "  overrides      {}", o.join(" "));
    }
    out!(
        w,
        "  controller     {} ({})",
        s.controller,
        s.controller_path
    );
    if r.plant.is_none() {
        // Only the simulator has plant metrics; say which driver ran instead of inventing them.
        out!(w, "  driver         {} (no plant metrics)", r.driver);
    }
    print_loop(w, s, r.commands_missed(), exp.mode);
    if let Some(t) = r.driver_tick_lateness() {
        out!(
            w,
            "  driver ticks   p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs late (its own timer: the floor under the lateness)",
            t.p50_us,
            t.p99_us,
            t.max_us
        );
    }
    out!(
        w,
        "  wall time      {:.3} s (loop), {:.3} s (whole run)",
        s.wall_s,
        r.wall_s
    );
    print_realtime(w, std::iter::once(&s.realtime).chain(r.driver_realtime()));
    print_changes(w, s);
    // Every process's incidents (launcher, scheduler, drivers), merged by cycle.
    print_incidents(w, &r.incidents);
    if let Some(p) = &r.plant {
        print_plant(w, p);
    }
    if let Some(t) = trace {
        out!(w, "  trace          {}", t.display());
    }
    if let Some(rec) = &r.recording {
        out!(
            w,
            "  recording      {}{}",
            rec.file.display(),
            if rec.finalized {
                ""
            } else {
                " (NOT finalised: see warning)"
            }
        );
    }
}

/// Rate, cycles and timing of the loop; lateness only in real time.
fn print_loop(w: &mut dyn Write, s: &SchedulerSummary, commands_missed: Option<u64>, mode: Mode) {
    out!(
        w,
        "  loop           {:.0} Hz {}, {} cycles, {} missed deadlines{}",
        s.rate_hz,
        s.mode,
        s.cycles,
        s.missed_deadlines,
        if s.interrupted { ", INTERRUPTED" } else { "" }
    );
    out!(
        w,
        "  compute        p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs",
        s.compute.p50_us,
        s.compute.p99_us,
        s.compute.max_us
    );
    out!(
        w,
        "  cycle time     p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs  (sample to sample, through the plant)",
        s.cycle_time.p50_us,
        s.cycle_time.p99_us,
        s.cycle_time.max_us
    );
    if mode == Mode::Realtime {
        let missed =
            commands_missed.map_or(String::new(), |m| format!(", driver missed {m} commands"));
        out!(
            w,
            "  lateness       p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs; stale samples {}{missed}",
            s.lateness.p50_us,
            s.lateness.p99_us,
            s.lateness.max_us,
            s.stale_samples,
        );
    }
}

/// One line per process whose real-time options were used or refused.
fn print_realtime<'a>(w: &mut dyn Write, reports: impl Iterator<Item = &'a RtReport>) {
    for r in reports.filter(|r| r.used()) {
        out!(w, "  real time      {}: {}", r.process, r.describe());
    }
}

/// Controller changes and faults, when there were any.
fn print_changes(w: &mut dyn Write, s: &SchedulerSummary) {
    if s.swaps + s.param_changes + s.refused_changes > 0 {
        out!(
            w,
            "  changes        {} swaps, {} parameter changes, {} refused; request-to-active ≤ {} cycles (mean {:.1}); worst compute {:.1} µs on change cycles vs {:.1} µs ordinary; active at end: {}",
            s.swaps,
            s.param_changes,
            s.refused_changes,
            s.change_latency_cycles_max,
            s.change_latency_cycles_mean,
            s.change_compute.max_us,
            s.compute.max_us,
            s.final_controller
        );
    }
    if let Some((k, m)) = &s.first_fault {
        let n = s.faults;
        let plural = if n == 1 { "" } else { "s" };
        out!(
            w,
            "  FAULT          {n} fault{plural}, first at cycle {k}: {m}"
        );
        out!(
            w,
            "  active at end  {}{}",
            s.final_controller,
            if s.final_faulted {
                " (ENDED FAULTED)"
            } else {
                ""
            }
        );
    }
}

/// Incidents shown in the text summary; `--json` has them all.
const SHOWN_INCIDENTS: usize = 20;

/// Every incident with its cycle, kind and process (the first [`SHOWN_INCIDENTS`]).
fn print_incidents(w: &mut dyn Write, incidents: &[Incident]) {
    if incidents.is_empty() {
        return;
    }
    out!(w, "  incidents      {}", incidents.len());
    for i in incidents.iter().take(SHOWN_INCIDENTS) {
        let kind = serde_json::to_value(i.kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        out!(
            w,
            "    cycle {:<8} {:<17} {}: {}",
            i.cycle,
            kind,
            i.process,
            i.detail
        );
    }
    if incidents.len() > SHOWN_INCIDENTS {
        out!(
            w,
            "    ... and {} more (all in --json)",
            incidents.len() - SHOWN_INCIDENTS
        );
    }
}

/// How the plant moved: backlash and load-side velocity against the model.
/// The plant's metrics: one axis as two lines, several as two lines per axis.
fn print_plant(w: &mut dyn Write, p: &PlantSummary) {
    if !p.axes.is_empty() {
        for (i, a) in p.axes.iter().enumerate() {
            print_axis(w, &format!("axis {i} Δθ"), &format!("axis {i} ω_L"), a);
        }
        return;
    }
    let one = AxisSummary {
        backlash_eps: p.backlash_eps,
        max_abs_dtheta: p.max_abs_dtheta,
        within_backlash: p.within_backlash,
        omega_l_rms_error: p.omega_l_rms_error,
        omega_l_max_error: p.omega_l_max_error,
        omega_model_peak: p.omega_model_peak,
        omega_l_peak: p.omega_l_peak,
    };
    print_axis(w, "backlash", "ω_L vs model", &one);
}

fn print_axis(w: &mut dyn Write, backlash: &str, omega: &str, p: &AxisSummary) {
    out!(
        w,
        "  {backlash:<15}max |Δθ| {:.3} mrad vs ε {:.3} mrad: {}",
        p.max_abs_dtheta * 1e3,
        p.backlash_eps * 1e3,
        if p.within_backlash {
            "stays within"
        } else {
            "LEAVES the backlash"
        }
    );
    let rel = if p.omega_model_peak > 0.0 {
        100.0 * p.omega_l_max_error / p.omega_model_peak
    } else {
        0.0
    };
    out!(
        w,
        "  {omega:<15}RMS error {:.3e} rad/s, max {:.3e} rad/s ({:.2} % of the model's peak {:.3} rad/s)",
        p.omega_l_rms_error,
        p.omega_l_max_error,
        rel,
        p.omega_model_peak
    );
}
