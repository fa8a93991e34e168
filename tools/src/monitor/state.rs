//! The monitor's model: what the bench has told so far, in fixed-size ring buffers, and the
//! figures derived from it. Fed by [`super::source`] (or by tests), read by [`super::draw`].

use super::ring::Ring;
use crate::cmd::bench::dist::Dist;
use backdrive_core::control::{Event, EventRecord, Listing, Status};
use backdrive_core::sample::{
    GroundTruth, LoopStats, MAX_JOINTS, SENSOR_LAST, STATS_MISSED, SensorSample,
};

/// Most points one plotted series keeps; above `rate × window` every n-th cycle is kept.
pub const MAX_POINTS: usize = 1 << 15;
/// Most cycles of loop statistics kept for the percentiles.
pub const MAX_STATS: usize = 1 << 17;
/// Events kept for the events panel.
pub const MAX_EVENTS: usize = 256;
/// Failed status requests in a row after which the bench counts as gone.
pub const STATUS_FAILURES_TO_END: u32 = 3;

/// One line of the events panel.
#[derive(Debug, Clone, PartialEq)]
pub struct EventLine {
    /// Sequence number since the monitor started (1, 2, …).
    pub seq: u64,
    /// Cycle it took effect (or was refused); none for an event that did not decode.
    pub cycle: Option<u64>,
    /// Text: kind and detail.
    pub text: String,
}

/// One joint's plotted series against plant time.
#[derive(Debug)]
struct JointPlots {
    /// Δθ = θ_M − θ_L [s, rad].
    dtheta: Ring<(f64, f64)>,
    /// ω_L and the model's ω [s, rad/s] (ground truth only).
    omega_l: Ring<(f64, f64)>,
    omega_model: Ring<(f64, f64)>,
}

/// Everything the monitor shows, fed by samples, events and status answers.
#[derive(Debug)]
pub struct MonitorState {
    /// The bench's instance.
    pub instance: String,
    /// Plot window [s].
    pub window_s: f64,
    /// Every `stride`-th cycle goes into the plots.
    stride: u64,
    /// The latest status answer.
    pub status: Option<Status>,
    /// The latest plug-in listing.
    pub listing: Option<Listing>,
    /// Each axis' backlash half-width ε [rad], from the bench's resolved config (status
    /// `driver`); empty until known.
    eps: Vec<f64>,
    /// Joints of the bench (the status's, or the most a sample carried).
    pub joints: usize,
    /// The joint the plots show (`--joint`, the joint keys).
    pub joint: usize,
    /// Per joint: Δθ, ω_L and the model's ω.
    plots: Vec<JointPlots>,
    /// Whether Δθ comes from ground truth (true states) rather than the encoders.
    pub dtheta_from_truth: bool,
    /// Loop statistics of the latest cycles.
    stats: Ring<LoopStats>,
    /// Events since the monitor started.
    events: Ring<EventLine>,
    /// Events received.
    pub events_seen: u64,
    /// Sensor samples received.
    pub samples: u64,
    /// Sensor cycles never received (lost to the monitor's full buffer, or skipped upstream).
    pub samples_missed: u64,
    last_sensor_cycle: Option<u64>,
    /// Plant time of the newest sample [s].
    pub t_last: f64,
    /// Why the monitor considers the bench ended, once it does.
    pub ended: Option<String>,
    status_failures: u32,
}

impl MonitorState {
    /// An empty state for a bench at `rate_hz`, plotting the last `window_s` seconds.
    pub fn new(instance: &str, window_s: f64, rate_hz: f64) -> Self {
        let per_window = (window_s.max(0.0) * rate_hz.max(1.0)).ceil().max(1.0) as usize;
        let stride = per_window.div_ceil(MAX_POINTS).max(1) as u64;
        let points = per_window.div_ceil(stride as usize) + 1;
        Self {
            instance: instance.to_string(),
            window_s,
            stride,
            status: None,
            listing: None,
            eps: Vec::new(),
            joints: 1,
            joint: 0,
            plots: (0..MAX_JOINTS)
                .map(|_| JointPlots {
                    dtheta: Ring::new(points),
                    omega_l: Ring::new(points),
                    omega_model: Ring::new(points),
                })
                .collect(),
            dtheta_from_truth: false,
            stats: Ring::new(per_window.min(MAX_STATS)),
            events: Ring::new(MAX_EVENTS),
            events_seen: 0,
            samples: 0,
            samples_missed: 0,
            last_sensor_cycle: None,
            t_last: 0.0,
            ended: None,
            status_failures: 0,
        }
    }

