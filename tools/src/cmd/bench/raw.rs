//! The baseline of `loop_vs_transport`: a ping-pong written directly against iceoryx2 (no
//! backdrive transport wrapper), [`SensorSample`] out and [`ActuatorCommand`] back, between this
//! process and a `backdrive bench-pong` child, waiting the same way the loop does.
//!
//! Each direction is one publish-subscribe service plus, unless the strategy is pure spinning,
//! one event service whose notifier wakes the peer. The services take iceoryx2's default
//! settings (the baseline of the goal) or the loop's ([`Qos::Loop`]: services that take the
//! recorder's deep subscriber queues), so the bench can say what those settings cost.
//! Set-up (nodes, retries of the services' creation race) is core's, as for every backdrive
//! process, so both sides share the iceoryx2 root and signal handling; everything timed is
//! plain iceoryx2.

use crate::launch::exe_dir;
use anyhow::{Context, anyhow, bail};
use backdrive_core::clock::now_ns;
use backdrive_core::config::{RtRole, WaitStrategy};
use backdrive_core::sample::{ActuatorCommand, SensorSample};
use backdrive_core::stats::Histogram;
use backdrive_core::transport::{
    CONTROL_DEPTH, MAX_PUBLISHERS, MAX_SUBSCRIBERS, SUBSCRIBER_BUFFER, node, retry,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

type Ipc = ipc::Service;

/// The services' settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Qos {
    /// iceoryx2's defaults.
    Default,
    /// The loop's (`backdrive_core::transport`): services that take subscribers of up to
    /// [`SUBSCRIBER_BUFFER`] messages (the recorder's; iceoryx2's default is 2), with
    /// [`MAX_SUBSCRIBERS`] subscribers, [`MAX_PUBLISHERS`] publishers and safe overflow
    /// (iceoryx2's defaults too); the two ends' subscribers [`CONTROL_DEPTH`] deep, as the
    /// loop's (2 by default). Only the depths differ from [`Qos::Default`].
    Loop,
}

impl Qos {
    /// As `bench-pong --qos` takes it.
    fn arg(self) -> String {
        use clap::ValueEnum as _;
        self.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }
}

/// What both directions of one side share: its node, the instance, how it waits, the
/// services' settings.
struct End<'a> {
    node: &'a Node<Ipc>,
    instance: &'a str,
    w: WaitStrategy,
    qos: Qos,
}

/// One direction of the ping-pong: a publisher and (for waiting strategies) a notifier.
struct Tx<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Option<Notifier<Ipc>>,
}

/// The other end: a subscriber and (for waiting strategies) a listener.
struct Rx<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Option<Listener<Ipc>>,
    spin: Duration,
}

fn err(what: &str, e: impl Debug) -> anyhow::Error {
    anyhow!("raw iceoryx2 ping-pong: {what}: {e:?}")
}

fn names(instance: &str, dir: &str) -> anyhow::Result<(ServiceName, ServiceName)> {
    let d = format!("backdrive-bench/{instance}/{dir}");
    let e = format!("{d}_ready");
    Ok((
        ServiceName::new(&d).map_err(|x| err("service name", x))?,
        ServiceName::new(&e).map_err(|x| err("service name", x))?,
    ))
}

