//! `backdrive live`: a running bench served to Foxglove over its WebSocket protocol, with
//! Foxglove's own SDK (the `foxglove` crate) as the server.
//!
//! The live view is its own process, beside the bench like the recorder: it subscribes to the
//! bench's services (`sensor`, `command`, `truth`, `loop_stats`, `events`), keeps the newest
//! sample of each, and logs them to Foxglove channels ([`channels`]) at `--rate` (events
//! every one). The active controller's parameters are Foxglove parameters and `switch` is a
//! Foxglove service ([`params`]), both answered through the control protocol ([`control`]).
//!
//! Why it can never slow the loop:
//! - It is a separate process under `SCHED_IDLE` (every thread of it, the SDK's included): it
//!   runs on CPU time the bench leaves idle. Nothing in the scheduler or the driver waits for
//!   it. It
//!   publishes nothing the bench reads (in particular not `recorder_progress`, the only
//!   subscriber feedback a lockstep loop paces itself on).
//! - Its subscribers use the bench's QoS: a 2048-deep buffer with safe overflow, so when it
//!   falls behind (or is stopped, or killed) the publisher overwrites the oldest sample instead
//!   of blocking; the loop's `send` costs the same with or without it.
//! - What it adds to the loop is the publishing of `loop_stats` (scheduler) and `truth`
//!   (driver), which are sent only while someone subscribes: one loan and send each per cycle
//!   (≈ 0.25 µs, machine-facts); side by side on a loaded machine the scheduler's compute
//!   median rose by 0.2–0.4 µs with a live view attached. tests/tests/live.rs checks that a
//!   stopped (SIGSTOP) live view neither blocks a lockstep run nor changes its trace.
//! - WebSocket encoding, compression and sending happen on the SDK's tokio threads of this
//!   process; a slow client only fills that client's queue, whose oldest messages are dropped.
//! - Parameter changes go through the scheduler's control thread, exactly like `backdrive set`.

pub mod channels;
pub mod control;
pub mod params;

use crate::recording::Kind;
use anyhow::Context;
use backdrive_core::control::EventKind;
use backdrive_core::sample::{ActuatorCommand, GroundTruth, LoopStats, MAX_JOINTS, SensorSample};
use backdrive_core::transport::{Ipc, Names, node, termination_flag};
use channels::{Channels, LiveView};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use std::fmt::Debug;
use std::io::Write;
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Default address of the WebSocket server (Foxglove's default for a local connection).
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Default rate of the decimated channels [Hz].
pub const DEFAULT_RATE_HZ: f64 = 50.0;
/// Lowest `--rate` [Hz]: one update every 100 s.
pub const MIN_RATE_HZ: f64 = 0.01;
/// Highest `--rate` [Hz]: a Foxglove panel shows no more, and the bench's CPUs pay for each.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// The line the process prints on stdout once it serves, followed by `ws://<addr>`.
pub const READY_PREFIX: &str = "live: ";

/// What `backdrive live` serves.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The bench instance.
    pub instance: String,
    /// Where to listen (port 0: any free port, printed on the ready line).
    pub addr: SocketAddr,
    /// Rate of the decimated channels [Hz].
    pub rate_hz: f64,
    /// Each axis' backlash half-width ε [rad] for the ±ε lines (NaN: unknown); None: from
    /// the bench's status (its `driver` sections).
    pub eps: Option<[f64; MAX_JOINTS]>,
}

/// Cycles of command, ground truth and statistics kept to pair them by cycle.
const RING: usize = 256;

/// The newest samples of one service, and the last `RING` by cycle.
struct Ring<T: Copy> {
    slots: Vec<Option<(u64, T)>>,
    newest: Option<(u64, T)>,
    shown: Option<u64>,
}

