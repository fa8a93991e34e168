//! The monitor's data side: subscribers on the bench's services and a control client, feeding
//! a [`MonitorState`]. See the module doc of [`super`] for why none of it can slow the loop.

use super::state::MonitorState;
use backdrive_core::control::{Answer, ControlClient, ControlEvent, EventKind, Request, Status};
use backdrive_core::sample::{GroundTruth, LoopStats, SensorSample};
use backdrive_core::transport::{Ipc, Names, node, subscriber};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::time::Duration;

/// How long one status request may take before it counts as failed (generous: the control
/// thread runs at nice 10 in real time and a loaded 2-core machine delays its answers).
pub const STATUS_TIMEOUT: Duration = Duration::from_secs(2);

/// The monitor's connection to one bench.
pub struct Source {
    client: ControlClient,
    sensor: Subscriber<Ipc, SensorSample, ()>,
    truth: Subscriber<Ipc, GroundTruth, ()>,
    stats: Subscriber<Ipc, LoopStats, ()>,
    events: Subscriber<Ipc, ControlEvent, ()>,
    // Dropped last: the ports above belong to it.
    _node: Node<Ipc>,
}

impl Source {
    /// Connects to the bench running as `instance` and asks its status once (an error names
    /// the instance when no bench runs there).
    pub fn connect(instance: &str) -> anyhow::Result<(Self, Status)> {
        let client = ControlClient::connect(instance).map_err(|e| {
            anyhow::anyhow!("no bench is running as instance `{instance}` ({e}); start one with `backdrive run … --instance {instance}`")
        })?;
        let status = match client.call(&Request::Status, Duration::from_secs(5))? {
            Answer::Status(s) => *s,
            other => anyhow::bail!("instance `{instance}`: status answered {other:?}"),
        };
        let names = Names::new(instance);
        let node = node(&format!("backdrive-monitor-{}", std::process::id()))?;
        // Subscribers only: the monitor publishes nothing the bench reads, so it cannot pace or
        // block the loop (the services' safe overflow drops its oldest samples instead).
        let source = Self {
            client,
            sensor: subscriber(&node, &names.service("sensor"))?,
            truth: subscriber(&node, &names.service("truth"))?,
            stats: subscriber(&node, &names.service("loop_stats"))?,
            events: subscriber(&node, &names.service("events"))?,
            _node: node,
        };
        Ok((source, status))
    }

    /// Takes every queued sample, statistic and event into `state`; true if any arrived.
    /// Each sample is copied out and released at once, so the monitor never holds the bench's
    /// shared memory.
    pub fn drain(&self, state: &mut MonitorState) -> bool {
        let mut got = each(&self.sensor, |s| state.on_sensor(s));
        got |= each(&self.truth, |g| state.on_truth(g));
        got |= each(&self.stats, |s| state.on_stats(s));
        let mut switched = false;
        got |= each(&self.events, |e| {
            switched |= e.kind == EventKind::Switch as u32;
            state.on_event(e.decode().map_err(|err| err.to_string()));
        });
        if switched {
            self.refresh_listing(state);
        }
        got
    }

    /// Asks the bench's status (served by its control thread, never by the loop) into `state`.
    pub fn refresh_status(&self, state: &mut MonitorState) {
        match self.client.call(&Request::Status, STATUS_TIMEOUT) {
            Ok(Answer::Status(s)) => state.on_status(*s),
            Ok(other) => state.on_status_failed(&format!("status answered {other:?}")),
            Err(e) => state.on_status_failed(&e.to_string()),
        }
    }

    /// Asks the plug-in listing into `state` (best effort: the panel just lacks it).
    pub fn refresh_listing(&self, state: &mut MonitorState) {
        if let Ok(Answer::List(l)) = self.client.call(&Request::List, STATUS_TIMEOUT) {
            state.on_listing(l);
        }
    }
}

/// Hands every queued message of `sub` to `f`; true if any arrived. A receive error ends the
/// pass (the next one retries).
fn each<T: Debug + ZeroCopySend + 'static>(
    sub: &Subscriber<Ipc, T, ()>,
    mut f: impl FnMut(&T),
) -> bool {
    let mut got = false;
    while let Ok(Some(s)) = sub.receive() {
        got = true;
        f(&s);
    }
    got
}
