//! The loop's time grid and its lateness, compute and cycle-time statistics.
//!
//! Real-time path: `arrive`/`finish`-style updates only touch fixed histograms (prefaulted
//! before the first sample); nothing here allocates or locks.

use crate::clock;
use crate::config::Mode;
use crate::stats::{Histogram, SchedulerSummary};

/// Time grid, lateness and compute-time statistics of the loop.
pub(super) struct Timing {
    pub(super) period_ns: u64,
    pub(super) anchor: u64,
    /// Scheduler cycle at which the current driver's numbering starts (its cycle 0).
    pub(super) epoch: u64,
    /// A sample from the current driver's clock (past its handshake) has arrived.
    pub(super) clocked: bool,
    pub(super) first: u64,
    pub(super) prev: u64,
    /// Cycles seen by this process.
    pub(super) arrivals: u64,
    pub(super) compute: Histogram,
    pub(super) change_compute: Histogram,
    pub(super) lateness: Histogram,
    pub(super) cycle_time: Histogram,
}

impl Timing {
    pub(super) fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            anchor: 0,
            epoch: 0,
            clocked: false,
            first: 0,
            prev: 0,
            arrivals: 0,
            compute: Histogram::new(),
            change_compute: Histogram::new(),
            lateness: Histogram::new(),
            cycle_time: Histogram::new(),
        }
    }

    /// Notes the arrival of sample `k` at `t_start`.
    pub(super) fn arrive(&mut self, k: u64, t_start: u64, first: bool) {
        // The ideal grid is anchored at the earliest arrival seen (cycle 0 is the handshake and
        // arrives before the driver's clock starts, so it does not count); a restarted driver
        // has a clock of its own, so the grid starts again. The first clocked sample re-anchors
        // whatever its cycle: when cycle 1 itself was skipped as stale, keeping the handshake's
        // anchor would count the start-up gap as lateness for the whole run.
        let ideal_zero = t_start.saturating_sub(k * self.period_ns);
        let e = self.epoch;
        let clocked = k > e;
        if (clocked && (!self.clocked || ideal_zero < self.anchor)) || first {
            self.anchor = ideal_zero;
        }
        self.clocked |= clocked;
        if first {
            self.first = t_start;
        } else if self.arrivals > 1 {
            // Not the interval after the first sample: it holds both sides' set-up after the
            // handshake (real-time options, pre-faulting), not a round trip.
            self.cycle_time.record(t_start - self.prev);
        }
        self.arrivals += 1;
        self.prev = t_start;
    }

    /// Records cycle `k` (`t_start` to `t_end`); returns its lateness and whether it missed
    /// its deadline.
    pub(super) fn finish(
        &mut self,
        mode: Mode,
        k: u64,
        t_start: u64,
        t_end: u64,
        change: bool,
    ) -> (u64, bool) {
        let dt = t_end - t_start;
        if change {
            self.change_compute.record(dt);
        } else {
            self.compute.record(dt);
        }
        match mode {
            Mode::Lockstep => (0, dt > self.period_ns),
            Mode::Realtime => {
                let ideal = self.anchor + k * self.period_ns;
                let late = t_start.saturating_sub(ideal);
                self.lateness.record(late);
                (late, t_end > ideal + self.period_ns)
            }
        }
    }

    pub(super) fn prefault(&mut self) {
        let t = self;
        for h in [
            &mut t.compute,
            &mut t.change_compute,
            &mut t.lateness,
            &mut t.cycle_time,
        ] {
            h.prefault();
        }
    }

    pub(super) fn summarise(&self, s: &mut SchedulerSummary) {
        s.wall_s = (clock::now_ns() - self.first) as f64 * 1e-9;
        s.compute = self.compute.summary();
        s.change_compute = self.change_compute.summary();
        s.lateness = self.lateness.summary();
        s.lateness_counts = (s.lateness.count > 0).then(|| self.lateness.counts());
        s.cycle_time = self.cycle_time.summary();
        s.cycle_time_counts = (s.cycle_time.count > 0).then(|| self.cycle_time.counts());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycle_time_leaves_out_the_interval_after_the_handshake() {
        let mut t = Timing::new(100_000);
        // Handshake at 0, cycle 1 after 3 ms of set-up, then round trips of 2 µs.
        for (k, at) in [(0, 0), (1, 3_000_000), (2, 3_002_000), (3, 3_004_000)] {
            t.arrive(k, at, k == 0);
        }
        let s = t.cycle_time.summary();
        assert_eq!(s.count, 2);
        approx::assert_relative_eq!(s.max_us, 2.0);
    }
}