/// Opens direction `dir`'s publish-subscribe service for `T` and, when `w` ever waits, its
/// event service.
#[allow(clippy::type_complexity)]
fn services<T: Debug + ZeroCopySend + 'static>(
    end: &End<'_>,
    dir: &str,
) -> anyhow::Result<(
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    Option<iceoryx2::service::port_factory::event::PortFactory<Ipc>>,
)> {
    let (node, w, qos) = (end.node, end.w, end.qos);
    let (d, e) = names(end.instance, dir)?;
    let svc = retry("raw ping-pong service", || {
        let b = node.service_builder(&d).publish_subscribe::<T>();
        match qos {
            Qos::Default => b.open_or_create(),
            Qos::Loop => b
                .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
                .max_subscribers(MAX_SUBSCRIBERS)
                .max_publishers(MAX_PUBLISHERS)
                .enable_safe_overflow(true)
                .open_or_create(),
        }
    })?;
    let ev = if matches!(w, WaitStrategy::Spin) {
        None
    } else {
        Some(retry("raw ping-pong event", || {
            node.service_builder(&e).event().open_or_create()
        })?)
    };
    Ok((svc, ev))
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Tx<T> {
    fn open(end: &End<'_>, dir: &str) -> anyhow::Result<Self> {
        let (svc, ev) = services::<T>(end, dir)?;
        let publisher = retry("raw ping-pong publisher", || {
            svc.publisher_builder().create()
        })?;
        let notifier = match ev {
            Some(ev) => Some(retry("raw ping-pong notifier", || {
                ev.notifier_builder().create()
            })?),
            None => None,
        };
        Ok(Self {
            publisher,
            notifier,
        })
    }

    #[inline]
    fn send(&self, v: T) -> anyhow::Result<()> {
        self.publisher.send_copy(v).map_err(|e| err("send", e))?;
        if let Some(n) = &self.notifier {
            n.notify().map_err(|e| err("notify", e))?;
        }
        Ok(())
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Rx<T> {
    fn open(end: &End<'_>, dir: &str) -> anyhow::Result<Self> {
        let (svc, ev) = services::<T>(end, dir)?;
        let (w, qos) = (end.w, end.qos);
        let subscriber = retry("raw ping-pong subscriber", || match qos {
            Qos::Default => svc.subscriber_builder().create(),
            Qos::Loop => svc.subscriber_builder().buffer_size(CONTROL_DEPTH).create(),
        })?;
        let listener = match ev {
            Some(ev) => Some(retry("raw ping-pong listener", || {
                ev.listener_builder().create()
            })?),
            None => None,
        };
        let spin = w.spin_budget();
        Ok(Self {
            subscriber,
            listener,
            spin,
        })
    }

    /// The first message accepted by `ok` within `timeout`, waiting the strategy's way.
    #[inline]
    fn wait(&self, timeout: Duration, ok: impl Fn(&T) -> bool) -> anyhow::Result<Option<T>> {
        let t = Instant::now();
        loop {
            while let Some(s) = self.subscriber.receive().map_err(|e| err("receive", e))? {
                if ok(&s) {
                    return Ok(Some(*s));
                }
            }
            let waited = t.elapsed();
            if waited >= timeout {
                return Ok(None);
            }
            match &self.listener {
                Some(l) if waited >= self.spin => {
                    let _ = l.timed_wait(|_| {}, (timeout - waited).min(Duration::from_millis(20)));
                }
                _ => std::hint::spin_loop(),
            }
        }
    }
}

/// The echo side (`backdrive bench-pong`): answers each ping until `count` were answered.
pub fn pong(instance: &str, wait_json: &str, count: u64, qos: Qos) -> anyhow::Result<()> {
    let w: WaitStrategy = serde_json::from_str(wait_json)
        .with_context(|| format!("--wait `{wait_json}`: not a wait strategy in JSON"))?;
    // Placed like the lockstep loop's driver (`realtime::place_lockstep`).
    backdrive_core::realtime::place_apart(RtRole::Driver);
    let node = node(&format!("backdrive-bench-pong-{instance}"))?;
    let end = End {
        node: &node,
        instance,
        w,
        qos,
    };
    let rx = Rx::<SensorSample>::open(&end, "ping")?;
    let tx = Tx::<ActuatorCommand>::open(&end, "pong")?;
    let mut next = 0u64;
    while next < count {
        match rx.wait(Duration::from_secs(30), |s| s.cycle >= next)? {
            Some(s) => {
                next = s.cycle + 1;
                tx.send(ActuatorCommand::answering(&s))?;
            }
            None => bail!("bench-pong: no ping within 30 s"),
        }
    }
    Ok(())
}

/// The round trips [ns] of `count` pings against a `bench-pong` child, waiting the `w` way,
/// on CPUs placed like the lockstep loop's (this side the scheduler's, the child the driver's).
pub fn ping_pong(
    instance: &str,
    w: WaitStrategy,
    count: u64,
    qos: Qos,
) -> anyhow::Result<Histogram> {
    let inst = instance.to_string();
    // A thread of its own, so the placement (taken once the child exists: it would inherit
    // it) ends with the measurement.
    std::thread::spawn(move || ping_pong_here(&inst, w, count, qos))
        .join()
        .map_err(|_| anyhow!("raw iceoryx2 ping-pong: the measuring thread panicked"))?
}

fn ping_pong_here(
    instance: &str,
    w: WaitStrategy,
    count: u64,
    qos: Qos,
) -> anyhow::Result<Histogram> {
    let node = node(&format!("backdrive-bench-ping-{instance}"))?;
    let end = End {
        node: &node,
        instance,
        w,
        qos,
    };
    let tx = Tx::<SensorSample>::open(&end, "ping")?;
    let rx = Rx::<ActuatorCommand>::open(&end, "pong")?;
    let mut child = Command::new(exe_dir()?.join("backdrive"))
        .args(["bench-pong", "--instance", instance, "--wait"])
        .arg(serde_json::to_string(&w)?)
        .arg("--count")
        .arg(count.to_string())
        .args(["--qos", &qos.arg()])
        .stdin(Stdio::null())
        .spawn()
        .context("cannot start `backdrive bench-pong`")?;
    backdrive_core::realtime::place_apart(RtRole::Scheduler);
    let stop = crate::launch::stop_flag();
    let result = (|| {
        // Connection: repeat ping 0 until the echo process answers it.
        let mut s = SensorSample::default();
        loop {
            tx.send(s)?;
            if rx
                .wait(Duration::from_millis(20), |c| c.cycle == 0)?
                .is_some()
            {
                break;
            }
            if let Some(st) = child.try_wait()? {
                bail!("bench-pong exited early: {st}");
            }
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(crate::launch::Interrupted("measuring the raw ping-pong").into());
            }
        }
        let mut h = Histogram::new();
        for k in 1..count {
            s.cycle = k;
            s.joints[0].motor_angle = k as f64;
            let t0 = now_ns();
            tx.send(s)?;
            match rx.wait(Duration::from_secs(30), |c| c.cycle == k)? {
                Some(_) => h.record(now_ns() - t0),
                None => bail!("no pong for ping {k} within 30 s"),
            }
        }
        Ok(h)
    })();
    if result.is_err() {
        let _ = child.kill();
    }
    let _ = child.wait();
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_wait_strategy_is_named_with_its_value() {
        let err = pong("raw-test", "{\"Spin\": 3}", 0, Qos::Default).unwrap_err();
        let err = format!("{err:#}");
        assert!(err.starts_with("--wait `{\"Spin\": 3}`:"), "{err}");
    }
}
