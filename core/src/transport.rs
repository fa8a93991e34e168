//! iceoryx2 services of one bench, namespaced by instance, and the wait strategies.
//!
//! Every bench uses these services, all under `backdrive/<instance>/`:
//!
//! | service          | pattern  | payload            | from → to          |
//! |------------------|----------|--------------------|--------------------|
//! | `sensor`         | pub-sub  | [`SensorSample`]   | driver → scheduler |
//! | `command`        | pub-sub  | [`ActuatorCommand`]| scheduler → driver |
//! | `truth`          | pub-sub  | [`GroundTruth`]    | simulator → anyone |
//! | `loop_stats`     | pub-sub  | [`crate::sample::LoopStats`] | scheduler → recorder (only while subscribed) |
//! | `events`         | pub-sub  | [`crate::control::ControlEvent`] | scheduler → recorder |
//! | `signals`        | pub-sub  | [`crate::scheduler::signals_out::SignalsSample`] | scheduler → recorder (graphs with signals, only while subscribed) |
//! | `signal_layout`  | pub-sub  | [`crate::scheduler::signals_out::SignalLayout`] | scheduler → recorder (once, at start) |
//! | `recorder_progress` | pub-sub | [`crate::sample::RecorderProgress`] | recorder → scheduler |
//! | `progress`       | pub-sub  | [`Progress`]       | scheduler (control thread) → launcher |
//! | `control`        | req-resp | [`crate::control::ControlMsg`] | tools → scheduler |
//! | `sensor_ready`   | event    | —                  | driver → scheduler |
//! | `command_ready`  | event    | —                  | scheduler → driver |
//!
//! Each role (launcher, scheduler, driver) also holds `claim/<role>`, a single-publisher
//! service that keeps a second bench off an instance in use (see [`Claim`]).
//!
//! Data only some runs want (`loop_stats`, `truth`) goes through [`Optional`], which sends
//! nothing while nobody subscribes. Wake-up events are sent only when the peer may be asleep
//! ([`wake`]).
//!
//! Subscribers keep a small buffer with safe overflow on, so a publisher never blocks on a
//! slow or dead peer (machine-facts: safe overflow off + a dead subscriber blocks forever).

mod claim;
mod mailbox;
mod nodes;
pub mod wake;

pub use claim::{Claim, Role, holder};
pub use mailbox::{Inbox, Optional, Outbox, POLL_STEP, PRECISE_BELOW, Received};
pub use nodes::{
    DRIVER_NODE_PREFIX, DRIVER_NODE_PREFIXES, PLANT_SIM_NODE_PREFIX, REPLAY_NODE_PREFIX,
    driver_nodes, services_of,
};
pub use wake::{Waiter, WakeFlag, WakeShare};

use crate::config::WaitStrategy;
use crate::sample::{ActuatorCommand, GroundTruth, SensorSample};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use std::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// The scheduler's progress as its control thread samples it (every [`PROGRESS_PERIOD`] and
/// once at the end, while anyone subscribes) on service `progress`: what the launcher shows
/// and reports, at no cost to the loop (which only stores counters in `LiveStatus`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct Progress {
    /// Cycles the loop has completed (0: none yet).
    pub cycles: u64,
    /// The last cycle it finished (scheduler numbering).
    pub cycle: u64,
    /// The last sample it got from the driver (the driver's numbering).
    pub driver_cycle: u64,
}

/// How often the control thread samples [`Progress`].
pub const PROGRESS_PERIOD: Duration = Duration::from_millis(2);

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

/// Where iceoryx2 keeps its files (node details, static service configs) unless
/// `$BACKDRIVE_ICEORYX2_ROOT` or an iceoryx2 config file says otherwise: on tmpfs. iceoryx2
/// `fsync`s every one of those files, and its default folder (`/tmp/iceoryx2/`) is on the
/// disk here: about 19 fsyncs per process start, 0.5 to 12 ms each on a busy disk (measured),
/// the largest part of a run's start-up. Its shared-memory segments are in `/dev/shm` anyway.
/// One folder per user (this prefix, then the uid), owner-only: `/dev/shm` is shared by every
/// user, and another user's folder would otherwise refuse this one's nodes.
pub const ICEORYX2_ROOT: &str = "/dev/shm/backdrive-iceoryx2-";

