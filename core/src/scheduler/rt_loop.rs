//! The real-time loop: moves samples in and out of the transport, keeps the clock and the
//! statistics, and leaves everything else to [`CycleLogic`].
//!
//! The loop is triggered by the driver's samples (the driver's clock is the bench's clock, as
//! with a fieldbus master); in real-time mode it keeps an ideal time grid anchored at the first
//! sample and measures lateness and deadlines against it.
//!
//! Real-time path: from the second cycle to the end, no allocation, no locks, no logging, no
//! syscalls but the transport and the clock (the binary counts allocations, `rt_allocations`,
//! from there). The first sample is the handshake: before its command the loop applies the
//! real-time options (`after_handshake`: scheduling and memory syscalls, the report's text),
//! while the driver's clock waits for that command. Two lockstep-only waits are the
//! exceptions, neither reached in real time: the recorder pace (`pace`) sleeps, and an
//! overdue driver's node listing blocks on its [`crate::rtcheck::Offload`] helper.

use super::Resume;
use super::SchedulerError;
use super::cycle::{CycleLogic, CycleOutcome};
use super::handoff::RtController;
use super::handoff::{Handoff, LiveStatus};
use super::liveness::DriverWatch;
use super::pace::Pace;
use super::timing::Timing;
use crate::clock;
use crate::config::{Experiment, Mode, RtRole};
use crate::realtime::CLOCK_SPIN_NS;
use crate::sample::{
    ActuatorCommand, COMMAND_LAST, LoopStats, SENSOR_LAST, STATS_CHANGE, STATS_FAULT, STATS_MISSED,
    SensorSample,
};
use crate::stats::SchedulerSummary;
use crate::transport::{Ipc, Names, Optional, Received, SchedulerPorts, TransportError, node};
use iceoryx2::node::Node;
use iceoryx2::sample::Sample;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// The loop's ports, state and statistics.
struct Loop<'a> {
    exp: &'a Experiment,
    instance: &'a str,
    live: &'a LiveStatus,
    /// The driver's first sample, received while the controller loaded.
    first: Option<Sample<Ipc, SensorSample, ()>>,
    io: SchedulerPorts,
    /// CPUs `place_lockstep` put this thread on (reported after the handshake).
    placed: Vec<usize>,
    /// One message per cycle while anyone (the recorder) subscribes; nothing otherwise.
    stats: Optional<LoopStats>,
    /// A graph's signals (none for a single controller or a graph without any).
    signals: Option<super::signals_out::SignalsOut>,
    pace: Pace,
    timing: Timing,
    watch: DriverWatch,
    // Lockstep: the driver's iceoryx2 node ids, to tell its death from a replacement; `None`
    // until the driver first falls silent.
    driver_ids: Option<Vec<u128>>,
    /// Lists the driver's nodes off the loop thread (it allocates): see `rtcheck::Offload`.
    nodes: NodeLister,
    /// This scheduler replaces one that died: its first sample is mid-run.
    resumed: bool,
    summary: SchedulerSummary,
    // Dropped after the ports above.
    _node: Node<Ipc>,
}

/// The loop's node and ports. Opened on the loop's own thread (iceoryx2 ports are not
/// `Send`) while another thread loads the controller: the two take milliseconds each at
/// start-up, and the run waits for both.
pub(super) struct LoopPorts {
    /// The driver's first sample, taken while the controller loaded (see `await_driver`).
    first: Option<Sample<Ipc, SensorSample, ()>>,
    io: SchedulerPorts,
    stats: Optional<LoopStats>,
    pace: Pace,
    node: Node<Ipc>,
    /// CPUs the loop thread was placed on before its ports opened (`place_lockstep`).
    placed: Vec<usize>,
}

