//! The control interface of a running scheduler, and the lock-free hand-off to its loop.
//!
//! A scheduler serves requests on the iceoryx2 request-response service
//! `backdrive/<instance>/control` from a control thread; the `backdrive` command line (or any
//! program using [`ControlClient`]) talks to it:
//!
//! ```no_run
//! use backdrive_core::control::{ControlClient, Request};
//! use std::time::Duration;
//! let client = ControlClient::connect("demo")?;
//! let reply = client.call(&Request::Set { params: serde_json::json!({"k_p": 40.0}) }, Duration::from_secs(5))?;
//! println!("{reply}");
//! # Ok::<(), backdrive_core::control::ControlError>(())
//! ```
//!
//! Loading a library, creating and validating a controller, and parsing parameters all happen
//! on the control thread. The real-time thread only pops a ready [`RtChange`] from a lock-free
//! queue at a cycle boundary and pushes back an [`RtDone`] carrying whatever it replaced, so that
//! old instances and parameter objects are freed off the real-time thread too. Every applied or
//! refused change is published as a [`ControlEvent`] on `backdrive/<instance>/events`.

use crate::loader::{ControllerInstance, PreparedParams, StepFault};
use crate::transport::{Ipc, TransportError, node};
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Bytes of JSON one control message can carry.
pub const CONTROL_MSG_BYTES: usize = 16 * 1024;

/// Fixed-size control message (request or response): `len` bytes of UTF-8 JSON.
#[repr(C)]
#[derive(Clone, Copy, ZeroCopySend)]
pub struct ControlMsg {
    /// Bytes used.
    pub len: u32,
    /// JSON text.
    pub data: [u8; CONTROL_MSG_BYTES],
}

impl std::fmt::Debug for ControlMsg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ControlMsg({})", self.text())
    }
}

impl ControlMsg {
    /// A message holding `text` (refused if longer than [`CONTROL_MSG_BYTES`]).
    pub fn new(text: &str) -> Result<Self, ControlError> {
        if text.len() > CONTROL_MSG_BYTES {
            return Err(ControlError::TooLarge(text.len()));
        }
        let mut m = ControlMsg {
            len: text.len() as u32,
            data: [0; CONTROL_MSG_BYTES],
        };
        m.data[..text.len()].copy_from_slice(text.as_bytes());
        Ok(m)
    }

    /// The text.
    pub fn text(&self) -> String {
        let n = (self.len as usize).min(CONTROL_MSG_BYTES);
        String::from_utf8_lossy(&self.data[..n]).into_owned()
    }
}

/// A request to a running scheduler.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    /// Active controller, loop statistics, faults.
    Status,
    /// Loaded and available plug-ins.
    List,
    /// Swap to another controller.
    Switch {
        /// Plug-in name or path.
        plugin: String,
        /// Its parameters (a JSON object).
        #[serde(default = "empty")]
        params: serde_json::Value,
    },
    /// Change parameters of the active controller (merged into its current ones).
    Set {
        /// Changed parameters (a JSON object).
        params: serde_json::Value,
    },
}

fn empty() -> serde_json::Value {
    serde_json::Value::Object(Default::default())
}

/// Errors of the control client.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Transport problem.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// No scheduler serves this instance.
    #[error(
        "no scheduler is serving instance `{instance}` (service `{service}` does not exist); is `backdrive run` running with that instance?"
    )]
    NoScheduler {
        /// Instance.
        instance: String,
        /// Service.
        service: String,
    },
    /// No answer in time.
    #[error("scheduler of instance `{instance}` did not answer within {timeout_s:.1} s")]
    Timeout {
        /// Instance.
        instance: String,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// Message too large.
    #[error("request of {0} bytes exceeds the {CONTROL_MSG_BYTES}-byte control message")]
    TooLarge(usize),
    /// The answer was not JSON.
    #[error("bad answer from scheduler: {0}")]
    BadAnswer(String),
}

/// Name of the control service of `instance`.
pub fn control_service(instance: &str) -> String {
    crate::transport::Names::new(instance).service("control")
}

type Rr = iceoryx2::service::port_factory::request_response::PortFactory<
    Ipc,
    ControlMsg,
    (),
    ControlMsg,
    (),
>;