/// This user's [`ICEORYX2_ROOT`], created owner-only when it is missing (iceoryx2 creates its
/// subfolders in it).
fn user_root() -> String {
    use std::os::unix::fs::DirBuilderExt;
    // SAFETY: getuid cannot fail and touches no memory.
    let uid = unsafe { libc::getuid() };
    let root = format!("{ICEORYX2_ROOT}{uid}/");
    // Best effort: if it cannot be made, iceoryx2's own error at node creation names it.
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&root);
    root
}

/// The iceoryx2 configuration every backdrive process uses (same files, same services):
/// iceoryx2's own (its config files, else defaults) with the root folder moved to
/// this user's [`ICEORYX2_ROOT`] when it is iceoryx2's default.
pub fn iceoryx2_config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        set_log_level_from_env_or(LogLevel::Error);
        let mut c = Config::global_config().clone();
        let root = std::env::var("BACKDRIVE_ICEORYX2_ROOT").ok();
        let default_root = c.global.root_path() == Config::default().global.root_path();
        let wanted = match root {
            Some(r) => Some(if r.ends_with('/') { r } else { format!("{r}/") }),
            None if default_root => Some(user_root()),
            None => None,
        };
        if let Some(p) = wanted.and_then(|w| Path::new(w.as_bytes()).ok()) {
            c.global.set_root_path(&p);
        }
        // iceoryx2 scans for dead nodes on every node's creation and drop and on every service
        // open: some 40 scans per run, each listing every node of the machine, ≈ 10 ms of CPU
        // at start-up and tear-down. Each process scans once instead, before its first node
        // (`node`), and every claim scans before it is taken (`Claim::take`): a dead peer's
        // ports are gone before its replacement opens a service.
        c.global.node.cleanup_dead_nodes_on_creation = false;
        c.global.node.cleanup_dead_nodes_on_destruction = false;
        c.global.service.cleanup_dead_nodes_on_open = false;
        c
    })
}

/// iceoryx2's root folder as a path (for tools and tests that look at its files).
pub fn iceoryx2_root() -> std::path::PathBuf {
    std::path::PathBuf::from(iceoryx2_config().global.root_path().to_string())
}

/// Creates a node named `name` with iceoryx2's own signal handling off (we install ours, so a
/// loop that never blocks still shuts down cleanly). A process's first node also removes
/// resources of dead nodes left by a crashed run.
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
    if !claim::SCANNED.load(std::sync::atomic::Ordering::Relaxed) {
        claim::remove_dead_nodes();
    }
    let node = NodeBuilder::new()
        .config(iceoryx2_config())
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

