//! iceoryx2 services of one bench, namespaced by instance, and the wait strategies.
//!
//! Every bench uses these services, all under `backdrive/<instance>/`:
//!
//! | service          | pattern  | payload            | from → to          |
//! |------------------|----------|--------------------|--------------------|
//! | `sensor`         | pub-sub  | [`SensorSample`]   | driver → scheduler |
//! | `command`        | pub-sub  | [`ActuatorCommand`]| scheduler → driver |
//! | `truth`          | pub-sub  | [`GroundTruth`]    | simulator → anyone |
//! | `loop_stats`     | pub-sub  | [`crate::sample::LoopStats`] | scheduler → recorder |
//! | `events`         | pub-sub  | [`crate::control::ControlEvent`] | scheduler → recorder |
//! | `recorder_progress` | pub-sub | [`crate::sample::RecorderProgress`] | recorder → scheduler |
//! | `control`        | req-resp | [`crate::control::ControlMsg`] | tools → scheduler |
//! | `sensor_ready`   | event    | —                  | driver → scheduler |
//! | `command_ready`  | event    | —                  | scheduler → driver |
//!
//! Each role (launcher, scheduler, driver) also holds `claim/<role>`, a single-publisher
//! service that keeps a second bench off an instance in use (see [`Claim`]).
//!
//! Subscribers keep a small buffer with safe overflow on, so a publisher never blocks on a
//! slow or dead peer (machine-facts: safe overflow off + a dead subscriber blocks forever).

mod claim;
mod nodes;

pub use claim::{Claim, Role, holder};
pub use nodes::{DRIVER_NODE_PREFIXES, driver_nodes, services_of};

use crate::config::WaitStrategy;
use crate::sample::{ActuatorCommand, GroundTruth, SensorSample};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use std::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Transport errors; each names the service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The instance name does not form a valid service name.
    #[error("invalid service name `{name}`: {message}")]
    Name {
        /// The name.
        name: String,
        /// Why.
        message: String,
    },
    /// Creating the node failed.
    #[error("cannot create iceoryx2 node `{node}`: {message}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Opening or creating a service or port failed.
    #[error("service `{service}`: {message}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Another live process holds this role of the instance.
    #[error(
        "instance `{instance}` is in use: its {role} is already running as {holder}; stop that bench or choose another --instance"
    )]
    InUse {
        /// The instance.
        instance: String,
        /// The role asked for.
        role: &'static str,
        /// The process holding it.
        holder: String,
    },
    /// SIGINT or SIGTERM arrived.
    #[error("interrupted by a signal")]
    Interrupted,
}

/// The iceoryx2 service flavour used between processes.
pub type Ipc = ipc::Service;

/// Service names of one bench instance.
#[derive(Debug, Clone)]
pub struct Names {
    instance: String,
}

impl Names {
    /// Names under `backdrive/<instance>/`.
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.to_string(),
        }
    }
    /// Full name of service `leaf`.
    pub fn service(&self, leaf: &str) -> String {
        format!("backdrive/{}/{}", self.instance, leaf)
    }
}

/// Flag set by SIGINT/SIGTERM; loops poll it between cycles.
pub fn termination_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let f = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Registration only fails for forbidden signals; these two are allowed.
            let _ = signal_hook::flag::register(sig, Arc::clone(&f));
        }
        f
    })
    .clone()
}

/// Creates a node named `name` with iceoryx2's own signal handling off (we install ours, so a
/// loop that never blocks still shuts down cleanly). Creating a node also removes resources of
/// dead nodes left by a crashed run.
pub fn node(name: &str) -> Result<Node<Ipc>, TransportError> {
    set_log_level_from_env_or(LogLevel::Error);
    let err = |message: String| TransportError::Node {
        node: name.to_string(),
        message,
    };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    // Before the node exists: a signal from here on only raises the flag, so the node is
    // always dropped (and its files removed) instead of the process dying with it.
    let _ = termination_flag();
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| err(format!("{e:?}")))?;
    Ok(node)
}

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::Name {
        name: name.to_string(),
        message: format!("{e:?}"),
    })
}

fn retry<T, E: Debug>(
    service: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, TransportError> {
    // Two processes may race to create the same service; one of them then sees a transient
    // "being created" error. Retry for a while before giving up.
    let start = Instant::now();
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if start.elapsed() < Duration::from_secs(5) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => {
                return Err(TransportError::Service {
                    service: service.to_string(),
                    message: format!("{e:?}"),
                });
            }
        }
    }
}

