//! The recorder process: subscribes to a bench's services and writes every message to MCAP
//! ([`super::sink`]), until SIGINT/SIGTERM, then drains what is queued and finalises the file.
//!
//! It runs beside the real-time loop, never on it: it may allocate, flush and sleep.

use super::schema::Kind;
use super::sink::Sink;
use crate::cli::RecorderArgs;
use backdrive_core::control::ControlEvent;
use backdrive_core::sample::{
    ActuatorCommand, GroundTruth, LoopStats, RecorderProgress, SensorSample,
};
use backdrive_core::scheduler::signals_out::{
    SIGNALS_SERVICE, SignalLayout, SignalsSample, layout_subscriber,
};
use backdrive_core::transport::{Ipc, Names, node, publisher, subscriber, termination_flag};
use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use std::fmt::Debug;
use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The recorded services of one instance (also what the live view shows).
pub(crate) struct Inputs {
    pub(crate) sensor: Subscriber<Ipc, SensorSample, ()>,
    pub(crate) command: Subscriber<Ipc, ActuatorCommand, ()>,
    pub(crate) truth: Subscriber<Ipc, GroundTruth, ()>,
    pub(crate) stats: Subscriber<Ipc, LoopStats, ()>,
    pub(crate) events: Subscriber<Ipc, ControlEvent, ()>,
    /// A graph's signals and their layout (silent for a single controller).
    pub(crate) signals: Subscriber<Ipc, SignalsSample, ()>,
    pub(crate) signal_layout: Subscriber<Ipc, SignalLayout, ()>,
}

impl Inputs {
    /// Subscribes to every recorded service of `names` (the bench's QoS: deep buffers, safe
    /// overflow, so a slow reader never blocks a publisher).
    pub(crate) fn open(node: &Node<Ipc>, names: &Names) -> anyhow::Result<Self> {
        Ok(Self {
            sensor: subscriber(node, &names.service("sensor"))?,
            command: subscriber(node, &names.service("command"))?,
            truth: subscriber(node, &names.service("truth"))?,
            stats: subscriber(node, &names.service("loop_stats"))?,
            events: subscriber(node, &names.service("events"))?,
            signals: subscriber(node, &names.service(SIGNALS_SERVICE))?,
            signal_layout: layout_subscriber(node, names)?,
        })
    }
}

/// Hands every queued sample of `sub` to `f`; true if any arrived.
fn each<T: Debug + ZeroCopySend + 'static>(
    sub: &Subscriber<Ipc, T, ()>,
    sink: &mut Sink,
    f: fn(&mut Sink, &T) -> anyhow::Result<()>,
) -> anyhow::Result<bool> {
    let mut got = false;
    while let Ok(Some(s)) = sub.receive() {
        got = true;
        f(sink, &s)?;
    }
    Ok(got)
}

/// One pass over every input, then writes what is due; true if anything arrived.
fn drain(inputs: &Inputs, sink: &mut Sink) -> anyhow::Result<bool> {
    let mut got = each(&inputs.sensor, sink, Sink::sensor)?;
    got |= each(&inputs.truth, sink, Sink::truth)?;
    got |= each(&inputs.command, sink, Sink::command)?;
    got |= each(&inputs.stats, sink, Sink::stats)?;
    got |= each(&inputs.events, sink, Sink::event)?;
    // The layout first: it is sent before the first cycle's signals, and adds their channel.
    got |= each(&inputs.signal_layout, sink, Sink::signal_layout)?;
    got |= each(&inputs.signals, sink, Sink::signals)?;
    sink.write_due(false)?;
    Ok(got)
}

/// Runs the recorder until SIGINT/SIGTERM, then drains what is queued and finalises the file.
pub fn recorder_main(a: RecorderArgs) -> anyhow::Result<()> {
    let exp = backdrive_plant_sim::load_experiment(&a.config)?;
    let names = Names::new(&a.instance);
    let node = node(&format!("backdrive-recorder-{}", a.instance))?;
    let inputs = Inputs::open(&node, &names)?;
    let progress = publisher::<RecorderProgress>(&node, &names.service("recorder_progress"))?;
    let stop = termination_flag();
    let mut sink = Sink::create(&exp, &a.instance, &a.out)?;
    println!("ready");
    std::io::stdout().flush().ok();
    let mut last_flush = Instant::now();
    let mut idle_since: Option<Instant> = None;
    let mut reported = 0u64;
    loop {
        let got = drain(&inputs, &mut sink)?;
        // Every command below this cycle is in the file (or counted as a gap).
        let done = sink.tracks[Kind::Command as usize].next.unwrap_or(0);
        if done != reported {
            let _ = progress.send_copy(RecorderProgress {
                cycles_recorded: done,
            });
            reported = done;
        }
        if last_flush.elapsed() > Duration::from_millis(100) {
            // Bounds what a crash can lose to ~0.1 s: completed chunks survive a SIGKILL.
            sink.flush()?;
            last_flush = Instant::now();
        }
        if got {
            idle_since = None;
        } else {
            if stop.load(Ordering::Relaxed) {
                let t = *idle_since.get_or_insert_with(Instant::now);
                if t.elapsed() > Duration::from_millis(50) {
                    break;
                }
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    sink.finish()
}