/// Runs `f` until it succeeds, for up to 5 s (services' creation race between processes); the
/// error names `service`.
pub fn retry<T, E: Debug>(
    service: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, TransportError> {
    // Two processes may race to create the same service; one of them then sees a transient
    // "being created" error, which lasts well under a millisecond. Retry for a while before
    // giving up, starting with short sleeps (a fixed 5 ms sleep cost every start-up race
    // 5 ms) and backing off to 5 ms.
    let start = Instant::now();
    let mut pause = Duration::from_micros(50);
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(_) if start.elapsed() < Duration::from_secs(5) => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(5));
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

/// The deepest subscriber queue a data service takes, and the depth of [`subscriber`]'s (the
/// recorder's, live views'): a recorder can fall behind the loop by hundreds of cycles
/// without loss (lockstep paces the loop on the recorder's progress long before that).
pub const SUBSCRIBER_BUFFER: usize = 2048;
/// Messages an [`Inbox`] (the loop's own sensor and command ends) holds. Enough: in lockstep
/// each side publishes a new cycle only after it received the last one, and what else comes
/// is the same cycle again (the handshake's repeated sample 0, a sample republished on
/// silence); in real time the loop takes the newest. Safe overflow drops the oldest, so the
/// message awaited is never the one lost. Depth there only costs: a longer ring of indices
/// streaming through both CPUs' caches; 4 instead of [`SUBSCRIBER_BUFFER`] cut the spinning
/// lockstep loop's cycle p50 from 1.75–1.825 to 1.625–1.75 µs (six interleaved runs each).
pub const CONTROL_DEPTH: usize = 4;
/// Subscribers a data service takes (the peer, the recorder, live views).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Publishers a data service takes (the one writer, and its replacement while the old one is
/// being cleaned up).
pub const MAX_PUBLISHERS: usize = 2;

/// Opens (or creates) the publish-subscribe service `name` with the bench's QoS; every
/// process uses the same settings, so whoever comes first creates it.
pub(crate) fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
    TransportError,
> {
    let sn = service_name(name)?;
    let builder = || {
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(MAX_PUBLISHERS)
            .enable_safe_overflow(true)
    };
    retry(name, || {
        open_else_create(
            || builder().open(),
            |e| matches!(e, PublishSubscribeOpenError::DoesNotExist),
            || builder().create(),
        )
    })
}

/// Opens a service, or creates it where it does not exist yet. iceoryx2's own
/// `open_or_create` sleeps 25 ms (its fixed I/O tick) when it loses the creation race to
/// another process — the scheduler and its driver open the same services at the same moment
/// at start-up, and 2 of 30 runs lost 25 ms that way — while here a lost race is an error
/// that [`retry`] repeats after 50 µs.
fn open_else_create<S, EO: Debug, EC: Debug>(
    open: impl FnOnce() -> Result<S, EO>,
    absent: impl FnOnce(&EO) -> bool,
    create: impl FnOnce() -> Result<S, EC>,
) -> Result<S, String> {
    match open() {
        Ok(s) => Ok(s),
        Err(e) if absent(&e) => create().map_err(|e| format!("{e:?}")),
        Err(e) => Err(format!("{e:?}")),
    }
}

/// The event service `name`, opened or created (see [`open_else_create`]).
fn event_service(
    node: &Node<Ipc>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, TransportError> {
    let sn = service_name(name)?;
    retry(name, || {
        open_else_create(
            || node.service_builder(&sn).event().open(),
            |e| matches!(e, EventOpenError::DoesNotExist),
            || node.service_builder(&sn).event().create(),
        )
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

/// A subscriber on service `name`, [`SUBSCRIBER_BUFFER`] deep.
pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<Subscriber<Ipc, T, ()>, TransportError> {
    subscriber_of_depth(node, name, SUBSCRIBER_BUFFER)
}

/// A subscriber on service `name` holding up to `depth` messages.
pub(crate) fn subscriber_of_depth<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
    depth: usize,
) -> Result<Subscriber<Ipc, T, ()>, TransportError> {
    let svc = pubsub::<T>(node, name)?;
    retry(name, || {
        svc.subscriber_builder().buffer_size(depth).create()
    })
}

/// Opens (or creates) an event service and makes a notifier.
pub fn notifier(node: &Node<Ipc>, name: &str) -> Result<Notifier<Ipc>, TransportError> {
    let svc = event_service(node, name)?;
    retry(name, || svc.notifier_builder().create())
}

/// Opens (or creates) an event service and makes a listener.
pub fn listener(node: &Node<Ipc>, name: &str) -> Result<Listener<Ipc>, TransportError> {
    let svc = event_service(node, name)?;
    retry(name, || svc.listener_builder().create())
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
            )?
            .with_wake(WakeFlag::shared(Waiter::Sensor)),
            command: Outbox::new(
                node,
                &names.service("command"),
                &names.service("command_ready"),
                strategy,
            )?
            .with_wake(WakeFlag::shared(Waiter::Command)),
        })
    }
}

/// A driver's end of a bench: commands in, sensor samples (and ground truth) out.
pub struct DriverPorts {
    /// Commands from the scheduler.
    pub command: Inbox<ActuatorCommand>,
    /// Sensor samples to the scheduler.
    pub sensor: Outbox<SensorSample>,
    /// Ground truth (simulators only); published only while someone subscribes.
    pub truth: Optional<GroundTruth>,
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
            )?
            .with_wake(WakeFlag::shared(Waiter::Command)),
            sensor: Outbox::new(
                node,
                &names.service("sensor"),
                &names.service("sensor_ready"),
                strategy,
            )?
            .with_wake(WakeFlag::shared(Waiter::Sensor)),
            truth: Optional::new(node, &names.service("truth"))?,
        })
    }

    /// Publishes ground truth if anyone subscribes (the recorder); best effort.
    #[inline]
    pub fn publish_truth(&self, t: GroundTruth) {
        self.truth.publish(t);
    }
}