impl<T: Copy> Ring<T> {
    fn new() -> Self {
        Self {
            slots: vec![None; RING],
            newest: None,
            shown: None,
        }
    }
    fn put(&mut self, cycle: u64, v: T) {
        self.slots[cycle as usize % RING] = Some((cycle, v));
        // A jump back by more than the ring is a restarted numbering (a new plant), not a
        // late sample: follow it.
        if self
            .newest
            .is_none_or(|(c, _)| cycle >= c || c - cycle > RING as u64)
        {
            self.newest = Some((cycle, v));
        }
    }
    fn at(&self, cycle: u64) -> Option<&T> {
        match &self.slots[cycle as usize % RING] {
            Some((c, v)) if *c == cycle => Some(v),
            _ => None,
        }
    }
    /// The newest sample if it was not shown yet (and marks it shown).
    fn fresh(&mut self) -> Option<T> {
        let (c, v) = self.newest?;
        (self.shown != Some(c)).then(|| {
            self.shown = Some(c);
            v
        })
    }
}

/// The subscribed services (the recorder's) and what arrived.
struct Inputs {
    subs: crate::recording::writer::Inputs,
    last: (
        Ring<SensorSample>,
        Ring<ActuatorCommand>,
        Ring<GroundTruth>,
        Ring<LoopStats>,
    ),
    derived_shown: Option<u64>,
}

fn drain<T: Debug + ZeroCopySend + Copy + 'static>(
    sub: &Subscriber<Ipc, T, ()>,
    ring: &mut Ring<T>,
    cycle: fn(&T) -> u64,
) {
    while let Ok(Some(s)) = sub.receive() {
        ring.put(cycle(&s), *s);
    }
}

impl Inputs {
    fn open(names: &Names, node: &iceoryx2::node::Node<Ipc>) -> anyhow::Result<Self> {
        Ok(Self {
            subs: crate::recording::writer::Inputs::open(node, names)?,
            last: (Ring::new(), Ring::new(), Ring::new(), Ring::new()),
            derived_shown: None,
        })
    }

    /// Takes in everything queued; logs every event; true if a change event arrived.
    fn take(&mut self, ch: &mut Channels) -> bool {
        let s = &self.subs;
        drain(&s.sensor, &mut self.last.0, |s| s.cycle);
        drain(&s.command, &mut self.last.1, |s| s.cycle);
        drain(&s.truth, &mut self.last.2, |s| s.cycle);
        drain(&s.stats, &mut self.last.3, |s| s.cycle);
        let mut changed = false;
        while let Ok(Some(e)) = s.events.receive() {
            ch.event(&e);
            changed |= matches!(
                EventKind::try_from(e.kind),
                Ok(EventKind::Switch | EventKind::Set)
            );
        }
        changed
    }

    /// Logs the newest sample of every service (those not shown yet), and the derived view
    /// of the newest cycle whose command (and statistics, when they flow) arrived.
    fn show(&mut self, ch: &mut Channels, eps: &[f64; MAX_JOINTS]) {
        if let Some(v) = self.last.0.fresh() {
            ch.pod(Kind::Sensor, &v);
        }
        if let Some(v) = self.last.1.fresh() {
            ch.pod(Kind::Command, &v);
        }
        if let Some(v) = self.last.2.fresh() {
            ch.pod(Kind::Truth, &v);
        }
        if let Some(v) = self.last.3.fresh() {
            ch.pod(Kind::LoopStats, &v);
        }
        let Some((mut c, _)) = self.last.1.newest else {
            return;
        };
        if let Some((s, _)) = self.last.3.newest {
            c = c.min(s);
        }
        if self.derived_shown == Some(c) {
            return;
        }
        if let Some(g) = self.last.2.at(c) {
            ch.live(&LiveView::of(g, self.last.1.at(c), self.last.3.at(c), eps));
            self.derived_shown = Some(c);
        }
    }
}