    /// A sensor sample: Δθ from the encoders (until ground truth arrives), loss, the end.
    pub fn on_sensor(&mut self, s: &SensorSample) {
        self.samples += 1;
        if let Some(prev) = self.last_sensor_cycle
            && s.cycle > prev + 1
        {
            self.samples_missed += s.cycle - prev - 1;
        }
        self.last_sensor_cycle = Some(s.cycle);
        self.t_last = self.t_last.max(s.time);
        let n = (s.joint_count as usize).min(MAX_JOINTS);
        self.joints = self.joints.max(n);
        if !self.dtheta_from_truth && s.cycle.is_multiple_of(self.stride) {
            for (p, j) in self.plots.iter_mut().zip(&s.joints[..n]) {
                p.dtheta.push((s.time, j.motor_angle - j.load_angle));
            }
        }
        if s.status & SENSOR_LAST != 0 {
            self.end(format!("the run finished (last sample, cycle {})", s.cycle));
        }
    }

    /// Ground truth: the true Δθ, ω_L and the model's ω.
    pub fn on_truth(&mut self, g: &GroundTruth) {
        if g.joint_count == 0 {
            return;
        }
        if !self.dtheta_from_truth {
            // The encoders' Δθ is quantised; once the true one is there, plot only it.
            self.plots.iter_mut().for_each(|p| p.dtheta.clear());
            self.dtheta_from_truth = true;
        }
        let n = (g.joint_count as usize).min(MAX_JOINTS);
        self.joints = self.joints.max(n);
        self.t_last = self.t_last.max(g.time);
        if !g.cycle.is_multiple_of(self.stride) {
            return;
        }
        for (p, j) in self.plots.iter_mut().zip(&g.joints[..n]) {
            p.dtheta.push((g.time, j.theta_m - j.theta_l));
            p.omega_l.push((g.time, j.omega_l));
            p.omega_model.push((g.time, j.omega_model));
        }
    }

    /// One cycle's loop statistics.
    pub fn on_stats(&mut self, s: &LoopStats) {
        self.stats.push(*s);
    }

    /// An event, or why it did not decode.
    pub fn on_event(&mut self, e: Result<EventRecord, String>) {
        self.events_seen += 1;
        let (cycle, text) = match e {
            Ok(r) => (Some(r.cycle), event_text(&r.event)),
            Err(why) => (None, format!("undecodable event: {why}")),
        };
        self.events.push(EventLine {
            seq: self.events_seen,
            cycle,
            text,
        });
    }

    /// A status answer: controller, counters, the joint count and each axis' ε.
    pub fn on_status(&mut self, s: Status) {
        self.status_failures = 0;
        let eps = crate::paper::axes::eps_per_axis(&s.driver);
        if !eps.is_empty() {
            self.eps = eps;
        }
        self.joints = self.joints.max((s.joints as usize).min(MAX_JOINTS));
        self.status = Some(s);
    }

    /// Shows joint `j` in the plots; false (and nothing changes) if the bench has no such
    /// joint.
    pub fn select_joint(&mut self, j: usize) -> bool {
        let ok = j < self.joints;
        if ok {
            self.joint = j;
        }
        ok
    }

    /// Shows the next joint (after the last, joint 0).
    pub fn next_joint(&mut self) {
        self.joint = (self.joint + 1) % self.joints.max(1);
    }

    /// Joint `j`'s backlash half-width ε [rad], if the bench told it.
    pub fn eps(&self, j: usize) -> Option<f64> {
        self.eps.get(j).copied()
    }

