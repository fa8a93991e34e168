//! The scheduler's watchdog on its driver: when the driver counts as lost, and how the loop
//! re-synchronises with a driver that comes back (the same one after a stall, or a restarted
//! one whose cycles start again at 0).
//!
//! * real time: no fresh sample for `watchdog.sample_periods` periods → `driver_lost` (the
//!   transport keeps short deadlines by polling, see `transport::PRECISE_BELOW`; on a VM
//!   with millisecond host stalls a healthy run sees a few losses and returns, each reported);
//! * lockstep: the driver's process is gone (iceoryx2 node registry), checked every
//!   [`LOCKSTEP_CHECK`] while the sample is overdue, so a dead driver is found within
//!   about 100 ms and never only after the start-up timeout.
//!
//! While lost the controller is held (not stepped, nothing published). The first sample of a
//! driver that comes back is `driver_back`; its cycles are mapped onto the scheduler's own
//! continuous numbering (`offset`). Real-time path: no allocation (incidents are kept raw in
//! room reserved up front; the one allocating call, the node listing, runs only when the
//! driver is already overdue).

use crate::config::{Experiment, Mode};
use crate::incident::{Incident, IncidentKind};
use std::time::Duration;

/// Lockstep: how often an overdue driver's process is checked.
pub const LOCKSTEP_CHECK: Duration = Duration::from_millis(40);

/// Real time: longest wait for a driver's first clocked sample after its handshake before it
/// is declared lost.
pub const FIRST_TICK_GRACE: Duration = Duration::from_secs(1);

/// Loss and return events kept per run (later ones are counted and reported as one
/// `incidents_dropped` incident). Preallocated, so the loop never allocates for them: on a
/// noisy VM at 10 kHz a spurious loss per host stall adds up to several hundred a minute.
const MAX_EVENTS: usize = 8192;

/// The state of the scheduler's watchdog on the driver.
pub(super) struct DriverWatch {
    mode: Mode,
    period: Duration,
    sample_periods: u32,
    /// The driver counts as lost since this instant (monotonic ns), if it does.
    lost_since: Option<u64>,
    /// Scheduler cycle = driver cycle + offset (0 until a restarted driver is served).
    pub(super) offset: u64,
    events: Vec<(u64, IncidentKind, u64)>,
    pub(super) dropped: u64,
}

impl DriverWatch {
    pub(super) fn new(exp: &Experiment) -> Self {
        Self {
            mode: exp.mode,
            period: Duration::from_secs_f64(exp.period_s()),
            sample_periods: exp.watchdog.sample_periods,
            lost_since: None,
            offset: 0,
            events: Vec::with_capacity(MAX_EVENTS),
            dropped: 0,
        }
    }

    /// Whether the driver counts as lost.
    pub(super) fn lost(&self) -> bool {
        self.lost_since.is_some()
    }

    /// How long to wait for the next sample before checking on the driver.
    pub(super) fn slice(&self) -> Duration {
        match (self.mode, self.lost()) {
            (Mode::Realtime, false) => self.period * self.sample_periods,
            (Mode::Lockstep, _) => LOCKSTEP_CHECK,
            (Mode::Realtime, true) => Duration::from_millis(20),
        }
    }

    /// [`Self::slice`] before the current driver's first clocked sample: in real time its
    /// clock starts only after its handshake and its real-time set-up (`mlockall` faults the
    /// process in, milliseconds; see `realtime.rs`), which is no stall.
    pub(super) fn slice_until_clocked(&self) -> Duration {
        match (self.mode, self.lost()) {
            (Mode::Realtime, false) => FIRST_TICK_GRACE.max(self.slice()),
            _ => self.slice(),
        }
    }

    /// Declares the driver lost after scheduler cycle `last` at `now` (monotonic ns), `waited`
    /// ns after that cycle's sample arrived (reported, so detection time is checkable).
    pub(super) fn declare_lost(&mut self, last: u64, now: u64, waited: u64) {
        if self.lost_since.is_none() {
            self.lost_since = Some(now);
            self.event(last, IncidentKind::DriverLost, waited);
        }
    }

    /// Nanoseconds the driver has been lost at `now`.
    pub(super) fn lost_for(&self, now: u64) -> u64 {
        self.lost_since.map_or(0, |t| now.saturating_sub(t))
    }

    /// A sample with driver cycle `driver_cycle` arrived while lost, after scheduler cycle
    /// `last`: maps the driver's numbering onto ours and notes `driver_back`. Returns the
    /// scheduler cycle of the sample.
    pub(super) fn back(&mut self, driver_cycle: u64, last: u64) -> u64 {
        self.lost_since = None;
        let restarted = driver_cycle + self.offset <= last;
        if restarted {
            // A restarted driver counts from 0 again: continue right after our last cycle.
            self.offset = last + 1 - driver_cycle;
        }
        let k = driver_cycle + self.offset;
        self.event(
            k,
            IncidentKind::DriverBack,
            driver_cycle << 1 | u64::from(restarted),
        );
        k
    }