/// Subscriber queue depth. Deep enough that a recorder can fall behind the loop by hundreds of
/// cycles without loss (lockstep paces the loop on the recorder's progress long before that).
pub const SUBSCRIBER_BUFFER: usize = 2048;

/// Opens (or creates) the publish-subscribe service `name` with the bench's QoS; every
/// process uses the same settings, so whoever comes first creates it.
fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    TransportError,
> {
    let sn = service_name(name)?;
    retry(name, || {
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .max_subscribers(8)
            .max_publishers(2)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// A publisher on service `name`.
pub fn publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<Publisher<Ipc, T, ()>, TransportError> {
    let svc = pubsub::<T>(node, name)?;
    retry(name, || svc.publisher_builder().create())
}

/// A subscriber on service `name`.
pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<Subscriber<Ipc, T, ()>, TransportError> {
    let svc = pubsub::<T>(node, name)?;
    retry(name, || {
        svc.subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
    })
}

/// Opens (or creates) an event service and makes a notifier.
pub fn notifier(node: &Node<Ipc>, name: &str) -> Result<Notifier<Ipc>, TransportError> {
    let sn = service_name(name)?;
    let svc = retry(name, || node.service_builder(&sn).event().open_or_create())?;
    retry(name, || svc.notifier_builder().create())
}

/// Opens (or creates) an event service and makes a listener.
pub fn listener(node: &Node<Ipc>, name: &str) -> Result<Listener<Ipc>, TransportError> {
    let sn = service_name(name)?;
    let svc = retry(name, || node.service_builder(&sn).event().open_or_create())?;
    retry(name, || svc.listener_builder().create())
}

/// Waits shorter than this poll with [`POLL_STEP`] sleeps instead of blocking on the event.
pub const PRECISE_BELOW: Duration = Duration::from_millis(10);
/// Sleep between polls of a short wait.
pub const POLL_STEP: Duration = Duration::from_micros(20);

/// A subscriber with its wake-up event: waits for a message by the configured strategy.
pub struct Inbox<T: Debug + ZeroCopySend + 'static> {
    sub: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    service: String,
    strategy: WaitStrategy,
    stop: Arc<AtomicBool>,
}

/// The outcome of one wait.
pub enum Received<T: Debug + ZeroCopySend + 'static> {
    /// A matching message.
    Message(Sample<Ipc, T, ()>),
    /// Nothing within the timeout.
    Timeout,
    /// A termination signal arrived.
    Interrupted,
}

impl<T: Debug + ZeroCopySend + 'static> Inbox<T> {
    /// Subscribes to `data` and listens on `event`.
    pub fn new(
        node: &Node<Ipc>,
        data: &str,
        event: &str,
        strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        Ok(Self {
            sub: subscriber(node, data)?,
            listener: listener(node, event)?,
            service: data.to_string(),
            strategy,
            stop: termination_flag(),
        })
    }

    /// Name of the data service.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Non-blocking: the next message, if any.
    #[inline]
    pub fn try_next(&self) -> Option<Sample<Ipc, T, ()>> {
        // A receive error means a broken connection; the caller's timeout reports it.
        self.sub.receive().ok().flatten()
    }

    /// Non-blocking: the newest message, dropping older ones.
    #[inline]
    pub fn newest(&self) -> Option<Sample<Ipc, T, ()>> {
        let mut last = None;
        while let Some(s) = self.try_next() {
            last = Some(s);
        }
        last
    }

    /// Waits until a message satisfying `accept` arrives (others are dropped), `timeout`
    /// passes or a signal arrives. Real-time path: no allocation; blocks only in the
    /// transport's own wait.
    pub fn wait_for(&self, timeout: Duration, mut accept: impl FnMut(&T) -> bool) -> Received<T> {
        let start = Instant::now();
        let spin = match self.strategy {
            WaitStrategy::Spin => Duration::MAX,
            WaitStrategy::Event => Duration::ZERO,
            WaitStrategy::SpinThenWait { spin_us } => Duration::from_micros(spin_us as u64),
        };
        loop {
            while let Some(s) = self.try_next() {
                if accept(&s) {
                    return Received::Message(s);
                }
            }
            if self.stop.load(Ordering::Relaxed) {
                return Received::Interrupted;
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Received::Timeout;
            }
            if waited < spin {
                std::hint::spin_loop();
            } else if timeout <= PRECISE_BELOW {
                // iceoryx2's listener timeout overshoots by a few ms, which would turn a
                // deadline of a few periods (the scheduler's watchdog) into many: a short
                // deadline is kept by polling with short clock sleeps instead.
                std::thread::sleep(POLL_STEP.min(timeout - waited));
            } else {
                // Wake at least every 50 ms to notice signals and the timeout.
                let slice = (timeout - waited).min(Duration::from_millis(50));
                let _ = self.listener.timed_wait(|_| {}, slice);
            }
        }
    }
}

