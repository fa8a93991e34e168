//! The driver side of the bench protocol, shared by the plant simulator and hardware drivers.
//!
//! A driver implements [`Backend`] (read sensors, hold a command, let time pass) and calls
//! [`run_driver`], which does the handshake, the per-cycle exchange and the timing:
//!
//! * **lockstep** — the sample of t_k goes out, the driver waits for the command answering it,
//!   applies that command over [t_k, t_k + T) and publishes the sample of t_k+1. No extra delay,
//!   deterministic, as fast as the loop runs.
//! * **real time** — the driver ticks on the wall clock every T. At tick k it takes the newest
//!   command; if that answers sample k−1 it is applied over [t_k−1, t_k), so a loop that keeps
//!   its deadlines behaves exactly like lockstep. A late command is counted and the previous one
//!   held (zero-order hold); after `watchdog.command_periods` (default
//!   [`WATCHDOG_PERIODS`]) periods without a fresh command the torque is zeroed (a
//!   `scheduler_lost` and a `safe_torque` incident with the cycle). The driver keeps ticking,
//!   so a new scheduler on the same instance is served without restarting the driver
//!   (`scheduler_back` when fresh commands arrive again).
//!
//! Fault injection (`inject:` in the experiment, real time only): with `drop_sample_every: n`
//! the tick senses every n-th sample but withholds it, so skipped samples can be forced.
//!
//! Handshake: the driver republishes sample 0 every [`HANDSHAKE_REPUBLISH`] until a command for
//! cycle 0 arrives, because a subscriber that connects late misses earlier samples. In lockstep the driver
//! likewise republishes the awaited sample after [`LOCKSTEP_SILENCE`] without an answer, so a
//! restarted scheduler picks the bench up where it stopped.

use crate::clock;
use crate::config::{Experiment, InjectConfig, Mode};
use crate::incident::{Incident, IncidentKind};
use crate::sample::{
    ActuatorCommand, GroundTruth, SENSOR_COMMAND_MISSED, SENSOR_LAST, SensorSample,
};
use crate::stats::{Histogram, HistogramCounts, LatencySummary};
use crate::transport::{DriverPorts, Ipc, Names, Received, TransportError, node};
use std::time::{Duration, Instant};

/// A received command, still in its shared-memory slot.
type CommandSample = iceoryx2::sample::Sample<Ipc, ActuatorCommand, ()>;

/// Default periods without a fresh command after which a real-time driver zeroes the torque.
pub const WATCHDOG_PERIODS: u64 = crate::config::DEFAULT_COMMAND_PERIODS as u64;

/// Lockstep: silence after which the scheduler counts as lost and the awaited sample is
/// republished; longer than the scheduler's longest legitimate pause (waiting up to 2 s for a
/// lagging recorder), so a healthy run never republishes and its recording stays unchanged.
pub const LOCKSTEP_SILENCE: Duration = Duration::from_millis(2500);

/// Period of the handshake's republishing of sample 0: short, because the scheduler usually
/// subscribes just after the driver's first publish and waits for the next one (it was 20 ms,
/// a fifth of the paper scenario's whole run, then 1 ms: half a millisecond on average from
/// the scheduler's ports to its first cycle); a publish costs under a microsecond.
pub const HANDSHAKE_REPUBLISH: Duration = Duration::from_micros(250);

/// Incidents a run keeps (preallocated, so the loop never allocates; later ones are counted
/// in [`DriverReport::incidents_dropped`]).
const MAX_EVENTS: usize = 256;

/// What a bench (simulated or real) must provide.
pub trait Backend {
    /// Reads the sensors at cycle `cycle`, time `time`; simulators also return ground truth.
    fn sense(&mut self, cycle: u64, time: f64) -> (SensorSample, Option<GroundTruth>);
    /// Holds `cmd` (answering `cycle`) from now on.
    fn actuate(&mut self, cycle: u64, cmd: &ActuatorCommand);
    /// Lets `dt` seconds pass with the held command (a simulator integrates; hardware waits).
    fn advance(&mut self, dt: f64);
}