fn rr_service(node: &Node<Ipc>, name: &str, create: bool) -> Result<Option<Rr>, TransportError> {
    let sn = ServiceName::new(name).map_err(|e| TransportError::Name {
        name: name.to_string(),
        message: format!("{e:?}"),
    })?;
    let b = node
        .service_builder(&sn)
        .request_response::<ControlMsg, ControlMsg>()
        .max_clients(16)
        .max_active_requests_per_client(4)
        .enable_safe_overflow_for_requests(true)
        .enable_safe_overflow_for_responses(true);
    let r = if create {
        b.open_or_create().map(Some).map_err(|e| format!("{e:?}"))
    } else {
        match b.open() {
            Ok(s) => Ok(Some(s)),
            Err(iceoryx2::service::builder::request_response::RequestResponseOpenError::DoesNotExist) => Ok(None),
            Err(e) => Err(format!("{e:?}")),
        }
    };
    r.map_err(|message| TransportError::Service {
        service: name.to_string(),
        message,
    })
}

/// A connection to the control service of one instance.
pub struct ControlClient {
    instance: String,
    _node: Node<Ipc>,
    client: iceoryx2::port::client::Client<Ipc, ControlMsg, (), ControlMsg, ()>,
}

impl ControlClient {
    /// Connects to the scheduler serving `instance`.
    pub fn connect(instance: &str) -> Result<Self, ControlError> {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let node = node(&format!("backdrive-client-{}-{n}", std::process::id()))?;
        let name = control_service(instance);
        let svc = rr_service(&node, &name, false)?.ok_or_else(|| ControlError::NoScheduler {
            instance: instance.to_string(),
            service: name.clone(),
        })?;
        let client = svc
            .client_builder()
            .create()
            .map_err(|e| TransportError::Service {
                service: name.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Self {
            instance: instance.to_string(),
            _node: node,
            client,
        })
    }

    /// Sends `req` and waits up to `timeout` for the answer (JSON).
    pub fn call(
        &self,
        req: &Request,
        timeout: Duration,
    ) -> Result<serde_json::Value, ControlError> {
        let text =
            serde_json::to_string(req).map_err(|e| ControlError::BadAnswer(e.to_string()))?;
        let msg = ControlMsg::new(&text)?;
        let pending = self
            .client
            .send_copy(msg)
            .map_err(|e| TransportError::Service {
                service: control_service(&self.instance),
                message: format!("send failed: {e:?}"),
            })?;
        let start = Instant::now();
        loop {
            if let Ok(Some(r)) = pending.receive() {
                let t = r.payload().text();
                return serde_json::from_str(&t)
                    .map_err(|e| ControlError::BadAnswer(format!("{e}: {t}")));
            }
            if start.elapsed() > timeout {
                return Err(ControlError::Timeout {
                    instance: self.instance.clone(),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}

/// The server end, owned by the scheduler's control thread.
pub struct ControlServer {
    server: iceoryx2::port::server::Server<Ipc, ControlMsg, (), ControlMsg, ()>,
}

/// A received request waiting for its answer.
pub type ActiveRequest =
    iceoryx2::active_request::ActiveRequest<Ipc, ControlMsg, (), ControlMsg, ()>;

impl ControlServer {
    /// Creates the control service of `instance` on `node`.
    pub fn create(node: &Node<Ipc>, instance: &str) -> Result<Self, TransportError> {
        let name = control_service(instance);
        let svc = rr_service(node, &name, true)?.expect("created");
        let server = svc
            .server_builder()
            .create()
            .map_err(|e| TransportError::Service {
                service: name.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Self { server })
    }

    /// The next request, if any, with its parsed body.
    pub fn receive(&self) -> Option<(ActiveRequest, Result<Request, String>)> {
        let r = self.server.receive().ok().flatten()?;
        let text = r.payload().text();
        let req = serde_json::from_str(&text).map_err(|e| format!("bad request `{text}`: {e}"));
        Some((r, req))
    }
}

/// Answers `req` with `v`.
pub fn respond(req: ActiveRequest, v: &serde_json::Value) {
    let mut text = v.to_string();
    if text.len() > CONTROL_MSG_BYTES {
        text = serde_json::json!({"ok": false, "error": "answer too large"}).to_string();
    }
    if let Ok(m) = ControlMsg::new(&text) {
        let _ = req.send_copy(m);
    }
}

/// A change handed to the real-time thread, ready to apply.
pub enum RtChange {
    /// Swap in a created (not yet started) controller.
    Switch {
        /// Request id.
        id: u64,
        /// The new controller.
        inst: ControllerInstance,
    },
    /// Swap parsed parameters into the active controller.
    Params {
        /// Request id.
        id: u64,
        /// The new parameters.
        params: PreparedParams,
    },
}

/// Something the real-time thread gives back, to be freed off it.
pub enum Retired {
    /// Nothing.
    Nothing,
    /// A controller taken out of service.
    Instance(ControllerInstance),
    /// Parameters swapped out (the old ones).
    Params(PreparedParams),
}

/// Why the real-time thread could not apply a change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtRefusal {
    /// The new controller's bumpless start failed.
    StartFailed(StepFault),
    /// Parameters belong to another plug-in than the active one (it changed meanwhile).
    WrongPlugin,
    /// No controller is active (after a fault without fallback).
    NoActive,
    /// The controller panicked in `swap_params`.
    Panicked,
}

/// Outcome of an [`RtChange`] or a fault, reported by the real-time thread.
pub enum RtDone {
    /// Applied from the start of `cycle`.
    Applied {
        /// Request id.
        id: u64,
        /// First cycle it affected.
        cycle: u64,
        /// What it replaced.
        retired: Retired,
    },
    /// Not applied; the loop went on unchanged.
    Refused {
        /// Request id.
        id: u64,
        /// Cycle of the attempt.
        cycle: u64,
        /// Why.
        reason: RtRefusal,
        /// The change itself, returned.
        retired: Retired,
    },
    /// The active controller faulted in `cycle`.
    Fault {
        /// Cycle.
        cycle: u64,
        /// Error or panic.
        kind: StepFault,
        /// The faulted controller.
        retired: Retired,
        /// Whether the configured fallback took over (else zero torque).
        fallback: bool,
    },
}

/// Lock-free queues between the control thread and the real-time thread.
pub struct Handoff {
    /// Changes to apply at the next cycle boundary.
    pub immediate: crossbeam_queue::ArrayQueue<RtChange>,
    /// Changes to apply at a given cycle, in cycle order.
    pub scheduled: crossbeam_queue::ArrayQueue<(u64, RtChange)>,
    /// Outcomes back to the control thread.
    pub done: crossbeam_queue::ArrayQueue<RtDone>,
}

impl Default for Handoff {
    fn default() -> Self {
        Self {
            immediate: crossbeam_queue::ArrayQueue::new(64),
            scheduled: crossbeam_queue::ArrayQueue::new(64),
            done: crossbeam_queue::ArrayQueue::new(1024),
        }
    }
}

/// Loop state the real-time thread publishes with relaxed atomic stores every cycle.
#[derive(Default)]
pub struct LiveStatus {
    /// Cycles completed.
    pub cycles: AtomicU64,
    /// Cycle index of the last sample.
    pub cycle: AtomicU64,
    /// Missed deadlines.
    pub missed: AtomicU64,
    /// Faulted cycles.
    pub faults: AtomicU64,
    /// Worst compute time of an ordinary cycle [ns].
    pub max_compute_ns: AtomicU64,
    /// Worst compute time of a cycle that applied a change [ns].
    pub max_change_compute_ns: AtomicU64,
    /// Set when the loop has ended.
    pub finished: AtomicBool,
}

/// Kinds of [`ControlEvent`].
pub mod event_kind {
    /// A controller swap took effect.
    pub const SWITCH: u32 = 1;
    /// A parameter change took effect.
    pub const SET: u32 = 2;
    /// A change was refused.
    pub const REFUSED: u32 = 3;
    /// The active controller faulted.
    pub const FAULT: u32 = 4;
}

/// One swap, parameter change, refusal or fault, published on `backdrive/<instance>/events`.
#[repr(C)]
#[derive(Clone, Copy, ZeroCopySend)]
pub struct ControlEvent {
    /// Cycle at which it took effect (or was refused).
    pub cycle: u64,
    /// [`event_kind`].
    pub kind: u32,
    /// Bytes used in `detail`.
    pub len: u32,
    /// JSON: plug-in, parameters, reason.
    pub detail: [u8; 1024],
}

impl std::fmt::Debug for ControlEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ControlEvent(cycle {}, kind {}, {})",
            self.cycle,
            self.kind,
            self.detail_text()
        )
    }
}

impl ControlEvent {
    /// An event with `detail` (truncated to 1024 bytes).
    pub fn new(cycle: u64, kind: u32, detail: &str) -> Self {
        let mut d = [0u8; 1024];
        let mut n = detail.len().min(1024);
        while !detail.is_char_boundary(n) {
            n -= 1;
        }
        d[..n].copy_from_slice(&detail.as_bytes()[..n]);
        Self {
            cycle,
            kind,
            len: n as u32,
            detail: d,
        }
    }

    /// The detail text.
    pub fn detail_text(&self) -> String {
        String::from_utf8_lossy(&self.detail[..(self.len as usize).min(1024)]).into_owned()
    }
}
