//! What the simulator process reports at the end of a run: the metrics of axis 0 at the top
//! level (as with one axis), and with several axes every axis's in `axes`.

use crate::TraceRow;
use crate::metrics::{Metrics, Point};
use serde::{Deserialize, Serialize};

/// What the plant simulator reports at the end of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantSummary {
    /// Cycles simulated.
    pub cycles: u64,
    /// Substeps per control period (dead-zone checks of the exact integrator).
    pub substeps: u32,
    /// The simulator process's peak resident memory (VmHWM) at the end of the run [KiB]; none
    /// where /proc is not there.
    #[serde(default)]
    pub peak_rss_kib: Option<u64>,
    /// Backlash half-width ε [rad].
    pub backlash_eps: f64,
    /// max |Δθ| over the run [rad].
    pub max_abs_dtheta: f64,
    /// max |Δθ| < ε.
    pub within_backlash: bool,
    /// RMS of ω_L − ω_model [rad/s].
    pub omega_l_rms_error: f64,
    /// max |ω_L − ω_model| [rad/s].
    pub omega_l_max_error: f64,
    /// max |ω_model| [rad/s].
    pub omega_model_peak: f64,
    /// max |ω_L| [rad/s].
    pub omega_l_peak: f64,
    /// Periods in which no fresh command arrived (realtime).
    pub commands_missed: u64,
    /// Stopped by a signal before the end.
    pub interrupted: bool,
    /// The driver's incidents: scheduler lost/back, zero torque by its watchdog.
    #[serde(default)]
    pub incidents: Vec<backdrive_core::incident::Incident>,
    /// The driver's real-time options: requested, applied, refused with the reason.
    #[serde(default)]
    pub realtime: backdrive_core::realtime::RtReport,
    /// How late the simulator's real-time ticks woke against their deadlines (real time
    /// only; the driver's own timer, the floor under the scheduler's lateness).
    #[serde(default)]
    pub tick_lateness: backdrive_core::stats::LatencySummary,
    /// The ticks blocked on a periodic timer (a CPU shared with the scheduler) rather than
    /// `clock_nanosleep` (see the driver report's field of that name).
    #[serde(default)]
    pub periodic_timer: bool,
    /// With several axes, each axis's metrics in joint order (axis 0 repeats the top level);
    /// empty (and not written) for one axis.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axes: Vec<AxisSummary>,
}

/// The metrics of one axis of a multi-axis run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AxisSummary {
    /// Backlash half-width ε of this axis [rad].
    pub backlash_eps: f64,
    /// max |Δθ| [rad].
    pub max_abs_dtheta: f64,
    /// max |Δθ| < ε.
    pub within_backlash: bool,
    /// RMS of ω_L − ω_model [rad/s].
    pub omega_l_rms_error: f64,
    /// max |ω_L − ω_model| [rad/s].
    pub omega_l_max_error: f64,
    /// max |ω_model| [rad/s].
    pub omega_model_peak: f64,
    /// max |ω_L| [rad/s].
    pub omega_l_peak: f64,
}

impl AxisSummary {
    fn of(m: &Metrics, eps: f64) -> Self {
        AxisSummary {
            backlash_eps: eps,
            max_abs_dtheta: m.max_abs_dtheta,
            within_backlash: m.within_backlash,
            omega_l_rms_error: m.omega_l_rms_error,
            omega_l_max_error: m.omega_l_max_error,
            omega_model_peak: m.omega_model_peak,
            omega_l_peak: m.omega_l_peak,
        }
    }
}

/// The summary of the simulator's axes so far (axis 0 at the top level).
pub(crate) fn from_axes(axes: &[crate::axis::Axis]) -> PlantSummary {
    let first = &axes[0];
    let mut s = from_metrics(&first.metrics.finish(), first.eps, first.plant.substeps());
    if axes.len() > 1 {
        s.axes = axes
            .iter()
            .map(|a| AxisSummary::of(&a.metrics.finish(), a.eps))
            .collect();
    }
    s
}

impl From<&TraceRow> for Point {
    fn from(r: &TraceRow) -> Self {
        Point {
            t: r.t,
            dtheta: r.dtheta,
            omega_l: r.omega_l,
            omega_model: r.omega_model,
            shaft_torque: r.shaft_torque,
            d_l: r.d_l,
            d_hat: r.d_hat,
        }
    }
}

/// The summary of trace `rows` for backlash half-width `eps` (see [`Metrics`]).
pub fn summarize(rows: &[TraceRow], eps: f64, substeps: u32) -> PlantSummary {
    let m = Metrics::of(rows.iter().map(Point::from), eps);
    from_metrics(&m, eps, substeps)
}

/// The summary of a run whose rows gave metrics `m` (one row per cycle).
pub fn from_metrics(m: &Metrics, eps: f64, substeps: u32) -> PlantSummary {
    PlantSummary {
        cycles: m.rows as u64,
        substeps,
        peak_rss_kib: None,
        backlash_eps: eps,
        max_abs_dtheta: m.max_abs_dtheta,
        within_backlash: m.within_backlash,
        omega_l_rms_error: m.omega_l_rms_error,
        omega_l_max_error: m.omega_l_max_error,
        omega_model_peak: m.omega_model_peak,
        omega_l_peak: m.omega_l_peak,
        commands_missed: 0,
        interrupted: false,
        incidents: Vec::new(),
        realtime: Default::default(),
        tick_lateness: Default::default(),
        periodic_timer: false,
        axes: Vec::new(),
    }
}

/// This process's peak resident set size (VmHWM in /proc/self/status) [KiB].
pub fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    vm_hwm_kib(&status)
}

fn vm_hwm_kib(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line["VmHWM:".len()..]
        .trim()
        .strip_suffix("kB")?
        .trim()
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_rss_is_read_from_the_status_line() {
        let status = "Name:\tx\nVmPeak:\t  9000 kB\nVmHWM:\t    1234 kB\nVmRSS:\t 1000 kB\n";
        assert_eq!(vm_hwm_kib(status), Some(1234));
        assert_eq!(vm_hwm_kib("VmRSS:\t 1000 kB\n"), None);
        // This process has touched memory, so a Linux /proc gives a positive peak.
        assert!(peak_rss_kib().is_some_and(|k| k > 0));
    }
}