/// The period of `--rate rate_hz`, which must lie in [[`MIN_RATE_HZ`], [`MAX_RATE_HZ`]]
/// (a tiny rate would overflow the period's `Duration`, a huge one would busy-loop).
fn tick(rate_hz: f64) -> anyhow::Result<Duration> {
    anyhow::ensure!(
        (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz),
        "--rate {}: must be {MIN_RATE_HZ} to {MAX_RATE_HZ} Hz",
        backdrive_core::config::show(rate_hz)
    );
    Ok(Duration::from_secs_f64(1.0 / rate_hz))
}

/// Puts this process (and the threads it starts later, which inherit it) under `SCHED_IDLE`:
/// it then runs only on CPU time the bench leaves unused. Best effort: if refused, it runs at
/// normal priority, below the bench's real-time threads anyway.
fn lowest_priority() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler on this process (pid 0) with a valid, initialised parameter.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        tracing::debug!("SCHED_IDLE refused: {}", std::io::Error::last_os_error());
    }
}

/// Serves instance `o.instance` until SIGINT/SIGTERM. Prints [`READY_PREFIX`]`ws://<addr>`
/// on stdout once subscribed and listening.
pub fn serve(o: &LiveOptions) -> anyhow::Result<()> {
    let period = tick(o.rate_hz)?;
    lowest_priority();
    let names = Names::new(&o.instance);
    let node = node(&format!("backdrive-live-{}", o.instance))?;
    let mut inputs = Inputs::open(&names, &node)?;
    let mut ch = Channels::new()?;
    let (tx, rx) = std::sync::mpsc::channel();
    let server = foxglove::WebSocketServer::new()
        .name(format!("backdrive {}", o.instance))
        .bind(o.addr.ip().to_string(), o.addr.port())
        .parameter_handler(std::sync::Arc::new(params::Queue::new(tx.clone())))
        .services([params::switch_service(tx)])
        .start_blocking()
        .with_context(|| format!("cannot serve Foxglove's WebSocket protocol on {}", o.addr))?;
    println!("{READY_PREFIX}ws://{}:{}", o.addr.ip(), server.port());
    std::io::stdout().flush().ok();
    let mut control = control::Control::new(&o.instance);
    // Few wake-ups (they cost the bench's CPUs too): a quarter tick, at most 5 ms, which
    // the 2048-deep subscriber buffers hold at 10 kHz (0.2 s) many times over.
    let nap = (period / 4).min(Duration::from_millis(5));
    let mut next = Instant::now();
    let stop = termination_flag();
    while !stop.load(Ordering::Relaxed) {
        if inputs.take(&mut ch) {
            control.invalidate();
        }
        if Instant::now() >= next {
            inputs.show(&mut ch, &o.eps.unwrap_or(control.eps));
            // A late show does not bring the next one closer than half a period: the rate
            // is a cap, and a burst would cost the bench's CPUs when they are short.
            next = (next + period).max(Instant::now() + period / 2);
        }
        while let Ok(job) = rx.try_recv() {
            control.handle(job, &server);
        }
        control.refresh(&server);
        std::thread::sleep(nap);
    }
    server.stop().wait_blocking();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_gives_the_period_and_an_out_of_range_one_is_named() {
        assert_eq!(tick(50.0).unwrap(), Duration::from_millis(20));
        assert_eq!(tick(MIN_RATE_HZ).unwrap(), Duration::from_secs(100));
        assert_eq!(tick(MAX_RATE_HZ).unwrap(), Duration::from_millis(1));
        for (rate, shown) in [
            (1e-300, "--rate 1e-300:"),
            (0.001, "--rate 0.001:"),
            (1e9, "--rate 1000000000:"),
            (0.0, "--rate 0:"),
            (-5.0, "--rate -5:"),
            (f64::NAN, "--rate NaN:"),
            (f64::INFINITY, "--rate inf:"),
        ] {
            let err = tick(rate).unwrap_err().to_string();
            assert!(
                err.starts_with(shown) && err.contains("0.01 to 1000 Hz"),
                "{err}"
            );
        }
    }
}