/// How a driver run ended (also the JSON summary of drivers without a report of their own).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DriverReport {
    /// Commands applied.
    pub cycles: u64,
    /// Real-time periods without a fresh command.
    pub commands_missed: u64,
    /// Stopped by a signal.
    pub interrupted: bool,
    /// Scheduler losses and returns and every zero-torque takeover, in order.
    pub incidents: Vec<Incident>,
    /// Incidents beyond the preallocated room, not kept.
    pub incidents_dropped: u64,
    /// Real-time options of the driver's loop thread (applied after the handshake).
    #[serde(default)]
    pub realtime: crate::realtime::RtReport,
    /// How late each real-time tick woke against its deadline (real time only): the
    /// driver's own timer, the floor under the scheduler's lateness in the same run.
    #[serde(default)]
    pub tick_lateness: LatencySummary,
    /// Its histogram's counts, to pool runs exactly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick_lateness_counts: Option<HistogramCounts>,
    /// The real-time ticks blocked on a periodic timerfd (a CPU shared with the scheduler,
    /// `realtime::driver_shares_cpu`) rather than `clock_nanosleep`.
    #[serde(default)]
    pub periodic_timer: bool,
}

/// Errors of the driver protocol.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// Transport problem (names the service).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The scheduler never answered the first sample.
    #[error(
        "no scheduler answered on `{service}` within {timeout_s:.1} s (is the scheduler running with instance `{instance}`?)"
    )]
    NoScheduler {
        /// Command service.
        service: String,
        /// Instance.
        instance: String,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// The scheduler stopped answering mid-run (lockstep).
    #[error(
        "scheduler stopped answering on `{service}` at cycle {cycle} (waited {timeout_s:.1} s)"
    )]
    SchedulerLost {
        /// Command service.
        service: String,
        /// Cycle awaited.
        cycle: u64,
        /// Timeout [s].
        timeout_s: f64,
    },
}

/// Runs the driver side of instance `exp.instance` until the configured number of cycles.
pub fn run_driver<B: Backend>(
    backend: &mut B,
    exp: &Experiment,
    instance: &str,
    node_name: &str,
) -> Result<DriverReport, DriverError> {
    let names = Names::new(instance);
    crate::clock::mark("driver start");
    let placed = crate::realtime::place_lockstep(exp, crate::config::RtRole::Driver);
    let node = node(node_name)?;
    crate::clock::mark("driver node");
    let ports = DriverPorts::open(&node, &names, exp.wait)?;
    crate::clock::mark("driver ports open");
    let mut run = Run {
        backend,
        ports: &ports,
        n: exp.cycles(),
        period: exp.period_s(),
        timeout_s: exp.startup_timeout_s,
        watchdog: u64::from(exp.watchdog.command_periods),
        inject: exp.inject,
        events: Vec::with_capacity(MAX_EVENTS),
        last: SensorSample::default(),
        report: DriverReport::default(),
        ticks: Histogram::new(),
        shares_cpu: false,
    };
    let Some(first) = run.handshake(instance)? else {
        return Ok(run.report);
    };
    crate::clock::mark("driver handshake");
    // The scheduler answered, so its listener exists: connect to it now, not on the loop.
    run.ports.sensor.connect();
    run.report.realtime =
        crate::realtime::apply_placed(exp, crate::config::RtRole::Driver, &placed);
    run.shares_cpu = crate::realtime::driver_shares_cpu(exp, &run.report.realtime);
    // After `mlockall`: the histogram's pages are resident before the first tick.
    run.ticks.prefault();
    // ---- real-time path from here: no allocation, no logging ----
    let r = match exp.mode {
        Mode::Lockstep => run.lockstep(first),
        Mode::Realtime => run.realtime(first),
    };
    crate::clock::mark("driver loop over");
    if exp.mode == Mode::Realtime {
        run.report.tick_lateness = run.ticks.summary();
        run.report.tick_lateness_counts = Some(run.ticks.counts());
    }
    let process = node_name;
    run.report.incidents = run
        .events
        .iter()
        .map(|&(cycle, kind)| Incident::new(cycle, kind, process, event_detail(kind, run.watchdog)))
        .collect();
    r?;
    Ok(run.report)
}

/// The text of a driver incident.
fn event_detail(kind: IncidentKind, periods: u64) -> String {
    match kind {
        IncidentKind::SchedulerLost => "no fresh command from the scheduler".to_string(),
        IncidentKind::SafeTorque => {
            format!("zero torque: no fresh command for {periods} periods")
        }
        IncidentKind::SchedulerBack => "fresh commands again; control resumed".to_string(),
        other => format!("{other:?}"),
    }
}