impl LoopPorts {
    /// Creates the scheduler's node and its loop ports for `instance`.
    pub(super) fn open(exp: &Experiment, instance: &str) -> Result<Self, SchedulerError> {
        let placed = crate::realtime::place_lockstep(exp, RtRole::Scheduler);
        let names = Names::new(instance);
        let node = node(&format!("backdrive-scheduler-{instance}"))?;
        Ok(Self {
            first: None,
            io: SchedulerPorts::open(&node, &names, exp.wait)?,
            stats: Optional::new(&node, &names.service("loop_stats"))?,
            pace: Pace::open(&node, &names)?,
            node,
            placed,
        })
    }

    /// Waits on the loop's own sensor subscriber for the driver's first sample and keeps it
    /// for the loop's first cycle; returns its joint count (1 without a sample: see
    /// [`super::cache::first_sample`]).
    pub(super) fn await_driver(
        &mut self,
        exp: &Experiment,
        instance: &str,
        give_up: &std::sync::atomic::AtomicBool,
    ) -> Result<u32, SchedulerError> {
        self.first = super::cache::first_sample(&self.io.sensor, exp, instance, give_up)?;
        Ok(self.first.as_ref().map_or(1, |s| s.joint_count))
    }
}

/// Runs the loop of `instance` on `ports` until the last cycle, a signal, or a lost driver; a
/// `resume`d loop joins a running driver (see [`Resume`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn rt_loop(
    exp: &Experiment,
    instance: &str,
    ports: LoopPorts,
    (ctrl, fallback): (RtController, Option<RtController>),
    handoff: &Handoff,
    live: &LiveStatus,
    file: &Path,
    resume: Option<Resume>,
) -> Result<SchedulerSummary, SchedulerError> {
    let LoopPorts {
        first,
        io,
        stats,
        pace,
        node,
        placed,
    } = ports;
    let signals = super::signals_out::SignalsOut::open(&node, instance, exp, &ctrl)?;
    let mut lp = Loop {
        exp,
        instance,
        live,
        first,
        io,
        placed,
        stats,
        signals,
        pace,
        _node: node,
        timing: Timing::new((exp.period_s() * 1e9).round() as u64),
        watch: DriverWatch::new(exp),
        driver_ids: None,
        nodes: node_lister(instance)?,
        resumed: resume.is_some(),
        summary: SchedulerSummary {
            rate_hz: exp.rate_hz,
            mode: format!("{:?}", exp.mode),
            controller: ctrl.plugin().name().to_string(),
            controller_path: file.display().to_string(),
            ..Default::default()
        },
    };
    if let Some(r) = resume {
        // The running driver's cycle 0 is this scheduler cycle: continue the run's numbering.
        lp.watch.offset = r.offset;
        lp.timing.epoch = r.offset;
    }
    crate::clock::mark("loop ports open");
    let mut logic = CycleLogic::new(handoff, ctrl, fallback, exp.blend_cycles)
        .with_policy(super::fault::FaultPolicy::of(&exp.faults));
    let r = lp.run(&mut logic);
    // No outcome comes after the last cycle: the control thread may wind down (its node and
    // ports) while this one tears down its own.
    live.finish();
    crate::clock::mark("loop over");
    crate::rtcheck::leave();
    r?;
    let mut summary = lp.summary;
    summary.incidents.extend(lp.watch.incidents());
    summary.rt_allocations = crate::rtcheck::count();
    summary.rt_pooled_allocations = crate::rtcheck::pooled();
    lp.timing.summarise(&mut summary);
    if let Some(a) = logic.active() {
        summary.final_controller = a.plugin().name().to_string();
    }
    // Controllers and a scheduled change that never came due are freed here, off the loop.
    drop(logic);
    Ok(summary)
}

type NodeLister = crate::rtcheck::Offload<Result<Vec<u128>, TransportError>>;

/// The helper thread that lists `instance`'s driver nodes for the loop.
fn node_lister(instance: &str) -> Result<NodeLister, TransportError> {
    let inst = instance.to_string();
    NodeLister::spawn("backdrive-nodes", move || {
        crate::transport::driver_nodes(&inst)
    })
    .map_err(|e| TransportError::Service {
        service: Names::new(instance).service(""),
        message: format!("cannot start the node-listing thread: {e}"),
    })
}