    /// A plug-in listing.
    pub fn on_listing(&mut self, l: Listing) {
        self.listing = Some(l);
    }

    /// A status request that failed; after [`STATUS_FAILURES_TO_END`] in a row the bench is
    /// taken as gone.
    pub fn on_status_failed(&mut self, why: &str) {
        self.status_failures += 1;
        if self.status_failures >= STATUS_FAILURES_TO_END {
            self.end(format!("the bench stopped answering ({why})"));
        }
    }

    /// Marks the bench ended (the first reason stays).
    pub fn end(&mut self, why: String) {
        self.ended.get_or_insert(why);
    }

    /// Joint `j`'s Δθ points [s, rad], oldest first.
    pub fn dtheta(&self, j: usize) -> impl DoubleEndedIterator<Item = &(f64, f64)> + Clone {
        self.plots[j.min(MAX_JOINTS - 1)].dtheta.iter()
    }

    /// Joint `j`'s ω_L points [s, rad/s], oldest first.
    pub fn omega_l(&self, j: usize) -> impl DoubleEndedIterator<Item = &(f64, f64)> + Clone {
        self.plots[j.min(MAX_JOINTS - 1)].omega_l.iter()
    }

    /// Joint `j`'s model ω points [s, rad/s], oldest first.
    pub fn omega_model(&self, j: usize) -> impl DoubleEndedIterator<Item = &(f64, f64)> + Clone {
        self.plots[j.min(MAX_JOINTS - 1)].omega_model.iter()
    }

    /// Events, oldest first.
    pub fn events(&self) -> impl DoubleEndedIterator<Item = &EventLine> + Clone {
        self.events.iter()
    }

    /// Joint `j`'s largest |Δθ| in the window [rad].
    pub fn max_abs_dtheta(&self, j: usize) -> f64 {
        self.dtheta(j).fold(0.0, |m, p| m.max(p.1.abs()))
    }

    /// Cycles of loop statistics the percentiles cover.
    pub fn stats_cycles(&self) -> usize {
        self.stats.len()
    }

    /// Lateness against the ideal grid over the kept cycles [µs] (zero in lockstep).
    pub fn lateness_us(&self) -> Dist {
        self.dist_us(|s| s.lateness_ns)
    }

    /// Compute time (sample to command) over the kept cycles [µs].
    pub fn compute_us(&self) -> Dist {
        self.dist_us(|s| s.compute_ns)
    }

    /// The distribution of one nanosecond field of the kept cycles, in µs.
    fn dist_us(&self, field: impl Fn(&LoopStats) -> u64) -> Dist {
        let mut v: Vec<f64> = self.stats.iter().map(|s| field(s) as f64 / 1e3).collect();
        Dist::from_values(&mut v)
    }

    /// Missed deadlines among the kept cycles.
    pub fn window_misses(&self) -> usize {
        self.stats
            .iter()
            .filter(|s| s.flags & STATS_MISSED != 0)
            .count()
    }

    /// Cycles per wall-clock second over the kept cycles (needs two of them).
    pub fn loop_rate_hz(&self) -> Option<f64> {
        let (a, b) = (self.stats.iter().next()?, self.stats.last()?);
        let dt = b.t_start_ns.checked_sub(a.t_start_ns)? as f64 / 1e9;
        (b.cycle > a.cycle && dt > 0.0).then(|| (b.cycle - a.cycle) as f64 / dt)
    }
}

/// The events panel's text of `e`.
fn event_text(e: &Event) -> String {
    match e {
        Event::Switch { plugin, params, .. } => format!("switch to {plugin} {params}"),
        Event::Set { plugin, params, .. } => format!("set {plugin} {params}"),
        Event::Refused { reason } => format!("refused: {reason}"),
        Event::Fault { error, fallback } => {
            let then = if *fallback {
                "fallback took over"
            } else {
                "zero torque"
            };
            format!("fault: {error} ({then})")
        }
    }
}