/// A publisher with its wake-up event.
pub struct Outbox<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    service: String,
    notify: bool,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outbox<T> {
    /// Publishes on `data`, notifying `event` after each message unless the strategy is `Spin`.
    pub fn new(
        node: &Node<Ipc>,
        data: &str,
        event: &str,
        peer_strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        Ok(Self {
            publisher: publisher(node, data)?,
            notifier: notifier(node, event)?,
            service: data.to_string(),
            notify: peer_strategy != WaitStrategy::Spin,
        })
    }

    /// Loans a slot in shared memory, lets `fill` write the message in place, sends it and
    /// wakes the peer. Real-time path: zero-copy, no allocation.
    #[inline]
    pub fn publish_with(&self, init: T, fill: impl FnOnce(&mut T)) -> Result<(), TransportError> {
        let mut slot = self
            .publisher
            .loan_uninit()
            .map_err(|e| TransportError::Service {
                service: self.service.clone(),
                message: format!("loan failed: {e:?}"),
            })?;
        let msg = slot.payload_mut().write(init);
        fill(msg);
        // SAFETY: the payload was fully initialised by `write` above.
        let slot = unsafe { slot.assume_init() };
        slot.send().map_err(|e| TransportError::Service {
            service: self.service.clone(),
            message: format!("send failed: {e:?}"),
        })?;
        if self.notify {
            let _ = self.notifier.notify();
        }
        Ok(())
    }

    /// Publishes a copy of `msg`.
    #[inline]
    pub fn publish(&self, msg: T) -> Result<(), TransportError> {
        self.publish_with(msg, |_| {})
    }
}

/// The scheduler's end of a bench: sensor samples in, commands out.
pub struct SchedulerPorts {
    /// Sensor samples from the driver.
    pub sensor: Inbox<SensorSample>,
    /// Commands to the driver.
    pub command: Outbox<ActuatorCommand>,
}

impl SchedulerPorts {
    /// Opens the scheduler's ports of instance `names`.
    pub fn open(
        node: &Node<Ipc>,
        names: &Names,
        strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        Ok(Self {
            sensor: Inbox::new(
                node,
                &names.service("sensor"),
                &names.service("sensor_ready"),
                strategy,
            )?,
            command: Outbox::new(
                node,
                &names.service("command"),
                &names.service("command_ready"),
                strategy,
            )?,
        })
    }
}

/// A driver's end of a bench: commands in, sensor samples (and ground truth) out.
pub struct DriverPorts {
    /// Commands from the scheduler.
    pub command: Inbox<ActuatorCommand>,
    /// Sensor samples to the scheduler.
    pub sensor: Outbox<SensorSample>,
    /// Ground truth (simulators only).
    pub truth: Publisher<Ipc, GroundTruth, ()>,
    // The driver role of the instance; released after the ports above.
    _claim: Claim,
}

impl DriverPorts {
    /// Claims the driver role of instance `names` (refused if another driver holds it), then
    /// opens its ports.
    pub fn open(
        node: &Node<Ipc>,
        names: &Names,
        strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        let claim = Claim::take(&names.instance, Role::Driver)?;
        Ok(Self {
            _claim: claim,
            command: Inbox::new(
                node,
                &names.service("command"),
                &names.service("command_ready"),
                strategy,
            )?,
            sensor: Outbox::new(
                node,
                &names.service("sensor"),
                &names.service("sensor_ready"),
                strategy,
            )?,
            truth: publisher(node, &names.service("truth"))?,
        })
    }

    /// Publishes ground truth (best effort: nobody may be listening).
    #[inline]
    pub fn publish_truth(&self, t: GroundTruth) {
        let _ = self.truth.send_copy(t);
    }
}