impl Loop<'_> {
    /// The loop itself. Real-time path: no allocation, no locks, no logging.
    fn run(&mut self, logic: &mut CycleLogic<'_, RtController>) -> Result<(), SchedulerError> {
        let (exp, live) = (self.exp, self.live);
        let n = exp.cycles();
        let mut last_cycle: Option<u64> = None;
        let mut cmd = ActuatorCommand::default();
        loop {
            self.pace.wait(exp.mode, last_cycle, &mut self.summary);
            let Some(sample) = self.receive(last_cycle)? else {
                self.summary.interrupted = true;
                return Ok(());
            };
            if last_cycle.is_none() {
                self.after_handshake();
            }
            let t_start = clock::now_ns();
            let mut s: &SensorSample = &sample;
            // A driver back after a hiccup continues its numbering and the controller simply
            // sees skipped cycles; a restarted one is a new plant: restart the controller.
            let mut restarted = false;
            if self.watch.lost()
                && let Some(l) = last_cycle
            {
                let before = self.watch.offset;
                self.watch.back(s.cycle, l);
                restarted = self.watch.offset != before;
            }
            // A restarted driver counts from 0: the logic sees our continuous numbering (a
            // copy on the stack), the command answers the driver's own cycle.
            let mapped;
            if self.watch.offset != 0 {
                let mut m = *s;
                m.cycle += self.watch.offset;
                m.time += self.watch.offset as f64 * exp.period_s();
                mapped = m;
                s = &mapped;
            }
            // A restarted driver, or the first sample of a restarted scheduler: the
            // controller starts from the plant's state now (history, `start`), so nothing is
            // differentiated across the jump.
            if restarted || (self.resumed && last_cycle.is_none()) {
                logic.resume(s);
            }
            if restarted {
                self.timing.epoch = self.watch.offset;
                self.timing.clocked = false;
            }
            if exp.mode == Mode::Lockstep && (last_cycle.is_none() || restarted) {
                // At the first sample (before the steady state) and after a restart only.
                // Listed when the driver first falls silent (`driver_gone`), not here: the
                // listing took 1–4 ms of the first cycle, and on a helper thread it competed
                // with the two spinning loops for the machine's CPUs.
                self.driver_ids = None;
            }
            let k = s.cycle;
            self.timing.arrive(k, t_start, last_cycle.is_none());
            let skipped = last_cycle.map_or(0, |l| (k - l).saturating_sub(1));
            if exp.mode == Mode::Realtime {
                self.summary.stale_samples += skipped;
                self.summary.missed_deadlines += skipped;
            }
            let last = s.status & SENSOR_LAST != 0 || k + 1 >= n;

            let outcome = logic.cycle(s, &mut cmd);
            cmd.cycle -= self.watch.offset;
            if last {
                cmd.status |= COMMAND_LAST;
            }
            self.io.command.publish(cmd)?;
            if let Some(o) = &self.signals {
                o.publish(cmd.cycle, s.joint_count, logic.active());
            }

            let t_end = clock::now_ns();
            let stats = self.account(k, t_start, t_end, outcome);
            self.stats.publish(LoopStats {
                skipped: skipped as u32,
                ..stats
            });
            self.summary.cycles += 1;
            if last_cycle.is_none() {
                crate::clock::mark("first cycle");
                // From here on the loop is in steady state: count what it allocates.
                crate::rtcheck::enter();
            }
            last_cycle = Some(k);
            self.summary.faults = logic.faults();
            live.cycle.store(k, Ordering::Relaxed);
            live.driver_cycle.store(sample.cycle, Ordering::Relaxed);
            live.cycles.store(self.summary.cycles, Ordering::Relaxed);
            live.missed
                .store(self.summary.missed_deadlines, Ordering::Relaxed);
            live.faults.store(self.summary.faults, Ordering::Relaxed);
            drop(sample);
            if last {
                return Ok(());
            }
        }
    }

    /// Connects the command port and applies the real-time options: after the handshake
    /// sample, before its command (see realtime.rs), so the set-up never delays a cycle.
    fn after_handshake(&mut self) {
        let exp = self.exp;
        self.io.command.connect();
        self.summary.realtime = crate::realtime::apply_placed(exp, RtRole::Scheduler, &self.placed);
        let control = self.live.control_tid.load(Ordering::Relaxed);
        self.summary.realtime.control_thread =
            crate::realtime::place_control_thread(exp, &self.summary.realtime, control);
        self.summary.timed_wait = crate::realtime::timed_wait(exp, &self.summary.realtime);
        let block = crate::realtime::block_on_event(exp, &self.summary.realtime);
        self.io.sensor.block_short_waits(block);
        self.timing.prefault();
    }

    /// The next new sample (in real time the newest; older ones count as skipped cycles), or
    /// `None` when a signal stopped the run. After the first sample, an overdue driver is
    /// checked on (see `liveness`): declared lost, then waited for until the start-up timeout.
    fn receive(
        &mut self,
        last_cycle: Option<u64>,
    ) -> Result<Option<Sample<Ipc, SensorSample, ()>>, SchedulerError> {
        let exp = self.exp;
        let timeout = Duration::from_secs_f64(exp.startup_timeout_s);
        let Some(l) = last_cycle else {
            if let Some(s) = self.first.take() {
                return Ok(Some(self.newest_or(s)));
            }
            return match self.io.sensor.wait_for(timeout, |_| true) {
                Received::Message(s) => Ok(Some(self.newest_or(s))),
                Received::Interrupted => Ok(None),
                Received::Timeout => Err(SchedulerError::NoDriver {
                    service: self.io.sensor.service().to_string(),
                    instance: self.instance.to_string(),
                    timeout_s: exp.startup_timeout_s,
                }),
            };
        };
        let waiting_since = clock::now_ns();
        loop {
            // While lost, any sample is new: a restarted driver counts from 0 again.
            let (lost, offset) = (self.watch.lost(), self.watch.offset);
            // A handshake sample (cycle 0) after the current driver's cycle 1 comes from a new
            // driver that replaced it before we noticed the loss.
            let fresh_driver = |s: &SensorSample| s.cycle == 0 && l > offset;
            let slice = if self.timing.clocked {
                self.watch.slice()
            } else {
                self.watch.slice_until_clocked()
            };
            let accept = |s: &SensorSample| lost || s.cycle + offset > l || fresh_driver(s);
            let got = if self.summary.timed_wait && self.timing.clocked && !lost {
                // The driver's own timer strategy: sleep until just before the sample is due,
                // then spin for it. The sample is then seen 1–4 µs after it is published (p50),
                // where short polling sleeps saw it 35–50 µs late. Only where the spin cannot
                // starve the driver (`realtime::timed_wait`).
                let due = self.timing.anchor + (l + 1) * self.timing.period_ns;
                clock::sleep_until(due.saturating_sub(CLOCK_SPIN_NS), 0);
                let spin = Duration::from_nanos(2 * CLOCK_SPIN_NS);
                self.io.sensor.wait_for_spinning(slice, spin, accept)
            } else {
                self.io.sensor.wait_for(slice, accept)
            };
            match got {
                Received::Message(s) => {
                    if !lost && fresh_driver(&s) {
                        let now = clock::now_ns();
                        self.watch.declare_lost(l, now, now - self.timing.prev);
                    }
                    return Ok(Some(self.newest_or(s)));
                }
                Received::Interrupted => return Ok(None),
                Received::Timeout => {}
            }
            let now = clock::now_ns();
            if !self.watch.lost() && self.driver_gone()? {
                self.watch.declare_lost(l, now, now - self.timing.prev);
            }
            let silent = if self.watch.lost() {
                self.watch.lost_for(now)
            } else {
                now - waiting_since
            };
            if silent > timeout.as_nanos() as u64 {
                return Err(SchedulerError::DriverLost {
                    service: self.io.sensor.service().to_string(),
                    last_cycle: l,
                    timeout_s: exp.startup_timeout_s,
                });
            }
        }
    }

    /// In real time an overdue sample means a lost driver; in lockstep only a dead process
    /// does (the loop waits as long as the driver is alive; a stalled one is the launcher's).
    fn driver_gone(&mut self) -> Result<bool, SchedulerError> {
        Ok(match self.exp.mode {
            Mode::Realtime => true,
            Mode::Lockstep => {
                let alive = self.nodes.run()?;
                match &self.driver_ids {
                    // First silence of this driver: the nodes alive now are its own (a
                    // replacement announces itself with a fresh handshake sample).
                    None => {
                        let gone = alive.is_empty();
                        self.driver_ids = Some(alive);
                        gone
                    }
                    Some(ids) if ids.is_empty() => alive.is_empty(),
                    Some(ids) => !alive.iter().any(|id| ids.contains(id)),
                }
            }
        })
    }

    /// In real time the newest sample (`s` if none is newer); in lockstep `s`.
    fn newest_or(&self, s: Sample<Ipc, SensorSample, ()>) -> Sample<Ipc, SensorSample, ()> {
        match self.exp.mode {
            Mode::Realtime => self.io.sensor.newest_from(s),
            Mode::Lockstep => s,
        }
    }

    /// Statistics of one finished cycle; returns its loop-statistics message (without
    /// `skipped`).
    fn account(&mut self, k: u64, t_start: u64, t_end: u64, outcome: CycleOutcome) -> LoopStats {
        let dt = t_end - t_start;
        let change = outcome.changed || outcome.fault;
        let worst = if change {
            &self.live.max_change_compute_ns
        } else {
            &self.live.max_compute_ns
        };
        // Single writer: a load and a store instead of a locked read-modify-write.
        if dt > worst.load(Ordering::Relaxed) {
            worst.store(dt, Ordering::Relaxed);
        }
        let (late, missed) = self.timing.finish(self.exp.mode, k, t_start, t_end, change);
        let mut flags = 0;
        if missed {
            self.summary.missed_deadlines += 1;
            flags |= STATS_MISSED;
        }
        if outcome.changed {
            flags |= STATS_CHANGE;
        }
        if outcome.fault {
            flags |= STATS_FAULT;
        }
        LoopStats {
            cycle: k,
            t_start_ns: t_start,
            compute_ns: dt,
            lateness_ns: late,
            flags,
            skipped: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: u64 = 100_000; // 10 kHz [ns]

    /// Lateness of cycle `k` arriving at `t` after the arrivals `seen` (cycle, time).
    fn lateness_after(seen: &[(u64, u64)], k: u64, t: u64) -> u64 {
        let mut timing = Timing::new(T);
        for (i, &(c, at)) in seen.iter().enumerate() {
            timing.arrive(c, at, i == 0);
        }
        timing.arrive(k, t, false);
        timing.finish(Mode::Realtime, k, t, t + 1_000, false).0
    }

    #[test]
    fn the_grid_starts_at_the_first_clocked_sample_even_when_cycle_1_was_skipped() {
        // The handshake (cycle 0) arrives 500 µs before the driver's clock starts.
        let t1 = 1_000_000;
        let handshake = (0, t1 - T - 500_000);
        // Cycle 1 seen: on time.
        assert_eq!(lateness_after(&[handshake, (1, t1)], 2, t1 + T), 0);
        // Cycle 1 skipped (the loop took the newer sample 2): still on time, not 500 µs late.
        assert_eq!(lateness_after(&[handshake, (2, t1 + T)], 3, t1 + 2 * T), 0);
        // A genuinely late sample is late by exactly its delay.
        assert_eq!(
            lateness_after(&[handshake, (1, t1)], 5, t1 + 4 * T + 30_000),
            30_000
        );
    }
}