/// One driver run: the backend, the ports and what has happened so far.
struct Run<'a, B> {
    backend: &'a mut B,
    ports: &'a DriverPorts,
    n: u64,
    period: f64,
    timeout_s: f64,
    watchdog: u64,
    inject: InjectConfig,
    // Raw incidents (cycle, kind); texts are made after the loop.
    events: Vec<(u64, IncidentKind)>,
    // The last sample published, for lockstep republishing.
    last: SensorSample,
    report: DriverReport,
    // Real-time tick lateness (allocated before the loop, recorded on it without allocating).
    ticks: Histogram,
    /// Its loop may share a CPU with the scheduler's (`realtime::driver_shares_cpu`).
    shares_cpu: bool,
}

impl<B: Backend> Run<'_, B> {
    /// Notes an incident without allocating (the room is reserved up front).
    fn event(&mut self, cycle: u64, kind: IncidentKind) {
        if self.events.len() < self.events.capacity() {
            self.events.push((cycle, kind));
        } else {
            self.report.incidents_dropped += 1;
        }
    }

    fn last_flag(&self, k: u64) -> u32 {
        if k + 1 == self.n { SENSOR_LAST } else { 0 }
    }

    /// Senses cycle `k` and publishes the sample (and ground truth, if any) with `status`;
    /// a `withheld` sample (fault injection) is sensed but not published.
    fn publish_sample(&mut self, k: u64, status: u32, withheld: bool) -> Result<(), DriverError> {
        let (mut s, g) = self.backend.sense(k, k as f64 * self.period);
        s.status |= self.last_flag(k) | status;
        if let Some(g) = g {
            self.ports.publish_truth(g);
        }
        if !withheld {
            self.ports.sensor.publish(s)?;
        }
        self.last = s;
        Ok(())
    }

    /// Publishes sample 0 until the scheduler answers it; `None` if a signal stopped us first.
    fn handshake(&mut self, instance: &str) -> Result<Option<ActuatorCommand>, DriverError> {
        let (mut s0, g0) = self.backend.sense(0, 0.0);
        s0.status |= self.last_flag(0);
        if let Some(g) = g0 {
            self.ports.publish_truth(g);
        }
        self.last = s0;
        let timeout = Duration::from_secs_f64(self.timeout_s);
        let start = Instant::now();
        loop {
            self.ports.sensor.publish(s0)?;
            match self
                .ports
                .command
                .wait_for(HANDSHAKE_REPUBLISH, |c| c.cycle == 0)
            {
                Received::Message(c) => return Ok(Some(*c)),
                Received::Interrupted => {
                    self.report.interrupted = true;
                    return Ok(None);
                }
                Received::Timeout if start.elapsed() > timeout => {
                    return Err(DriverError::NoScheduler {
                        service: self.ports.command.service().to_string(),
                        instance: instance.to_string(),
                        timeout_s: self.timeout_s,
                    });
                }
                Received::Timeout => {}
            }
        }
    }

    /// Each command is applied over one period, then the next sample goes out.
    fn lockstep(&mut self, first: ActuatorCommand) -> Result<(), DriverError> {
        let mut cmd = first;
        for k in 0..self.n {
            // The command's slot goes back to the scheduler after the next sample is out:
            // handing it back writes to the shared return queue, which the round trip need
            // not wait for (the scheduler holds its sample the same way).
            let mut held = None;
            if k > 0 {
                // The backend numbers its samples (a replay keeps a real-time run's gaps).
                match self.await_command(self.last.cycle)? {
                    Some(c) => {
                        cmd = *c;
                        held = Some(c);
                    }
                    None => {
                        self.report.interrupted = true;
                        break;
                    }
                }
            }
            self.backend.actuate(k, &cmd);
            self.backend.advance(self.period);
            self.report.cycles += 1;
            if k + 1 < self.n {
                self.publish_sample(k + 1, 0, false)?;
            }
            drop(held);
        }
        Ok(())
    }

    /// Lockstep: the command answering sample `k`, or `None` on a signal. After
    /// [`LOCKSTEP_SILENCE`] the scheduler counts as lost and sample `k` is republished every
    /// 100 ms so a restarted scheduler can answer it; gives up after the start-up timeout.
    fn await_command(&mut self, k: u64) -> Result<Option<CommandSample>, DriverError> {
        let timeout = Duration::from_secs_f64(self.timeout_s).max(LOCKSTEP_SILENCE);
        let start = Instant::now();
        let mut slice = LOCKSTEP_SILENCE;
        let mut lost = false;
        loop {
            match self.ports.command.wait_for(slice, |c| c.cycle == k) {
                Received::Message(c) => {
                    if lost {
                        self.event(k, IncidentKind::SchedulerBack);
                    }
                    return Ok(Some(c));
                }
                Received::Interrupted => return Ok(None),
                Received::Timeout if start.elapsed() > timeout + LOCKSTEP_SILENCE => {
                    return Err(DriverError::SchedulerLost {
                        service: self.ports.command.service().to_string(),
                        cycle: k,
                        timeout_s: start.elapsed().as_secs_f64(),
                    });
                }
                Received::Timeout => {
                    if !lost {
                        lost = true;
                        self.event(k, IncidentKind::SchedulerLost);
                    }
                    // Off the steady-state path: only a silent scheduler gets here.
                    self.republish(k)?;
                    slice = Duration::from_millis(100);
                }
            }
        }
    }

    /// Publishes the last sample again (sample `k`: the plant has not moved in lockstep).
    fn republish(&mut self, k: u64) -> Result<(), DriverError> {
        debug_assert_eq!(self.last.cycle, k);
        self.ports.sensor.publish(self.last)?;
        Ok(())
    }

    /// Ticks on the wall clock, holding the last command when a fresh one is late.
    fn realtime(&mut self, first: ActuatorCommand) -> Result<(), DriverError> {
        let stop = crate::transport::termination_flag();
        let period_ns = (self.period * 1e9).round() as u64;
        let t0 = clock::now_ns();
        let mut held = first;
        let mut since_fresh = 0u64;
        // A FIFO driver sharing its CPU with the scheduler hands the CPU over after each tick:
        // a timer the kernel re-arms lets it do so at once (hand-off p50 8–13 → 1.3–2.6 µs at
        // 1 kHz, BENCHMARKS.md). On a CPU of its own it keeps `clock_nanosleep`: there the
        // periodic timer missed more at 10 kHz (1 847 against 1 010 of ~119 000 in 4
        // interleaved pairs).
        let spin = crate::realtime::CLOCK_SPIN_NS;
        let mut ticker = if self.shares_cpu {
            clock::Ticker::new(t0, period_ns, spin)
        } else {
            clock::Ticker::sleeping(t0, period_ns, spin)
        };
        self.report.periodic_timer = ticker.periodic();
        for k in 1..=self.n {
            let deadline = t0 + k * period_ns;
            ticker.wait(k);
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                self.report.interrupted = true;
                break;
            }
            self.ticks.record(clock::now_ns().saturating_sub(deadline));
            let fresh = match self.ports.command.newest() {
                Some(c) if c.cycle == k - 1 => Some(*c),
                Some(c) => {
                    held = *c;
                    None
                }
                None => None,
            };
            let missed = match fresh {
                Some(c) => {
                    held = c;
                    if since_fresh >= self.watchdog {
                        self.event(k - 1, IncidentKind::SchedulerBack);
                    }
                    since_fresh = 0;
                    false
                }
                None if k == 1 => false, // the handshake already delivered command 0
                None => {
                    since_fresh += 1;
                    self.report.commands_missed += 1;
                    if since_fresh == self.watchdog {
                        self.event(k - 1, IncidentKind::SchedulerLost);
                        self.event(k - 1, IncidentKind::SafeTorque);
                    }
                    true
                }
            };
            if since_fresh >= self.watchdog {
                // Also covers a stale command taken above: nothing but zero until fresh ones.
                held.torque_ref = [0.0; crate::sample::MAX_JOINTS];
            }
            self.backend.actuate(k - 1, &held);
            self.backend.advance(self.period);
            self.report.cycles += 1;
            if k < self.n {
                let status = if missed { SENSOR_COMMAND_MISSED } else { 0 };
                self.publish_sample(k, status, self.inject.drops_sample(k, self.n))?;
            }
        }
        Ok(())
    }
}