    fn event(&mut self, cycle: u64, kind: IncidentKind, extra: u64) {
        if self.events.len() < self.events.capacity() {
            self.events.push((cycle, kind, extra));
        } else {
            self.dropped += 1;
        }
    }

    /// The incidents, with their texts (after the loop).
    pub(super) fn incidents(&self) -> Vec<Incident> {
        let process = super::control_thread::SCHEDULER;
        let periods = self.sample_periods;
        self.events
            .iter()
            .map(|&(cycle, kind, extra)| {
                let waited_periods = extra as f64 * 1e-9 / self.period.as_secs_f64();
                let waited_ms = extra as f64 * 1e-6;
                let detail = match (kind, self.mode) {
                    (IncidentKind::DriverLost, Mode::Realtime) => format!(
                        "no fresh sample for {periods} periods after cycle {cycle} (declared {waited_periods:.2} periods after it); controller held"
                    ),
                    (IncidentKind::DriverLost, Mode::Lockstep) => format!(
                        "the driver's process is gone (last sample: cycle {cycle}; declared {waited_ms:.1} ms after it); controller held"
                    ),
                    _ if extra & 1 == 1 => format!(
                        "a new driver is publishing (its cycle {}); controller restarted bumplessly from its samples",
                        extra >> 1
                    ),
                    _ => format!(
                        "samples again from driver cycle {}; controller continues",
                        extra >> 1
                    ),
                };
                Incident::new(cycle, kind, process, detail)
            })
            .chain((self.dropped > 0).then(|| {
                let cycle = self.events.last().map_or(0, |e| e.0);
                Incident::new(
                    cycle,
                    IncidentKind::IncidentsDropped,
                    process,
                    format!(
                        "{} later driver loss/return events were not kept (at most {MAX_EVENTS} per run)",
                        self.dropped
                    ),
                )
            }))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exp(mode: &str) -> Experiment {
        let text = format!(
            "(rate_hz: 1000.0, mode: {mode}, duration_s: 1.0, controller: (plugin: \"none\"))"
        );
        Experiment::from_ron_str(&text, "t.ron").unwrap()
    }

    #[test]
    fn events_beyond_the_buffer_are_counted_and_reported_not_lost_silently() {
        let mut w = DriverWatch::new(&exp("Realtime"));
        let pairs = MAX_EVENTS / 2 + 10;
        for k in 0..pairs as u64 {
            w.declare_lost(10 * k, 0, 2_000_000);
            w.back(10 * k + 1, 10 * k);
        }
        let inc = w.incidents();
        assert_eq!(inc.len(), MAX_EVENTS + 1);
        let last = inc.last().unwrap();
        assert_eq!(last.kind, IncidentKind::IncidentsDropped);
        assert!(last.detail.starts_with("20 later"), "{}", last.detail);
    }

    #[test]
    fn realtime_waits_the_configured_periods_lockstep_checks_often() {
        let rt = DriverWatch::new(&exp("Realtime"));
        assert_eq!(rt.slice(), Duration::from_millis(2));
        let ls = DriverWatch::new(&exp("Lockstep"));
        assert_eq!(ls.slice(), LOCKSTEP_CHECK);
        // Until the driver's clock runs, its start-up (real-time set-up) is no loss.
        assert_eq!(rt.slice_until_clocked(), FIRST_TICK_GRACE);
        assert_eq!(ls.slice_until_clocked(), LOCKSTEP_CHECK);
    }

    #[test]
    fn a_restarted_driver_continues_our_numbering_a_resumed_one_keeps_it() {
        let mut w = DriverWatch::new(&exp("Realtime"));
        w.declare_lost(499, 1_000, 2_100_000);
        w.declare_lost(499, 2_000, 0); // once only
        assert!(w.lost());
        assert_eq!(w.lost_for(5_000), 4_000);
        // Restarted driver: its cycle 0 becomes our 500, its 7 our 507.
        assert_eq!(w.back(0, 499), 500);
        assert!(!w.lost());
        assert_eq!(7 + w.offset, 507);
        // Lost again, and the same driver resumes after a stall: numbering unchanged.
        w.declare_lost(600, 9_000, 0);
        assert_eq!(w.back(101, 600), 601);
        let inc = w.incidents();
        assert!(
            inc[0].detail.contains("declared 2.10 periods"),
            "{}",
            inc[0].detail
        );
        assert!(inc[1].detail.contains("new driver"), "{}", inc[1].detail);
        assert!(inc[3].detail.contains("continues"), "{}", inc[3].detail);
        let kinds: Vec<_> = inc.iter().map(|i| (i.cycle, i.kind)).collect();
        assert_eq!(
            kinds,
            [
                (499, IncidentKind::DriverLost),
                (500, IncidentKind::DriverBack),
                (600, IncidentKind::DriverLost),
                (601, IncidentKind::DriverBack),
            ]
        );
    }
}
